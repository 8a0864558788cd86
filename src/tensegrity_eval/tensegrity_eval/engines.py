"""Where a campaign's trials run.

* ``graph`` -- sim (or hardware) nodes through the ROS graph (:mod:`.graph`), the sim
  nodes in lock-step;
* ``local`` -- the in-process twin on spawned worker processes of this machine;
* ``dask`` -- the in-process twin on the workers of a Dask distributed cluster: a
  ``LocalCluster`` on this machine (bound to 127.0.0.1, dashboard included) or, with
  ``scheduler``, a user's cluster (dask-jobqueue on SLURM/PBS, Kubernetes, ...).

Every engine runs :func:`~.campaign.run_trial` on a backend that behaves as a lock-stepped
sim node, with the campaign's executor poll: the same config and seed give the same
trials, bit for bit, on every engine and any number of workers (tested). A task returns
the trial record and its MCAP log as bytes (no shared filesystem needed); the driver
writes the log atomically, so resuming, ``report``, ``replay`` and other readers treat
the trials of every engine alike. A trial whose worker was lost is run again (at most
MAX_ATTEMPTS times) and the campaign says so.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .campaign import (MAX_ATTEMPTS, CampaignConfig, CampaignError, CampaignRunner,
                       CampaignSummary, TrialOutcome, TrialSpec, dispatch_order, plan, run_trial)


@dataclass(frozen=True)
class Engine:
    """Where a campaign's trials run: one entry of :data:`ENGINES`, the one place an
    engine is named (the CLI's ``--engine`` choices and help read it)."""

    name: str
    description: str  #: what runs the trials, for the help and the docs
    in_process: bool  #: the in-process twin (no ROS graph): run by :func:`run_engine`


#: The campaign engines, by name (the first is the CLI's default).
ENGINES: dict[str, Engine] = {e.name: e for e in (
    Engine("graph", "sim/hw nodes through ROS 2", in_process=False),
    Engine("local", "the in-process twin on worker processes", in_process=True),
    Engine("dask", "the in-process twin on a Dask cluster (a 127.0.0.1 LocalCluster of "
           "--workers, or --scheduler)", in_process=True),
)}


def engines_markdown() -> str:
    """The docs table of the campaign engines (:data:`ENGINES`)."""
    lines = ["| engine | where the trials run | ROS graph |", "|---|---|---|"]
    lines += [f"| `{e.name}` | {e.description} | {'no' if e.in_process else 'yes'} |"
              for e in ENGINES.values()]
    return "\n".join(lines)
#: Pinned in requirements (the ``dask`` extra): what the Dask engine was built and tested on.
DASK_HINT = "pip install 'distributed==2026.11.0' (tensegrity_eval's dask extra)"


class EngineError(RuntimeError):
    """An engine cannot run: no cluster at the address, a version mismatch, no Dask."""


_WORKER: dict[str, Any] = {}


def _backend(physics: str = "pybullet"):
    """This worker process's twin backend on ``physics`` (one twin per engine, reused:
    every trial starts from a rebuilt world, bit-identical to a fresh twin)."""
    from .backend import TwinBackend
    from .search import twin

    key = f"backend-{physics}"
    if key not in _WORKER:
        _WORKER[key] = TwinBackend(twin(physics))
    return _WORKER[key]


def trial_task(spec: TrialSpec, config: CampaignConfig, engine: str = "local"
               ) -> tuple[TrialOutcome, bytes | None]:
    """Run one trial on this process's twin: (outcome without a path, its log's bytes;
    None for an aborted trial)."""
    b = _backend(config.physics)
    with tempfile.TemporaryDirectory(prefix="tensegrity-trial-") as d:
        o = run_trial(spec, b, config, Path(d), engine=engine)
        data = o.path.read_bytes() if o.path is not None else None
    return TrialOutcome(o.record, o.extra, None), data


def _write_log(path: Path, data: bytes) -> Path:
    """Publish a trial log atomically (as TrialLog.commit does)."""
    part = path.with_name(path.name + ".part")
    with open(part, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(part, path)
    return path


def dask_client(workers: int, scheduler: str | None = None,
                local_directory: str | Path | None = None):
    """(client, cluster or None): a client of the scheduler at ``scheduler``, or of a new
    ``LocalCluster`` of ``workers`` single-threaded processes with the scheduler, the
    workers and the dashboard on 127.0.0.1 (the dashboard on a free port). Raises
    EngineError at once for a missing Dask, no scheduler or a version mismatch."""
    try:
        import distributed
    except ImportError:
        raise EngineError(f"the dask engine needs Dask distributed: {DASK_HINT}") from None
    cluster = None
    try:
        if scheduler:  # refused within seconds, one line, unless a Dask scheduler answers
            client = distributed.Client(_checked_scheduler(scheduler), timeout="5s")
        else:  # everything on loopback: the scheduler, the workers, the dashboard
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:0", silence_logs=40,
                **({"local_directory": str(local_directory)} if local_directory else {}))
            client = distributed.Client(cluster)
    except (OSError, TimeoutError) as e:
        raise EngineError(f"no Dask scheduler answered at {scheduler or 'the local cluster'}: "
                          f"{e}") from None
    try:
        client.get_versions(check=True)
    except Exception as e:  # noqa: BLE001 - distributed raises plain ValueError/Exception
        client.close()
        if cluster is not None:
            cluster.close()
        raise EngineError(f"Dask cluster version mismatch: {e}") from None
    return client, cluster


#: Prefix of the scratch directory of a local Dask cluster (``<tmp>/<prefix><pid>-*``).
DASK_SCRATCH_PREFIX = "tensegrity-dask-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's: alive
        return True
    return True


def sweep_dask_scratch(tmp: str | Path | None = None) -> list[Path]:
    """Remove the scratch directories of local Dask clusters whose driver is dead (a
    driver killed with -9 cannot remove its own); returns what was removed."""
    import shutil

    root = Path(tmp or tempfile.gettempdir())
    gone = []
    for d in root.glob(DASK_SCRATCH_PREFIX + "*"):
        try:
            pid = int(d.name[len(DASK_SCRATCH_PREFIX):].split("-", 1)[0])
        except ValueError:
            continue
        if d.is_dir() and not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            gone.append(d)
    return gone


def _checked_scheduler(address: str) -> str:
    """``address`` normalised, once :func:`scheduler_probe.probe_scheduler` found a Dask
    scheduler there; EngineError (one line) otherwise."""
    from .scheduler_probe import SchedulerProbeError, probe_scheduler

    try:
        return probe_scheduler(address)
    except SchedulerProbeError as e:
        raise EngineError(str(e)) from None


class _Pool:
    """submit(fn, *args) -> future; futures report done; the executor behind is a
    spawned ProcessPoolExecutor (:func:`.lifetime.process_pool`: its workers die with
    this process) or a Dask client. Leaving the block by an exception (a stop signal
    included) kills the local workers at once; the Dask cluster this pool started is
    closed and its scratch directory removed."""

    def __init__(self, engine: str, workers: int, scheduler: str | None):
        self.engine, self.workers, self.scheduler = engine, workers, scheduler
        self._ex: Any = None
        self._cluster: Any = None
        self._scratch: Path | None = None
        self._known: set[str] = set()
        self.address = ""

    def _local(self):
        from .lifetime import process_pool

        return process_pool(self.workers)

    def restart(self) -> None:
        """After a worker process died (the pool is broken): a fresh pool. Dask replaces
        a lost worker by itself (its nanny) and reschedules the task."""
        if self.engine == "local":
            from .lifetime import kill_pool

            kill_pool(self._ex)
            self._ex = self._local()

    def lost_workers(self) -> list[str]:
        """Dask: the workers that left the cluster since the last call (each once)."""
        if self.engine != "dask" or self._ex is None:
            return []
        try:
            now = set(self._ex.scheduler_info().get("workers", {}))
        except Exception:  # noqa: BLE001 - the scheduler itself is gone: said elsewhere
            return []
        lost = sorted(self._known - now)
        self._known = now
        return lost

    def __enter__(self) -> "_Pool":
        if self.engine == "local":
            self._ex = self._local()
            self.address = f"{self.workers} local processes"
            return self
        if not self.scheduler:
            sweep_dask_scratch()
            self._scratch = Path(tempfile.mkdtemp(prefix=f"{DASK_SCRATCH_PREFIX}{os.getpid()}-"))
        self._ex, self._cluster = dask_client(self.workers, self.scheduler,
                                              local_directory=self._scratch)
        self.address = self._ex.scheduler.address
        self.lost_workers()
        return self

    def submit(self, fn: Callable, *args: Any):
        if self.engine == "local":
            return self._ex.submit(fn, *args)
        return self._ex.submit(fn, *args, pure=False)

    def as_completed(self, futures):
        if self.engine == "local":
            from concurrent.futures import as_completed

            return as_completed(futures)
        import distributed

        return distributed.as_completed(futures)

    def close(self, kill: bool = False) -> None:
        if self._ex is not None:
            if self.engine == "local":
                if kill:
                    from .lifetime import kill_pool

                    kill_pool(self._ex)
                else:
                    self._ex.shutdown(cancel_futures=True)
            else:
                self._ex.close()
            self._ex = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        if self._scratch is not None:
            import shutil

            shutil.rmtree(self._scratch, ignore_errors=True)
            self._scratch = None

    def __exit__(self, exc_type, *exc) -> None:
        self.close(kill=exc_type is not None)


def run_engine(config: CampaignConfig, out: str | Path, engine: str = "local",
               scheduler: str | None = None, progress: bool = True,
               summary: list | None = None) -> tuple[list[TrialOutcome], dict]:
    """Run ``config`` on the ``local`` or ``dask`` engine into ``out`` (resumable like a
    graph campaign); returns (outcomes in plan order, report files)."""
    from .graph import out_dir_lock
    from .report import write_report

    if engine not in ENGINES or not ENGINES[engine].in_process:
        raise EngineError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if config.backend != "sim":
        raise EngineError("the local and dask engines run the twin; the robot runs on the "
                          "graph engine (--engine graph --backend hw)")
    with out_dir_lock(out):
        runner = CampaignRunner(config, out, [], progress=False)
        specs = plan(config)
        todo, done = runner.pending(specs)
        results: list[TrialOutcome] = list(done)
        aborted: list[tuple[str, str]] = []
        lost_workers: list[str] = []
        restarts = 0
        bar = _bar(progress, len(todo), config.campaign, engine)

        def summarise() -> CampaignSummary:
            order = {s.trial_id: i for i, s in enumerate(specs)}
            results.sort(key=lambda o: order.get(o.record.trial_id, 1 << 30))
            s = CampaignSummary(planned=[t.trial_id for t in specs],
                                logged=[o.record.trial_id for o in results],
                                counted=sum(o.record.counted for o in results),
                                infeasible=sum(o.record.outcome == "infeasible"
                                               for o in results),
                                aborted=aborted, restarts=restarts,
                                corrupt=list(runner.corrupt), lost_workers=lost_workers)
            if summary is not None:
                summary.append(s)
            return s

        try:
            with _Pool(engine, config.workers, scheduler) as pool:
                pending = dispatch_order(todo)
                for _attempt in range(MAX_ATTEMPTS):  # aborted trials go round again
                    if not pending:
                        break
                    futures = {pool.submit(trial_task, s, config, engine): s for s in pending}
                    pending, broken = [], ""
                    for fut in pool.as_completed(list(futures)):
                        spec = futures[fut]
                        try:
                            outcome, data = fut.result()
                        except Exception as e:  # noqa: BLE001 - a lost worker: run it again
                            # a dead local worker breaks the whole pool: every unfinished
                            # trial fails with it, but the loss is one, not one per trial
                            broken = broken or f"{type(e).__name__}: {e}"
                            pending.append(spec)
                            continue
                        for addr in pool.lost_workers():  # Dask reschedules by itself
                            lost_workers.append(f"Dask worker {addr} left the cluster (its "
                                                "tasks were rescheduled)")
                        if data is None:
                            aborted.append((spec.trial_id, outcome.record.reason))
                            pending.append(spec)
                            continue
                        path = runner.trials_dir / f"{spec.trial_id}.mcap"
                        try:
                            _write_log(path, data)
                        except OSError as e:  # the log cannot be written: nothing can go on
                            raise CampaignError(f"cannot write trial log {path}: "
                                                f"{e.strerror}") from None
                        results.append(TrialOutcome(outcome.record, outcome.extra, path))
                        if bar is not None:
                            bar.update(1)
                            ok = sum(o.record.success for o in results)
                            bar.set_postfix_str(f"success {ok}/{len(results)}")
                    if broken:
                        lost_workers.append(f"{broken} ({len(pending)} unfinished trial(s) "
                                            "went round again)")
                        restarts += 1
                        pool.restart()
        except CampaignError:
            summarise()
            raise
        finally:
            if bar is not None:
                bar.close()
        if pending and len(results) == len(done):  # not one trial came back
            why = lost_workers[-1] if lost_workers else aborted[-1][1]
            raise EngineError(
                f"every worker was lost before it returned a trial ({why}); a "
                f"script that starts the {engine} engine needs an "
                f"`if __name__ == \"__main__\":` guard (its workers are spawned processes "
                f"that import it)")
        summarise()
        return results, write_report(results, out, title=config.campaign)


def run_campaign_on(engine: str, config: CampaignConfig, out: str | Path,
                    namespaces: list[str] | None = None, scheduler: str | None = None,
                    progress: bool = True, summary: list | None = None
                    ) -> tuple[list[TrialOutcome], dict]:
    """Run ``config`` into ``out`` on the engine named ``engine`` (:data:`ENGINES`): the
    ROS graph (on the robots in ``namespaces``, or sim nodes it starts; the operator
    console for the hardware backend) or an in-process engine (``scheduler``: a Dask
    cluster's address). Returns (outcomes in plan order, report files); ``summary``
    receives the end-of-run :class:`~.campaign.CampaignSummary`."""
    if engine not in ENGINES:
        raise EngineError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if ENGINES[engine].in_process:
        return run_engine(config, out, engine, scheduler, progress=progress, summary=summary)
    from .graph import run_campaign

    return run_campaign(config, out, namespaces or None, progress=progress,
                        operator_console=config.backend == "hw", summary=summary)


def _bar(progress: bool, total: int, name: str, engine: str):
    if not progress or not total:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", desc=f"{name} ({engine})", dynamic_ncols=True)
