"""Where a campaign's trials run: the executors, and the one entry point over them.

* ``graph`` -- sim (or hardware) nodes through the ROS graph (:mod:`.graph`), the sim
  nodes in lock-step (:class:`~tensegrity_eval.runtime.runner.BackendExecutor` over their backends);
* ``local`` -- the in-process twin on spawned worker processes of this machine;
* ``dask`` -- the in-process twin on the workers of a Dask distributed cluster: a
  ``LocalCluster`` on this machine (bound to 127.0.0.1, dashboard included) or, with
  ``scheduler``, a user's cluster (dask-jobqueue on SLURM/PBS, Kubernetes, ...).

Every executor runs :func:`~tensegrity_eval.campaigns.campaign.run_campaign_trial`
(:func:`~tensegrity_eval.trial.run.run_trial`) on a
backend that behaves as a lock-stepped sim node, with the campaign's executor
settings: the same config and seed give the same trials, bit for bit, on every executor
and any number of workers (tested). One driver runs them all
(:class:`~tensegrity_eval.runtime.runner.CampaignRunner`: resume, retries, lost workers, progress, summary).
On ``local`` and ``dask`` a task returns the trial record and its MCAP log as bytes (no
shared filesystem needed); the driver writes the log atomically, so resuming,
``report``, ``replay`` and other readers treat the trials of every executor alike.

(An executor was called a campaign *engine* until the physics engines had a registry
of their own: ``--engine`` is kept as an alias of ``--executor``, and a trial log still
records its executor under the metadata key ``engine``, as every earlier log does.)
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from tensegrity_msgs_py.interfaces import RobotKind

from tensegrity_eval.campaigns.analyses import write_report
from tensegrity_eval.campaigns.campaign import run_campaign_trial
from tensegrity_eval.campaigns.config import CampaignConfig, CampaignError
from tensegrity_eval.campaigns.plans import LoggedTrial, TrialSpec
from tensegrity_eval.logs.mcaplog import publish_log_bytes
from tensegrity_eval.runtime.pool import Pool, RuntimeSetupError, WorkerLost, twin
from tensegrity_eval.runtime.runner import CampaignRunner, out_dir_lock
from tensegrity_eval.trial.backend import TwinBackend


@dataclass(frozen=True)
class ExecutorSpec:
    """Where a campaign's trials run: one entry of :data:`EXECUTORS`, the one place an
    executor is named (the CLI's ``--executor`` choices and help read it)."""

    name: str
    description: str  #: what runs the trials, for the help and the docs
    in_process: bool  #: the in-process twin (no ROS graph): run by :func:`run_executor`


#: The campaign executors, by name (the first is the CLI's default).
EXECUTORS: dict[str, ExecutorSpec] = {e.name: e for e in (
    ExecutorSpec("graph", "sim/hw nodes through ROS 2", in_process=False),
    ExecutorSpec("local", "the in-process twin on worker processes", in_process=True),
    ExecutorSpec("dask", "the in-process twin on a Dask cluster (a 127.0.0.1 LocalCluster of "
           "--workers, or --scheduler)", in_process=True),
)}


def executors_markdown() -> str:
    """The docs table of the campaign executors (:data:`EXECUTORS`)."""
    lines = ["| executor | where the trials run | ROS graph |", "|---|---|---|"]
    lines += [f"| `{e.name}` | {e.description} | {'no' if e.in_process else 'yes'} |"
              for e in EXECUTORS.values()]
    return "\n".join(lines)


class ExecutorError(RuntimeError):
    """An executor cannot run: no cluster at the address, a version mismatch, no Dask."""


def trial_task(spec: TrialSpec, config: CampaignConfig, executor: str = "local"
               ) -> tuple[LoggedTrial, bytes | None]:
    """Run one trial on this process's twin (:func:`~tensegrity_eval.runtime.pool.twin`):
    (outcome without a path, its log's bytes; None for an aborted trial)."""
    b = TwinBackend(twin(config.physics))  # a backend holds no state between trials
    with tempfile.TemporaryDirectory(prefix="tensegrity-trial-") as d:
        o = run_campaign_trial(spec, b, config, Path(d), executor=executor)
        data = o.path.read_bytes() if o.path is not None else None
    return LoggedTrial(o.record, o.extra, None), data


class ProcessExecutor:
    """The ``local`` and ``dask`` campaign executors: :func:`trial_task` on the
    :class:`~tensegrity_eval.runtime.pool.Pool` (every trial in a worker process, never in the driver, so a
    crash loses a worker, not the run); the driver writes each log. A lost worker breaks
    the round; the pool is replaced and the unfinished trials go round again."""

    def __init__(self, config: CampaignConfig, trials_dir: Path, executor: str = "local",
                 scheduler: str | None = None):
        self.name = executor
        self.config, self.trials_dir = config, trials_dir
        self.pool = Pool(config.workers, executor, scheduler, physics=config.physics,
                         executor=config.executor, inline=False)
        self.restarts = 0

    def __enter__(self) -> "ProcessExecutor":
        try:
            self.pool.__enter__()
        except RuntimeSetupError as e:
            raise ExecutorError(str(e)) from None
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.pool.__exit__(exc_type, *exc)

    def submit(self, spec: TrialSpec):
        return self.pool.submit(trial_task, spec, self.config, self.name)

    def as_completed(self, futures):
        return self.pool.as_completed(futures)

    def result(self, future) -> tuple[LoggedTrial, bool]:
        try:
            outcome, data = self.pool.result(future)
        except WorkerLost:
            raise
        except Exception as e:  # noqa: BLE001 - whatever ended the task: run it again
            raise WorkerLost(f"{type(e).__name__}: {e}") from None
        if data is None:  # aborted: it runs again
            return outcome, True
        path = self.trials_dir / f"{outcome.record.trial_id}.mcap"
        try:  # atomically, as the graph executor's TrialLog: a failed write leaves no .part
            publish_log_bytes(path, data)
        except OSError as e:  # the log cannot be written: nothing can go on
            raise CampaignError(f"cannot write trial log {path}: {e.strerror}") from None
        return LoggedTrial(outcome.record, outcome.extra, path), False

    def restart(self) -> None:
        self.pool.restart()
        self.restarts += 1

    def lost_workers(self) -> list[str]:
        return self.pool.lost_workers()

    def total_loss(self, why: str) -> ExecutorError:
        return ExecutorError(f"every worker was lost before it returned a trial ({why}); a script that "
                f"starts the {self.name} executor needs an `if __name__ == \"__main__\":` guard "
                "(its workers are spawned processes that import it)")


def run_executor(config: CampaignConfig, out: str | Path, executor: str = "local",
               scheduler: str | None = None, progress: bool = True,
               summary: list | None = None, namespaces: Sequence[str] | None = None,
               **graph_options) -> tuple[list[LoggedTrial], dict]:
    """Run ``config`` on ``executor`` (one of :data:`EXECUTORS`) into ``out``, resumable;
    returns (outcomes in plan order, report files). ``summary`` (a list), if given,
    receives the run's :class:`~.campaign.CampaignSummary`: the caller must check
    ``complete``. ``namespaces`` and ``graph_options`` (the graph executor's: the robots
    to run on, the node, ``operator_console``, ``on_trial``) go to
    :func:`.graph.run_campaign`; the ROS graph is imported only for it."""
    if executor not in EXECUTORS:
        raise ExecutorError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if not EXECUTORS[executor].in_process:  # the ROS graph
        from tensegrity_eval.runtime.graph import run_campaign

        return run_campaign(config, out, namespaces=namespaces, progress=progress,
                            summary=summary, **graph_options)
    if config.backend != RobotKind.SIM:
        raise ExecutorError("the local and dask executors run the twin; the robot runs on the "
                            "graph executor (--executor graph --backend hw)")
    with out_dir_lock(out):
        runner = CampaignRunner(config, out, ProcessExecutor(config, Path(out) / "trials",
                                                             executor, scheduler),
                                progress=progress)
        results = runner.run_into(summary)
        return results, write_report(results, out, title=config.campaign)
