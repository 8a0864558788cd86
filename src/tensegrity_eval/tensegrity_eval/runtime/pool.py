"""Where the in-process twin's work runs: one worker pool and one twin per process.

* :class:`Pool` -- the one pool of the project: ``workers`` spawned processes of this
  machine (``local``; :func:`.lifetime.process_pool`: they ignore SIGINT and die with
  this process), the workers of a Dask cluster (``dask``: a ``LocalCluster`` bound to
  127.0.0.1, or a user's scheduler), or this process itself (one worker, ``inline``).
  ``submit`` / ``as_completed`` for a driver that handles each result (the campaign's,
  :class:`~tensegrity_eval.runtime.runner.CampaignRunner`), ``map`` for the studies (results in submission
  order, so nothing depends on scheduling). Every task runs with the pool's *trial
  context*: the physics engine and the executor settings of the campaign it serves.
* :func:`twin` -- this process's twin per engine (and time step), reused: every trial
  starts from a rebuilt world, bit-identical to a fresh twin (tested).

No ROS here, and none imported: the local and Dask executors run without a ROS graph
(tested in a subprocess).
"""
from __future__ import annotations

import os
import shutil
import tempfile
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from tensegrity_sim.config import SimConfig
from tensegrity_sim.engine import Physics
from tensegrity_sim.registry import DEFAULT_ENGINE, ENGINE_NAMES
from tensegrity_sim.twin import make_twin

from tensegrity_eval.runtime.lifetime import kill_pool, process_pool
from tensegrity_eval.runtime.scheduler_probe import SchedulerProbeError, probe_scheduler
from tensegrity_eval.trial.executor import ExecutorSettings


#: Where a pool's tasks may run (the campaign executors add ``graph``, :mod:`.executors`).
POOL_MODES = ("local", "dask")
#: Pinned in requirements (the ``dask`` extra): what the Dask executor was built and tested on.
DASK_HINT = "pip install 'distributed==2026.11.0' (tensegrity_eval's dask extra)"
#: Prefix of the scratch directory of a local Dask cluster (``<tmp>/<prefix><pid>-*``).
DASK_SCRATCH_PREFIX = "tensegrity-dask-"


class RuntimeSetupError(RuntimeError):
    """A pool cannot run: no cluster at the address, a version mismatch, no Dask, an
    unknown pool mode."""


class WorkerLost(RuntimeError):
    """A task's worker process died (or left the cluster) before it returned."""


# ---- the trial context and the twin of this process -----------------------------------------
@dataclass(frozen=True)
class TrialContext:
    """What a task's trials run with: the physics engine of the twin and the gait
    executor's settings (the campaign's: a pool sets them around each task,
    :func:`in_context`)."""

    physics: str = DEFAULT_ENGINE
    executor: ExecutorSettings = field(default_factory=ExecutorSettings)


#: The trial context outside any task (frozen: nothing can change it).
DEFAULT_CONTEXT = TrialContext()
#: The trial context of the running task (a context variable, set and reset around each
#: task by :func:`in_context`; :data:`DEFAULT_CONTEXT` outside any task).
_TRIAL_CONTEXT: ContextVar[TrialContext] = ContextVar("trial_context",
                                                      default=DEFAULT_CONTEXT)


class Twins:
    """This process's twins, one per (engine, SimConfig overrides), built on first use and
    reused: every trial starts from a rebuilt world, bit-identical to a fresh twin."""

    def __init__(self) -> None:
        self._twins: dict[tuple, Physics] = {}

    def get(self, physics: str, **overrides: Any) -> Physics:
        key = (physics, tuple(sorted(overrides.items())))
        if key not in self._twins:
            self._twins[key] = make_twin(SimConfig(physics=physics, **overrides))
        return self._twins[key]

    @contextmanager
    def replaced(self, physics: str, twin: Physics, **overrides: Any) -> Iterator[Physics]:
        """``twin`` serves (``physics``, ``overrides``) for the ``with`` block (then is
        closed); the twin it replaced serves again after it."""
        key = (physics, tuple(sorted(overrides.items())))
        old = self._twins.get(key)
        self._twins[key] = twin
        try:
            yield twin
        finally:
            twin.close()
            if old is None:
                del self._twins[key]
            else:
                self._twins[key] = old


#: The twins of this process (its workers each have their own).
TWINS = Twins()


def twin(physics: str | None = None, **overrides: Any) -> Physics:
    """This process's twin on ``physics`` (default: the trial context's engine) with the
    SimConfig ``overrides`` it is built with (a time step), one per combination, reused:
    every trial starts from a rebuilt world, bit-identical to a fresh twin."""
    return TWINS.get(physics or _TRIAL_CONTEXT.get().physics, **overrides)


def trial_context() -> TrialContext:
    """The trial context of the running task (outside a task: the defaults)."""
    return _TRIAL_CONTEXT.get()


def executor_settings() -> ExecutorSettings:
    """The executor settings of this process's trials (the pool's: the campaign's)."""
    return _TRIAL_CONTEXT.get().executor


def in_context(physics: str, executor: ExecutorSettings, fn: Callable, *args: Any):
    """Run ``fn(*args)`` with this process's trials on ``physics`` with ``executor``
    (picklable: the pool's workers, local or Dask, run it); the context before is
    restored after it."""
    token = _TRIAL_CONTEXT.set(TrialContext(physics, executor))
    try:
        return fn(*args)
    finally:
        _TRIAL_CONTEXT.reset(token)


# ---- Dask ------------------------------------------------------------------------------------
def dask_client(workers: int, scheduler: str | None = None,
                local_directory: str | Path | None = None):
    """(client, cluster or None): a client of the scheduler at ``scheduler``, or of a new
    ``LocalCluster`` of ``workers`` single-threaded processes with the scheduler, the
    workers and the dashboard on 127.0.0.1 (the dashboard on a free port). Raises
    RuntimeSetupError at once for a missing Dask, no scheduler or a version mismatch."""
    try:
        import distributed
    except ImportError:
        raise RuntimeSetupError(f"the dask executor needs Dask distributed: {DASK_HINT}") from None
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
        raise RuntimeSetupError(f"no Dask scheduler answered at "
                                f"{scheduler or 'the local cluster'}: {e}") from None
    try:
        client.get_versions(check=True)
    except Exception as e:  # noqa: BLE001 - distributed raises plain ValueError/Exception
        client.close()
        if cluster is not None:
            cluster.close()
        raise RuntimeSetupError(f"Dask cluster version mismatch: {e}") from None
    return client, cluster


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
    scheduler there; RuntimeSetupError (one line) otherwise."""
    try:
        return probe_scheduler(address)
    except SchedulerProbeError as e:
        raise RuntimeSetupError(str(e)) from None


# ---- the pool --------------------------------------------------------------------------------
class _Done:
    """A finished task run in this process (the inline pool's future)."""

    def __init__(self, fn: Callable, args: tuple):
        self._value: Any = None
        self._error: BaseException | None = None
        try:
            self._value = fn(*args)
        except Exception as e:  # noqa: BLE001 - handed to the caller in result()
            self._error = e

    def result(self):
        if self._error is not None:
            raise self._error
        return self._value


class Pool:
    """Runs tasks of the in-process twin on ``workers`` (see the module docstring), each
    with the trial context ``physics`` / ``executor``. ``inline``: one worker runs in this
    process (the studies; a campaign isolates its trials in processes, so a crash loses a
    worker, not the run). Leaving the block by an exception (a stop signal included)
    kills the local workers at once; a Dask cluster this pool started is closed and its
    scratch directory removed. ``progress(k)``: called as ``map`` tasks finish."""

    def __init__(self, workers: int, mode: str = "local", scheduler: str | None = None,
                 physics: str = DEFAULT_ENGINE, executor: ExecutorSettings | None = None,
                 progress: Callable[[int], None] | None = None, inline: bool = True):
        if mode not in POOL_MODES:
            raise RuntimeSetupError(f"a pool runs on {' or '.join(POOL_MODES)}, got {mode!r}")
        if physics not in ENGINE_NAMES:
            raise RuntimeSetupError(f"physics must be one of {', '.join(ENGINE_NAMES)}, "
                                    f"got {physics!r}")
        self.workers, self.mode, self.scheduler = max(1, workers), mode, scheduler
        self.physics = physics  #: the physics engine every task runs on
        self.executor = executor or ExecutorSettings()  #: the executor settings of every task
        self.progress = progress or (lambda k: None)
        self.inline = inline and mode == "local" and self.workers == 1
        self.trials = 0  #: tasks ``map`` ran
        self._ex: Any = None
        self._cluster: Any = None
        self._scratch: Path | None = None
        self._known: set[str] = set()
        self.address = ""

    def __enter__(self) -> "Pool":
        if self.inline:
            self.address = "this process"
        elif self.mode == "local":

            self._ex = process_pool(self.workers)  # its workers die with this process
            self.address = f"{self.workers} local processes"
        else:
            if not self.scheduler:
                sweep_dask_scratch()
                self._scratch = Path(tempfile.mkdtemp(
                    prefix=f"{DASK_SCRATCH_PREFIX}{os.getpid()}-"))
            self._ex, self._cluster = dask_client(self.workers, self.scheduler,
                                                  local_directory=self._scratch)
            self.address = self._ex.scheduler.address
            self.lost_workers()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(kill=exc_type is not None)

    def submit(self, fn: Callable, *args: Any):
        """A future of ``fn(*args)`` run in the trial context; its ``result()`` raises
        :class:`WorkerLost` when the worker died first."""
        task = partial(in_context, self.physics, self.executor, fn)
        if self.inline:
            return _Done(task, args)
        if self.mode == "local":
            return self._ex.submit(task, *args)
        return self._ex.submit(task, *args, pure=False)

    def as_completed(self, futures):
        """``futures`` as they finish."""
        if self.inline:
            return iter(futures)
        if self.mode == "local":

            return as_completed(futures)
        import distributed

        return distributed.as_completed(futures)

    @staticmethod
    def result(future):
        """The future's value; WorkerLost when its worker died (a broken local pool, a
        Dask worker that left), the task's own exception otherwise."""
        try:
            return future.result()
        except BrokenProcessPool as e:
            raise WorkerLost(f"{type(e).__name__}: {e}") from None
        except Exception as e:
            if type(e).__module__.startswith("distributed"):  # KilledWorker, CommClosedError
                raise WorkerLost(f"{type(e).__name__}: {e}") from None
            raise

    def map(self, fn: Callable, tasks: Sequence) -> list:
        """``[fn(t) for t in tasks]`` on the workers, in submission order."""
        tasks = list(tasks)
        if not tasks:
            return []
        futs = []
        for t in tasks:
            f = self.submit(fn, t)
            if self.inline:
                self.progress(1)
            elif self.mode == "local":
                f.add_done_callback(lambda _f: self.progress(1))
            futs.append(f)
        if self.mode == "dask" and not self.inline:
            for f in futs:
                f.add_done_callback(lambda _f: self.progress(1))
            out = self._ex.gather(futs)  # in submission order
        else:
            out = [f.result() for f in futs]
        self.trials += len(tasks)
        return out

    def restart(self) -> None:
        """After a worker process died (the local pool is broken): a fresh pool. Dask
        replaces a lost worker by itself (its nanny) and reschedules the task."""
        if self.mode == "local" and not self.inline:

            kill_pool(self._ex)
            self._ex = process_pool(self.workers)

    def lost_workers(self) -> list[str]:
        """Dask: the workers that left the cluster since the last call (each once)."""
        if self.mode != "dask" or self._ex is None:
            return []
        try:
            now = set(self._ex.scheduler_info().get("workers", {}))
        except Exception:  # noqa: BLE001 - the scheduler itself is gone: said elsewhere
            return []
        lost = sorted(self._known - now)
        self._known = now
        return lost

    def close(self, kill: bool = False) -> None:
        if self._ex is not None:
            if self.mode == "local":
                if kill:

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

            shutil.rmtree(self._scratch, ignore_errors=True)
            self._scratch = None
