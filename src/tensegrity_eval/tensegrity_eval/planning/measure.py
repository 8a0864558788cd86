"""Measuring the transition model on the twin: every directional gait from its canonical
face on samples of the campaign's uncertainty, at each slope direction, on a worker pool
(:func:`measure_model`; ``tensegrity-eval plan-model``).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import TrialOutcome

from tensegrity_eval.analysis.stats import wilson_interval
from tensegrity_eval.planning.model import GaitResponse, TransitionModel, rot_z, wrap_angle, heading
from tensegrity_eval.runtime.pool import executor_settings, twin
from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_eval.trial.gait import Gait, GaitLibrary
from tensegrity_eval.trial.probe import uncertainty_samples
from tensegrity_eval.trial.run import Trial, run_trial


def model_samples(seed: int, n: int, slope: float) -> list[dict[str, float]]:
    """``n`` samples of the campaign's uncertainty (SI dicts, :func:`.search.
    uncertainty_samples` of ``seed``) on a ground of ``slope`` [rad]: each sample's
    slope shifted by ``slope`` - the design slope (the transition model's samples)."""
    shift = slope - P.design_values()["slope"]
    return [{**s, "slope": s["slope"] + shift} for s in uncertainty_samples(seed, n)]


# ---- measuring the model ------------------------------------------------------------------
def response_trial(task: tuple[Gait, float, Mapping[str, float]]) -> tuple[str, str, float, float, float]:
    """One run of canonical gait ``gait`` with the slope falling towards ``theta_c``
    (:func:`~tensegrity_eval.trial.run.run_trial` on a fresh twin, the executor settings of the pool's
    campaign): (outcome, final face, displacement dx, dy and end heading, both relative
    to the heading the robot settled at on its start face [m, rad])."""
    gait, theta_c, params = task
    ph = twin()
    start: list = []  # (centroid, heading) once the robot stands on its start face

    def ready() -> None:  # the settled start is a few degrees off 0
        start.append((ph.centroid(), heading(gait.start_face, ph.P)))

    values = {**params, "slope_direction": wrap_angle(theta_c), "start_face": gait.start_face}
    r = run_trial(Trial(gait, values), TwinBackend(ph, fresh=True), executor_settings(), ready)
    if not start:  # not placed: diverged (aborted), or the sample cannot stand there
        outcome, face = ("aborted", "unknown") if r.outcome == TrialOutcome.ABORTED else ("infeasible", "none")
        return (outcome, face, math.nan, math.nan, math.nan)
    c0, psi0 = start[0]
    c1 = ph.centroid()
    yaw = wrap_angle(heading(r.final_face, ph.P) - psi0)
    d = rot_z(-psi0) @ np.array((c1[0] - c0[0], c1[1] - c0[1], 0.0))
    return (r.outcome, r.final_face, float(d[0]), float(d[1]), yaw)


def _mean_motion(rows) -> tuple[float, float, float]:
    """Mean (dx, dy, end yaw) of response rows, the yaw as a circular mean; rows with a
    non-finite motion (no state at the end) are left out, (0, 0, 0) if none is left."""
    ok = [r for r in rows if all(math.isfinite(v) for v in r[2:5])]
    if not ok:
        return (0.0, 0.0, 0.0)
    return (round(float(np.mean([r[2] for r in ok])), 5), round(float(np.mean([r[3] for r in ok])), 5),
            round(math.atan2(float(np.mean(np.sin([r[4] for r in ok]))),
                             float(np.mean(np.cos([r[4] for r in ok])))), 5))


def measure_model(directional: GaitLibrary, directions: Sequence[float],
                  samples: Sequence[Mapping[str, float]], pool, slope: float,
                  provenance: Mapping[str, Any] | None = None) -> TransitionModel:
    """Run every directional gait on ``samples`` at every slope direction (in-process
    twin) and fit the transition model."""
    tasks = [(g, th, s) for g in directional.gaits for th in directions for s in samples]
    out = pool.map(response_trial, tasks)
    responses = []
    k = 0
    for g in directional.gaits:
        p, ci, disp, yaw, fails, trials, motion = [], [], [], [], [], [], []
        for _th in directions:
            rows = out[k:k + len(samples)]
            k += len(samples)
            counted = [r for r in rows if r[0] in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE, TrialOutcome.TIMEOUT)]
            wins = [r for r in counted if r[0] == TrialOutcome.SUCCESS]
            n = len(counted)
            p.append(len(wins) / n if n else 0.0)
            ci.append(wilson_interval(len(wins), n) if n else (0.0, 1.0))
            disp.append((float(np.mean([r[2] for r in wins])), float(np.mean([r[3] for r in wins])))
                        if wins else (0.0, 0.0))
            ys = [r[4] for r in wins if math.isfinite(r[4])]
            yaw.append(math.atan2(np.mean(np.sin(ys)), np.mean(np.cos(ys))) if ys else 0.0)
            f: dict[str, int] = {}
            fm: dict[str, tuple[float, float, float]] = {}
            lost = [r for r in counted if r[0] != TrialOutcome.SUCCESS]
            for face in sorted({r[1] for r in lost}):
                ends = [r for r in lost if r[1] == face]
                f[face] = len(ends)
                fm[face] = _mean_motion(ends)
            fails.append(f)
            motion.append(fm)
            trials.append(n)
        responses.append(GaitResponse(g, tuple(directions), tuple(p), tuple(ci), tuple(disp),
                                      tuple(yaw), tuple(fails), tuple(trials), tuple(motion)))
    return TransitionModel(responses, slope, 0.0, dict(provenance or {}))
