"""Campaigns: the paper's sensitivity (tornado) and robustness (correlated sampling) runs.

A campaign is a list of trials -- (gait, parameter sample) pairs, planned by its kind
(:mod:`.analyses`, :mod:`.plans`) from its config (:mod:`.config`, read by
:mod:`.loading`) -- run on one or more backends, each trial logged to its own MCAP file
(see :mod:`..logs.mcaplog`). This module runs and reads them: the trials the step
cannot carry (said before a run), one trial on a backend into its log
(:func:`run_campaign_trial`, with the robot's faults and the tainted trials), the
outcomes of a trials folder and a run's summary. Rerunning the same campaign into the
same directory resumes it: trials whose log is complete are skipped, unfinished ones
(``.part``) are discarded and run again.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from tensegrity_msgs_py.interfaces import RobotKind, TrialOutcome, TrialRecord
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.divergence import step_stability

from tensegrity_eval import code_version
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.config import CampaignConfig
from tensegrity_eval.campaigns.plans import LoggedTrial, TrialSpec, trial_extra, trial_values
from tensegrity_eval.campaigns.sampling import for_engine
from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.index import ValidatedLogs
from tensegrity_eval.logs.mcaplog import NAMESPACE_KEY, TrialLog, quarantine, trial_files
from tensegrity_eval.trial.backend import (FAULT_CLASSES, Diverged, ForeignTraffic, RobotChanged,
                                           RobotFault, fault_reason)
from tensegrity_eval.trial.executor import TrialResult
from tensegrity_eval.trial.run import Trial, run_trial


def unstable_trials(config: CampaignConfig, specs: Sequence[TrialSpec] | None = None
                    ) -> list[tuple[str, str]]:
    """The planned twin trials (``specs``, default the whole plan) whose configuration
    puts the twin's explicit cables at or beyond their stability limit at its physics
    step (:func:`tensegrity_sim.divergence.step_stability`, from the configuration alone:
    no twin is built): (trial id, why), for a campaign to say before it runs that these
    parameters make the step unstable (such a trial diverges, and is recorded
    ``diverged``). Empty on hardware."""
    if config.backend != RobotKind.SIM:
        return []


    out = []
    verdicts: dict[tuple, str | None] = {}
    for spec in plan(config) if specs is None else specs:
        values = for_engine({"physics": config.physics, **trial_values(spec, config)})
        values.pop("start_face", None)  # the same cables on every face
        key = tuple(sorted((k, repr(v)) for k, v in values.items()))
        if key not in verdicts:
            try:
                verdicts[key] = step_stability(SimConfig().with_values(values))
            except (SimConfigError, ValueError):
                verdicts[key] = None  # refused by the twin: the trial says why
        why = verdicts[key]
        if why is not None:
            out.append((spec.trial_id, why))
    return out


def unstable_text(unstable: Sequence[tuple[str, str]], planned: int) -> str:
    """The warning a campaign prints before it runs, for :func:`unstable_trials`."""
    return (f"WARNING: {len(unstable)} of {planned} planned trial(s) put the twin's cables "
            f"beyond their stability limit at its step, e.g. {unstable[0][0]}: "
            f"{unstable[0][1]}; such a trial diverges (recorded as diverged, not counted) "
            "or, just beyond the limit, runs on with a bounded numerical oscillation of "
            "the payload box (counted; docs/simulation.md, 'Divergence'): a smaller "
            "time_step, or a narrower parameter range, runs them inside the limit")


def warn_unstable(config: CampaignConfig, say: Callable[[str], None]) -> None:
    """Say (``say(text)``), before a campaign runs, which of its trials put the twin's
    step beyond the cables' stability limit (nothing for a hardware campaign)."""
    unstable = unstable_trials(config)
    if unstable:
        say(unstable_text(unstable, len(plan(config))))


def run_campaign_trial(spec: TrialSpec, backend, config: CampaignConfig, trials_dir: Path,
                       log_messages: bool = True, executor: str = "graph") -> LoggedTrial:
    """Run one trial of the campaign on ``backend`` (:func:`~tensegrity_eval.trial.run.run_trial` with the
    config's executor settings), log every message of it and commit its record
    (``executor``: where it runs, recorded in the log's metadata under the key ``engine``,
    as every earlier log has it). An aborted trial's log
    is dropped (it runs again), a tainted one -- another node's commands reached the
    robot, or the robot was interrupted (a firmware watchdog stop, a link drop and
    reconnect, a firmware restart, a lifecycle deactivation, another robot on its port)
    -- kept in ``trials/tainted/`` with the reason."""
    extra = trial_extra(spec, config.analysis)
    extra["engine"] = executor
    if config.backend == RobotKind.SIM:  # which physics engine the twin ran on, which actuation design
        extra["physics"] = config.physics
        extra.update(config.actuation_design())
        extra["face_sensor"] = config.face_sensor
        if config.model_form:
            extra["model_form"] = config.model_form_design()
    namespace = getattr(backend, "namespace", None)
    if namespace:  # the robot's namespace: the log's topics are fully qualified under it
        extra[NAMESPACE_KEY] = namespace
    path = trials_dir / f"{spec.trial_id}.mcap"
    wall0 = time.perf_counter()
    t0 = backend.now()
    with TrialLog(path) as log:
        if log_messages:
            backend.begin_log(log.write)
        try:
            result = run_trial(Trial(spec.gait, trial_values(spec, config)), backend,
                               config.executor)
        finally:
            if log_messages:
                backend.end_log()
        # every command that reached the robot during the trial must be the campaign's:
        # one that was not (a late one the executor did not see) taints the trial
        take_foreign = getattr(backend, "take_foreign", None)
        foreign = take_foreign() if take_foreign is not None else []
        if foreign and not result.reason.startswith(ForeignTraffic.fault):
            result = TrialResult("aborted", fault_reason(
                ForeignTraffic(backend.foreign_text(foreign))), "unknown")
        # and nothing may have interrupted the robot, whatever the trial's outcome looked
        # like: a firmware watchdog stop (the link stalled mid-gait), a link drop and
        # reconnect, a firmware restart, a lifecycle deactivation
        take_fault = getattr(backend, "take_robot_fault", None)
        interrupted = take_fault() if take_fault is not None else None
        if config.backend == RobotKind.HW:  # which robot ran it (its firmware's identity)
            try:
                rs = backend.robot_state()
            except Exception:  # noqa: BLE001 - a malformed state names no robot
                rs = None
            if rs is not None and rs.firmware:
                extra[ROBOT_FIRMWARE_KEY] = rs.firmware
        if interrupted and not result.reason.startswith(RobotFault.fault):
            result = TrialResult("aborted", fault_reason(RobotFault(interrupted)), "unknown")
        if (result.outcome == TrialOutcome.ABORTED and result.reason.startswith(Diverged.fault)
                and spec.diverged_before and config.backend == RobotKind.SIM):
            result = TrialResult("diverged", f"{result.reason} (again on a fresh retry: "
                                 "these parameters make the twin diverge; not counted)",
                                 "unknown", result.travel, result.duration, result.phases)
        record = TrialRecord(
            campaign=config.campaign, trial_id=spec.trial_id, gait_id=spec.gait.gait_id,
            start_face=spec.gait.start_face, expected_face=spec.gait.expected_face,
            final_face=result.final_face, parameters=spec.parameters, seed=config.seed,
            outcome=result.outcome, reason=result.reason, travel=result.travel,
            duration=time.perf_counter() - wall0,
            sim_duration=(round(backend.now() * 1e9) - round(t0 * 1e9)) / 1e9,  # exact on ns
            code_version=code_version(), backend=config.backend)
        if record.outcome == TrialOutcome.ABORTED:
            if foreign or interrupted or result.reason.startswith((RobotFault.fault,
                                                                    RobotChanged.fault)):
                # kept for inspection (with the commands that arrived, or the states of
                # the stop), outside the trials a resume or report reads; it runs again
                log.commit(record, extra, dest=tainted_path(trials_dir, spec.trial_id))
            else:
                log.abandon()  # an unfinished trial is never counted; it runs again on resume
            return LoggedTrial(record, extra, None)
        return LoggedTrial(record, extra, log.commit(record, extra))


#: A hardware trial's log metadata key for the robot that ran it (RobotState.firmware:
#: version, capabilities, actuators and STATE rate from its HELLO).
ROBOT_FIRMWARE_KEY = "robot_firmware"


#: Where a tainted trial's log is kept (``trials/tainted/``): never read as a result.
TAINTED_DIR = "tainted"


def tainted_path(trials_dir: Path, trial_id: str) -> Path:
    """A new file in ``trials/tainted/`` for an attempt of ``trial_id`` (never overwriting)."""
    d = Path(trials_dir) / TAINTED_DIR
    k = 0
    while True:
        p = d / (f"{trial_id}.mcap" if k == 0 else f"{trial_id}.{k}.mcap")
        if not p.exists():
            return p
        k += 1


def load_outcomes(trials_dir: Path, bad: list[tuple[Path, str]] | None = None,
                  unmovable: list[tuple[Path, str]] | None = None) -> list[LoggedTrial]:
    """Every valid trial log in ``trials_dir`` (see
    :func:`~tensegrity_eval.logs.mcaplog.validate_trial_file`; a log validated before and
    unchanged since is answered from the folder's index, :mod:`~tensegrity_eval.logs.index`). A bad
    file is moved to ``trials/corrupt/`` and appended to ``bad`` as (new path, reason);
    when ``bad`` is None a bad file raises LogError instead. A bad file that cannot be
    moved (a read-only ``trials/``) raises LogError naming it, the reason it is bad and
    why it stays (a resume must not write over it) -- unless ``unmovable`` is given
    (``report``, which only reads): then it is left in place and appended there as
    (path, reason)."""
    out = []
    with ValidatedLogs(trials_dir) as index:  # a log validated before is not read again
        for p in trial_files(trials_dir):
            try:
                record, extra = index.validate(p)
            except LogError as e:
                if bad is None:
                    raise
                try:
                    bad.append((quarantine(p), str(e)))
                except OSError as q:
                    why = (f"{e}; it cannot be moved to {p.parent / 'corrupt'}: "
                           f"{q.strerror or q}")
                    if unmovable is None:
                        raise LogError(f"{why} (make {p.parent} writable, or move the file "
                                       "away, and run again)") from None
                    unmovable.append((p, why))
                continue
            out.append(LoggedTrial(record, extra, p))
    return out


@dataclass
class CampaignSummary:
    """What a campaign run did, against what it was asked."""

    planned: list[str]
    logged: list[str]  # planned trials with a valid log now
    counted: int
    infeasible: int
    aborted: list[tuple[str, str]]  # aborted attempts: (trial id, reason); ids may repeat
    restarts: int
    corrupt: list[tuple[Path, str]]
    #: worker processes lost (local and Dask executors), one entry per loss: its cause and
    #: how many unfinished trials went round again (not charged an attempt each)
    lost_workers: list[str] = field(default_factory=list)
    #: robots the campaign stopped running trials on, and why (another robot answered on
    #: one's port): their remaining trials are missing, resumable
    stopped: list[str] = field(default_factory=list)
    #: trials the twin diverged on twice (recorded ``diverged``: done, never counted),
    #: per gait id
    diverged_gaits: dict[int, int] = field(default_factory=dict)
    #: logged trials the robot or the twin refused (``rejected``): (trial id, reason);
    #: not counted, so the campaign is not complete; they run again on resume
    rejected: list[tuple[str, str]] = field(default_factory=list)

    @property
    def diverged(self) -> int:
        """How many trials the twin diverged on twice."""
        return sum(self.diverged_gaits.values())

    @property
    def missing(self) -> list[str]:
        have = set(self.logged)
        return [t for t in self.planned if t not in have]

    @property
    def complete(self) -> bool:
        """Every planned trial is counted, or said to be infeasible or diverged."""
        return not self.missing and not self.rejected

    def faults(self) -> dict[str, int]:
        """Aborted attempts by fault class (``link lost``, ``foreign traffic``, ...), and
        the lost workers: the faults of the run, kept apart from the infeasible samples."""
        out: dict[str, int] = {}
        for _, why in self.aborted:
            cls = next((f for f in FAULT_CLASSES if why.startswith(f)), "other")
            out[cls] = out.get(cls, 0) + 1
        if self.lost_workers:
            out["worker lost"] = out.get("worker lost", 0) + len(self.lost_workers)
        return out

    def text(self, command_hint: str = "run the same command again") -> str:
        lines = [f"trials: {len(self.planned)} planned, {len(self.logged)} logged, {self.counted} "
                 f"counted, {self.infeasible} infeasible, "
                 + (f"{self.diverged} diverged, " if self.diverged else "")
                 + (f"{len(self.rejected)} rejected, " if self.rejected else "")
                 + f"{len(self.aborted)} aborted attempt(s), {self.restarts} worker restart(s)"]
        faults = self.faults()
        if faults:
            lines.append("faults of the run (aborted, run again; infeasible samples are not "
                         "faults): " + ", ".join(f"{k} {v}" for k, v in faults.items()))
        for tid, why in self.aborted:
            lines.append(f"aborted {tid}: {why}")
        for why in self.lost_workers:
            lines.append(f"worker lost: {why}")
        for why in self.stopped:
            lines.append(f"STOPPED on a robot: {why}")
        for path, why in self.corrupt:
            lines.append(f"bad trial log moved to {path}: {why}")
        for tid, why in self.rejected:
            lines.append(f"rejected {tid}: {why}")
        if self.diverged:
            per_gait = ", ".join(f"gait {g}: {n}" for g, n in sorted(self.diverged_gaits.items()))
            lines.append(f"{self.diverged} trial(s) diverged twice on the twin (recorded as "
                         f"diverged, not counted; report.md lists them)"
                         + (f": {per_gait}" if per_gait else ""))
        if self.missing or self.rejected:
            shown = ", ".join(self.missing[:10]) + (" ..." if len(self.missing) > 10 else "")
            what = [f"{len(self.missing)} planned trial(s) did not run: {shown}"] \
                if self.missing else []
            if self.rejected:
                what.append(f"{len(self.rejected)} trial(s) were rejected and not counted "
                            "(they run again; fix what refused them first)")
            lines.append(f"INCOMPLETE: {'; '.join(what)}; {command_hint} to resume "
                         "(finished trials are kept)")
        return "\n".join(lines)
