"""The campaign runtime: one driver for every executor.

:class:`CampaignRunner` runs a campaign's planned trials on an *executor* -- something
that runs a trial spec and hands back its outcome with the log written:

* :class:`BackendExecutor` -- one thread per robot backend (the ``graph`` executor's sim
  or hardware nodes; an in-process twin in tests); an aborted trial's worker is
  restarted where the campaign started it (``recover``) and the trial runs again;
* :class:`~tensegrity_eval.runtime.executors.ProcessExecutor` -- the in-process twin on the
  :class:`~tensegrity_eval.runtime.pool.Pool`
  (``local`` processes or a ``dask`` cluster); a lost worker process is replaced and the
  unfinished trials run again.

The driver is the one home of what every executor does alike: resuming (the trials on
disk validated against the plan), the dispatch order, retries (an aborted trial at most
:data:`MAX_ATTEMPTS` times), lost workers, the progress bar and the end-of-run
:class:`~.campaign.CampaignSummary`. No ROS here.
"""
from __future__ import annotations

import fcntl
import os
import threading
from collections import Counter
from concurrent.futures import Future, as_completed
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Protocol, Sequence

from tqdm import tqdm

from tensegrity_msgs_py.interfaces import EPOCH_COUNTS, NOT_ACTIVE, RobotKind, TrialOutcome
from tensegrity_sim.registry import UNRECORDED_ENGINE

from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.campaign import (ROBOT_FIRMWARE_KEY, TAINTED_DIR, CampaignSummary,
                                                load_outcomes, run_campaign_trial, tainted_path)
from tensegrity_eval.campaigns.config import CampaignConfig, CampaignError
from tensegrity_eval.campaigns.plans import LoggedTrial, TrialSpec, dispatch_order
from tensegrity_eval.logs.mcaplog import remove_partials
from tensegrity_eval.runtime.pool import WorkerLost
from tensegrity_eval.trial.backend import Diverged, RobotChanged


#: How often a trial that was aborted (its worker died, the link dropped) is tried.
MAX_ATTEMPTS = 3
#: How long an interrupted campaign waits for each trial thread to end [s].
INTERRUPT_JOIN_S = 10.0


class EvalError(RuntimeError):
    """The campaign could not start (no robot answered, bad config)."""


def design_text(design: Mapping[str, str]) -> str:
    """An actuation design as users read it: ``shared, stroke clipped``."""
    a = design["actuation"]
    if a == "per_actuator":
        a += f" (correlation {float(design['actuation_correlation']):g})"
    return f"{a}, stroke {design['stroke_end']}"


@contextmanager
def out_dir_lock(out: str | Path) -> Iterator[Path]:
    """Hold ``out/.campaign.lock`` for the run: a second campaign on the same directory
    fails at once (it would interleave trials and reports). Also proves the directory
    can be written, with a one-line error naming it when it cannot."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fh = open(out / ".campaign.lock", "a+")
    except OSError as e:
        raise CampaignError(f"cannot write to {out}: {e.strerror}") from None
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            who = fh.read().strip() or "another process"
            raise CampaignError(f"another campaign ({who}) is writing to {out}; wait for it "
                                "to finish or use another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        yield out
    finally:
        fh.close()


class Executor(Protocol):
    """What :class:`CampaignRunner` runs trials on (a context manager: entered for the
    run, left by an exception -- a stop signal included -- it stops at once)."""

    name: str  #: recorded with every trial log (``graph``, ``local``, ``dask``)
    restarts: int  #: workers restarted so far

    def __enter__(self) -> "Executor": ...

    def __exit__(self, exc_type, *exc) -> None: ...

    def submit(self, spec: TrialSpec) -> Any:
        """Start ``spec``; a future of it."""

    def as_completed(self, futures: Sequence) -> Iterator:
        """``futures`` as they finish."""

    def result(self, future) -> tuple[LoggedTrial | None, bool]:
        """(the outcome, its log written -- ``path`` None: aborted; whether an aborted
        trial may run again in this run). Outcome None: not run (no robot left).
        Raises WorkerLost when the worker died first, CampaignError when nothing can go
        on (a log that cannot be written)."""

    def restart(self) -> None:
        """After a round with lost workers: replace them."""

    def lost_workers(self) -> list[str]:
        """Workers that left since the last call (said once each)."""

    def total_loss(self, why: str) -> Exception | None:
        """The error to raise when no trial came back at all and that is the executor's
        fault (None: it is not)."""


class CampaignRunner:
    """Runs the planned trials of ``config`` into ``out_dir`` on ``executor`` (an
    :class:`Executor`, or a list of backends: a :class:`BackendExecutor` over them)."""

    def __init__(self, config: CampaignConfig, out_dir: str | Path, executor: Executor | Sequence,
                 progress: bool = True, on_trial: Callable[[LoggedTrial], None] | None = None):
        self.config = config
        self.out = Path(out_dir)
        self.trials_dir = self.out / "trials"
        self.executor: Executor
        if isinstance(executor, (list, tuple)):  # robot backends: one thread each
            self.executor = BackendExecutor(list(executor), config, self.trials_dir)
        else:
            self.executor = executor  # type: ignore[assignment]
        self.progress = progress
        self.on_trial = on_trial
        self.corrupt: list[tuple[Path, str]] = []
        self.summary: CampaignSummary | None = None

    def pending(self, specs: Sequence[TrialSpec]) -> tuple[list[TrialSpec], list[LoggedTrial]]:
        """The planned trials still to run, and the completed ones found on disk (each
        validated; a bad one is moved to trials/corrupt/ and its trial runs again)."""
        try:
            self.trials_dir.mkdir(parents=True, exist_ok=True)
            remove_partials(self.trials_dir)
        except OSError as e:
            raise CampaignError(f"cannot write to {self.trials_dir}: {e.strerror}") from None
        by_id = {s.trial_id: s for s in specs}
        done = {}
        for o in load_outcomes(self.trials_dir, self.corrupt):
            r = o.record
            if r.campaign != self.config.campaign:
                raise CampaignError(f"{o.path} belongs to campaign {r.campaign!r}, not "
                                    f"{self.config.campaign!r}: use another --out")
            # before the plan: another design draws other parameters
            if r.backend == RobotKind.SIM:
                mine = self.config.actuation_design()
                # a log written before the option existed ran today's design
                theirs = {k: o.extra.get(k, v) for k, v in (("actuation", "shared"),
                          ("actuation_correlation", repr(1.0)), ("stroke_end", "clipped"))}
                if theirs != mine:
                    raise CampaignError(
                        f"{o.path} was run with actuation {design_text(theirs)}, not "
                        f"{design_text(mine)}: use another --out (one folder per actuation "
                        "design)")
                theirs_fs = o.extra.get("face_sensor", "contact")  # before: contact
                if theirs_fs != self.config.face_sensor:
                    raise CampaignError(
                        f"{o.path} named its faces by {theirs_fs}, not {self.config.face_sensor}: "
                        "use another --out (one folder per face sensor)")
                theirs_mf = o.extra.get("model_form", "")  # before: none drawn
                if theirs_mf != self.config.model_form_design():
                    raise CampaignError(
                        f"{o.path} was run with model-form factors {theirs_mf or 'none'!r}, not "
                        f"{self.config.model_form_design() or 'none'!r}: use another --out (one "
                        "folder per model-form design)")
            spec = by_id.get(r.trial_id)
            if spec is not None and (r.seed != self.config.seed or r.gait_id != spec.gait.gait_id
                                     or r.parameters != spec.parameters):
                raise CampaignError(
                    f"{o.path} was run from another plan (seed, gait or sample values differ "
                    f"from this config's); resuming would mix two sample sets: use another "
                    f"--out, or remove {self.trials_dir}")
            ran_on = o.extra.get("physics", UNRECORDED_ENGINE)
            if r.backend == RobotKind.SIM and ran_on != self.config.physics:
                raise CampaignError(f"{o.path} was run on physics {ran_on!r}, not "
                                    f"{self.config.physics!r}: use another --out (one folder "
                                    "per engine)")
            if r.outcome == TrialOutcome.REJECTED and o.path is not None:
                # refused last time (not counted): kept in trials/tainted/, run again
                try:
                    dest = tainted_path(self.trials_dir, r.trial_id)
                    dest.parent.mkdir(exist_ok=True)
                    os.replace(o.path, dest)
                except OSError as e:
                    raise CampaignError(f"cannot move the rejected trial {o.path} to "
                                        f"{self.trials_dir / TAINTED_DIR}: {e.strerror}") from None
                continue
            done[r.trial_id] = o
        planned = set(by_id)
        return ([s for s in specs if s.trial_id not in done],
                [o for tid, o in done.items() if tid in planned])

    def run_into(self, summary: list | None) -> list[LoggedTrial]:
        """:meth:`run`, and its summary appended to ``summary`` (a list, when given) also
        when the run fails (the caller must check ``complete``)."""
        try:
            return self.run()
        finally:
            if summary is not None and self.summary is not None:
                summary.append(self.summary)

    def _summarise(self, specs: Sequence[TrialSpec], results: list[LoggedTrial],
                   aborted: list[tuple[str, str]], lost: list[str]) -> CampaignSummary:
        """The run's :class:`CampaignSummary` (into :attr:`summary`), ``results`` sorted
        into plan order."""
        order = {s.trial_id: i for i, s in enumerate(specs)}
        results.sort(key=lambda o: order.get(o.record.trial_id, 1 << 30))
        self.summary = CampaignSummary(
            planned=[s.trial_id for s in specs], logged=[o.record.trial_id for o in results],
            counted=sum(o.record.counted for o in results),
            infeasible=sum(o.record.outcome == TrialOutcome.INFEASIBLE for o in results),
            diverged_gaits=dict(Counter(o.record.gait_id for o in results
                                        if o.record.outcome == TrialOutcome.DIVERGED)),
            rejected=[(o.record.trial_id, o.record.reason) for o in results
                      if o.record.outcome == TrialOutcome.REJECTED],
            aborted=aborted, restarts=self.executor.restarts, corrupt=list(self.corrupt),
            lost_workers=lost, stopped=list(getattr(self.executor, "stopped", ())))
        return self.summary

    def run(self) -> list[LoggedTrial]:
        """Run every planned trial not on disk yet; the outcomes in plan order (the
        summary in :attr:`summary`, also when a log could not be written)."""
        specs = plan(self.config)
        todo, done = self.pending(specs)
        robots = frozenset(o.extra[ROBOT_FIRMWARE_KEY] for o in done
                           if o.extra.get(ROBOT_FIRMWARE_KEY))
        for backend in getattr(self.executor, "backends", ()):  # a resume: the same robot
            if getattr(backend, "kind", "") == RobotKind.HW:
                backend.robots_logged = robots
        results: list[LoggedTrial] = list(done)
        aborted: list[tuple[str, str]] = []
        lost: list[str] = []
        bar = _bar(self.progress, len(todo), self.config.campaign)
        executor = self.executor
        pending: list[TrialSpec] = []
        try:
            with executor:
                pending = dispatch_order(todo)
                for _round in range(MAX_ATTEMPTS):  # aborted trials go round again
                    if not pending:
                        break
                    futures = {executor.submit(s): s for s in pending}
                    pending, broken = [], ""
                    for fut in executor.as_completed(list(futures)):
                        spec = futures[fut]
                        try:
                            o, retry = executor.result(fut)
                        except WorkerLost as e:
                            # a dead local worker breaks the whole pool: every unfinished
                            # trial fails with it, but the loss is one, not one per trial
                            broken = broken or str(e)
                            pending.append(spec)
                            continue
                        for addr in executor.lost_workers():  # Dask reschedules by itself
                            lost.append(f"Dask worker {addr} left the cluster (its tasks "
                                        "were rescheduled)")
                        if o is None:  # no robot left to run it: missing, resumable
                            continue
                        if o.path is None:
                            aborted.append((spec.trial_id, o.record.reason))
                            if o.record.reason.startswith(Diverged.fault):
                                # once more on a fresh twin; diverging again is its outcome
                                spec = replace(spec, diverged_before=spec.diverged_before + 1)
                            if retry:
                                pending.append(spec)
                                if bar is not None:
                                    bar.total += 1
                        else:
                            results.append(o)
                        if bar is not None:
                            bar.update(1)
                            ok = sum(x.record.success for x in results)
                            bar.set_postfix_str(f"success {ok}/{len(results)}")
                        if self.on_trial is not None:
                            self.on_trial(o)
                    if broken:
                        lost.append(f"{broken} ({len(pending)} unfinished trial(s) went "
                                    "round again)")
                        executor.restart()
        except CampaignError:  # a log that cannot be written: what ran is summarised
            self._summarise(specs, results, aborted, lost)
            raise
        finally:  # an executor that did not start, or a stop signal: no summary
            if bar is not None:
                bar.close()
        self._summarise(specs, results, aborted, lost)
        if pending and len(results) == len(done) and lost:  # not one trial came back
            error = executor.total_loss(lost[-1])
            if error is not None:
                raise error
        return results


class _NotRun:
    """A submitted trial no backend is left to run (its future's value)."""


class BackendExecutor:
    """The campaign executor over robot backends (the graph executor's sim and hardware
    nodes, or in-process twins): one thread per backend takes the next trial; after an
    aborted trial a backend the campaign started (``worker``) is restarted
    (``recover()``) and the trial may run again -- on a robot it cannot restart it stays
    for the next resume. A stop signal cuts the running trials short (their logs
    dropped: they run again on resume) and waits for their threads."""

    name = "graph"

    def __init__(self, backends: Sequence, config: CampaignConfig, trials_dir: Path,
                 name: str = "graph"):
        self.backends = list(backends)
        self.config, self.trials_dir, self.name = config, trials_dir, name
        self.restarts = 0
        #: why a backend stopped taking trials (another robot answered on its port)
        self.stopped: list[str] = []
        self._q: list[tuple[TrialSpec, Future]] = []
        self._cv = threading.Condition()
        self._closing = False
        self._alive = 0
        self._ended: list[threading.Event] = []

    def __enter__(self) -> "BackendExecutor":
        # each thread says when it has ended: a Thread.join interrupted by a signal marks
        # a thread that still runs as stopped (CPython's bpo-45274 handling)
        self._alive = len(self.backends)
        for b in self.backends:
            ev = threading.Event()
            self._ended.append(ev)
            threading.Thread(target=self._main, args=(b, ev), daemon=True).start()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        with self._cv:
            self._closing = True  # the threads take no new trial
            self._cv.notify_all()
        if exc_type is not None and not issubclass(exc_type, Exception):
            self._interrupt()  # a stop signal: the running trials are cut short
            return
        try:  # done, or an error: the running trials end as they would
            for ev in self._ended:
                ev.wait()
        except BaseException:  # a stop signal (KeyboardInterrupt) while waiting
            self._interrupt()
            raise

    def _interrupt(self) -> None:
        for b in self.backends:
            if hasattr(b, "interrupt"):
                b.interrupt(True)
        for ev in self._ended:
            ev.wait(INTERRUPT_JOIN_S)
        for b in self.backends:
            if hasattr(b, "interrupt"):
                b.interrupt(False)

    def submit(self, spec: TrialSpec) -> Future:
        fut: Future = Future()
        with self._cv:
            if self._alive == 0:
                fut.set_result(_NotRun())
            else:
                self._q.append((spec, fut))
                self._cv.notify()
        return fut

    def as_completed(self, futures):
        return as_completed(futures)

    def result(self, future) -> tuple[LoggedTrial | None, bool]:
        value = future.result()
        if isinstance(value, _NotRun):
            return None, False
        return value

    def restart(self) -> None:
        return None  # a backend's worker is restarted by its own thread

    def lost_workers(self) -> list[str]:
        return []

    def total_loss(self, why: str) -> Exception | None:
        return None

    def _take(self) -> tuple[TrialSpec, Future] | None:
        with self._cv:
            while not self._q and not self._closing:
                self._cv.wait()
            return None if self._closing else self._q.pop(0)

    def _main(self, backend, ended: threading.Event) -> None:
        try:
            while True:
                item = self._take()
                if item is None:
                    return
                spec, fut = item
                try:
                    o = run_campaign_trial(spec, backend, self.config, self.trials_dir,
                                           executor=self.name)
                except OSError as e:  # the log cannot be written: nothing else can go on
                    fut.set_exception(CampaignError(
                        f"cannot write trial log {self.trials_dir / (spec.trial_id + '.mcap')}"
                        f": {e.strerror}"))
                    return
                except BaseException as e:  # noqa: BLE001 - the driver raises it
                    fut.set_exception(e)
                    return
                if o.path is not None:
                    fut.set_result((o, False))
                    continue
                if self._closing:  # stopping: the trial stays for the resume
                    fut.set_result((o, False))
                    return
                if o.record.reason.startswith(RobotChanged.fault):
                    # not the robot the campaign ran on: nothing more runs on it
                    with self._cv:
                        self.stopped.append(f"{getattr(backend, 'namespace', '?')}: "
                                            f"{o.record.reason}")
                    fut.set_result((o, False))
                    return
                try:
                    go_on, retry = self._recover(backend, o.record.reason)
                except BaseException:  # a stop signal while waiting for the robot
                    fut.set_result((o, False))
                    raise
                fut.set_result((o, retry))
                if not go_on:
                    return
        finally:
            with self._cv:
                self._alive -= 1
                if self._alive == 0:  # nobody left to run what is queued
                    for _spec, f in self._q:
                        f.set_result(_NotRun())
                    self._q.clear()
            ended.set()

    def _recover(self, backend, reason: str) -> tuple[bool, bool]:
        """After an aborted trial (``reason``): (whether this backend goes on, whether the
        trial may run again). A worker we started is restarted; a robot we cannot restart
        leaves the trial for the next resume -- but a divergence runs once more on a
        user's sim node (its reset builds a fresh world), so that one that diverges again
        is recorded; a worker that cannot be restarted leaves it to the other (healthy)
        workers."""
        recover = getattr(backend, "recover", None)
        if recover is None or getattr(backend, "worker", None) is None:
            if NOT_ACTIVE in reason or any(EPOCH_COUNTS[k][0] in reason
                                           for k in ("deactivations", "activations")):
                # its operator deactivated the robot (a pause): the trial runs again once
                # it is active; a robot not activated in time ends this backend's run
                wait_active = getattr(backend, "wait_active", None)
                if wait_active is None:
                    return True, False
                active = wait_active(getattr(backend, "reset_timeout", 900.0))
                return active, active
            return True, reason.startswith(Diverged.fault)
        try:
            recover()
        except Exception:  # noqa: BLE001 - this backend is gone; others go on
            return False, True
        with self._cv:
            self.restarts += 1
        return True, True


def _bar(progress: bool, total: int, name: str):
    if not progress or not total:
        return None

    return tqdm(total=total, unit="trial", desc=name, dynamic_ncols=True)
