"""Time-step convergence of trial outcomes: the same trials at dt, dt/2, dt/4.

``tensegrity-eval convergence`` runs the base gaits (scale 1.0) on the robustness
campaign's samples in the in-process twin at each time step, and compares every trial's
outcome (success or not, and the final face) with the finest step. A time step is
*converged* when its per-trial outcomes (a sample's feasibility included) agree with the
finest one on at least
:data:`MIN_AGREEMENT` of the trials and every gait's success rate is within
:data:`MAX_RATE_DIFF` of the finest one's. The command also counts trials that ended
resting on fewer than three nodes (a two-node rest is an artefact of too much rolling
resistance; a physical robot falls off its support line).

Only the time step differs between the runs: the servo runs at its own period (10 ms)
whatever the step, and every trial's twin is reconfigured and reset exactly like a fresh
one (tested), so a difference is the integrator's.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from tensegrity_msgs_py.interfaces import NOT_COUNTED, TrialOutcome
from tensegrity_sim.registry import time_step_overrides

from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.config import CampaignConfig
from tensegrity_eval.campaigns.plans import TrialSpec
from tensegrity_eval.runtime.pool import Pool, executor_settings, twin
from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_eval.trial.run import Trial, run_trial


MIN_AGREEMENT = 0.95
MAX_RATE_DIFF = 0.04
FIELDS = ("dt_ms", "gait_id", "sample", "outcome", "final_face", "touching", "travel_m")


class ConvergenceError(RuntimeError):
    """A convergence run that could not do what it was asked."""


@dataclass(frozen=True)
class TrialPoint:
    dt: float
    gait_id: int
    sample: int
    outcome: str
    final_face: str
    touching: int  # nodes touching the ground at the end of the trial
    travel: float

    @property
    def key(self) -> tuple[int, int]:
        return (self.gait_id, self.sample)

    @property
    def counted(self) -> bool:
        """In the success rates: as a campaign counts (a diverged trial is not)."""
        return self.outcome not in NOT_COUNTED


def convergence_trial(task) -> TrialPoint:
    """One trial (:func:`~tensegrity_eval.trial.run.run_trial`, the campaign's executor settings) on this
    worker process's twin for time step ``dt`` (:func:`~tensegrity_eval.runtime.pool.twin`, reused)."""
    dt, gait, sample, parameters, physics = task
    # the engine's own largest step is the one studied
    ph = twin(physics, **time_step_overrides(physics, dt))
    r = run_trial(Trial(gait, {**parameters, "start_face": gait.start_face}), TwinBackend(ph),
                  executor_settings())
    if r.outcome == TrialOutcome.ABORTED:  # on the twin only a divergence aborts (Diverged)
        return TrialPoint(dt, gait.gait_id, sample, "diverged", "none", 0, math.nan)
    obs = ph.observe()
    if r.outcome in (TrialOutcome.INFEASIBLE, TrialOutcome.REJECTED):
        return TrialPoint(dt, gait.gait_id, sample, "infeasible", obs.face, len(obs.touching),
                          math.nan)
    return TrialPoint(dt, gait.gait_id, sample, r.outcome, r.final_face, len(obs.touching),
                      r.travel)


def base_specs(config: CampaignConfig) -> list[TrialSpec]:
    """The campaign's trials restricted to its base gaits (scale 1.0)."""
    return [s for s in plan(config) if s.gait.base_id == s.gait.gait_id]


def run(config: CampaignConfig, dts: Sequence[float], workers: int = 2,
        on_result: Callable[[TrialPoint], None] | None = None) -> list[TrialPoint]:
    """Every base-gait trial of ``config`` at every time step in ``dts`` [s]."""
    specs = base_specs(config)
    if not specs:
        raise ConvergenceError("no base gaits (scale 1.0) among the selected gaits")
    tasks = [(dt, s.gait, s.sample, s.parameters, config.physics) for dt in dts for s in specs]
    out: list[TrialPoint] = []

    # workers die with this process; killed on leaving by an exception
    with Pool(workers, physics=config.physics, executor=config.executor) as pool:
        for f in pool.as_completed([pool.submit(convergence_trial, t) for t in tasks]):
            p = pool.result(f)
            out.append(p)
            if on_result is not None:
                on_result(p)
    if len(out) != len(tasks):
        raise ConvergenceError(f"{len(tasks) - len(out)} of {len(tasks)} trials did not run")
    return sorted(out, key=lambda p: (-p.dt, p.gait_id, p.sample))


@dataclass(frozen=True)
class StepSummary:
    dt: float
    agreement: float  # fraction of trials with the same outcome and final face as finest
    compared: int
    max_rate_diff: float  # largest |success-rate difference| to the finest step
    rates: dict[int, float]
    short_rests: int  # trials that ended resting on fewer than three nodes
    infeasible: int
    diverged: int = 0  # trials in which the twin blew up numerically

    @property
    def converged(self) -> bool:
        return (self.agreement >= MIN_AGREEMENT and self.max_rate_diff <= MAX_RATE_DIFF + 1e-12
                and self.diverged == 0)


def _same(a: TrialPoint, b: TrialPoint) -> bool:
    """Same result: both feasible with the same success and final face, or both not
    counted for the same reason (a sample feasible at one step only is a disagreement)."""
    if not (a.counted and b.counted):
        return a.outcome == b.outcome
    return (a.outcome == TrialOutcome.SUCCESS) == (b.outcome == TrialOutcome.SUCCESS) and a.final_face == b.final_face


def summarise(points: Sequence[TrialPoint]) -> list[StepSummary]:
    """Per time step: agreement with the finest step, success rates, short rests."""
    dts = sorted({p.dt for p in points}, reverse=True)
    finest = {p.key: p for p in points if p.dt == dts[-1]}
    out = []
    for dt in dts:
        mine = {p.key: p for p in points if p.dt == dt}
        both = [k for k in mine if k in finest]
        agree = sum(_same(mine[k], finest[k]) for k in both)
        counted = [k for k in both if mine[k].counted and finest[k].counted]
        rates, diffs = {}, []
        for gid in sorted({k[0] for k in mine}):
            keys = [k for k in counted if k[0] == gid]
            if not keys:
                continue
            r = sum(mine[k].outcome == TrialOutcome.SUCCESS for k in keys) / len(keys)
            rf = sum(finest[k].outcome == TrialOutcome.SUCCESS for k in keys) / len(keys)
            rates[gid] = r
            diffs.append(abs(r - rf))
        short = sum(1 for p in mine.values() if p.counted and p.touching < 3)
        out.append(StepSummary(dt, agree / len(both) if both else math.nan, len(both),
                               max(diffs, default=math.nan), rates, short,
                               sum(p.outcome == TrialOutcome.INFEASIBLE for p in mine.values()),
                               sum(p.outcome == TrialOutcome.DIVERGED for p in mine.values())))
    return out


def chosen_step(summary: Sequence[StepSummary]) -> float | None:
    """The largest time step that is converged (the finest always agrees with itself)."""
    ok = [s.dt for s in summary[:-1] if s.converged]
    return max(ok) if ok else None


def table(summary: Sequence[StepSummary]) -> str:
    gids = sorted({g for s in summary for g in s.rates})
    head = ("| dt [ms] | trials compared | per-trial agreement with finest | max success-rate "
            "difference [pp] | rests on < 3 nodes | infeasible | diverged | "
            + " | ".join(f"gait {g}" for g in gids) + " |")
    lines = [head, "|" + "---|" * (7 + len(gids))]
    for s in summary:
        lines.append(f"| {s.dt * 1e3:g} | {s.compared} | {100 * s.agreement:.1f} % | "
                     f"{100 * s.max_rate_diff:.1f} | {s.short_rests} | {s.infeasible} | "
                     f"{s.diverged} | "
                     + " | ".join(f"{100 * s.rates.get(g, math.nan):.0f} %" for g in gids) + " |")
    return "\n".join(lines)


def points_csv(points: Sequence[TrialPoint]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FIELDS)
    for p in points:
        w.writerow([f"{p.dt * 1e3:g}", p.gait_id, p.sample, p.outcome, p.final_face, p.touching,
                    repr(p.travel)])
    return buf.getvalue()


def load_points(path: str | Path) -> list[TrialPoint]:
    """The trials of an earlier run, from its convergence_trials.csv."""
    out = []
    try:
        with open(path, newline="") as fh:
            for row in csv.DictReader(fh):
                out.append(TrialPoint(float(row["dt_ms"]) * 1e-3, int(row["gait_id"]),
                                      int(row["sample"]), row["outcome"], row["final_face"],
                                      int(row["touching"]), float(row["travel_m"])))
    except (OSError, KeyError, ValueError) as e:
        raise ConvergenceError(f"cannot read convergence trials {path}: {e}") from None
    if not out:
        raise ConvergenceError(f"{path} holds no trials")
    return out


def write(points: Sequence[TrialPoint], out_dir: str | Path, header: str = "") -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence_trials.csv").write_text(points_csv(points))
    summary = summarise(points)
    dt = chosen_step(summary)
    md = ["# Time-step convergence", "", header, "", table(summary), "",
          f"Converged: per-trial agreement >= {100 * MIN_AGREEMENT:.0f} % and every success rate "
          f"within {100 * MAX_RATE_DIFF:.0f} pp of the finest step. Largest converged step: "
          + (f"**{dt * 1e3:g} ms**." if dt is not None else "**none** of the coarser steps.")]
    (out / "convergence.md").write_text("\n".join(md) + "\n")
    return out / "convergence.md"


def summarise_again(report_dir: str | Path, header: str) -> tuple[Path, list[StepSummary]]:
    """The report of an earlier run in ``report_dir`` rebuilt from its
    convergence_trials.csv (no trial runs): convergence.md's first paragraph says where
    the trials came from (the earlier report's first paragraph, else "an earlier run")
    and then ``header`` (how it was summarised again). Returns (convergence.md, summary)."""
    d = Path(report_dir)
    points = load_points(d / "convergence_trials.csv")
    old = d / "convergence.md"
    first = old.read_text().splitlines()[2] if old.exists() else ""
    path = write(points, d, f"Trials: {first.strip() or 'an earlier run'} {header}")
    return path, summarise(points)
