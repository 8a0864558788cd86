"""One probe trial on this process's twin -- a gait from its start face on one parameter
sample (SI), with the margin of a roll that did not happen and the actuation a roll that
did needed -- and what is computed from probes: a gait's robustness on samples
(:func:`evaluate`), the robot's feasibility on a face, the quasi-static push of each
actuator across an edge, the samples of the campaign's own uncertainty. Used by the
gait search, the studies, the transition model and the navigation study.

No ROS here: it runs on the worker pool's twin (:func:`tensegrity_eval.runtime.pool.twin`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_sim.engine import Physics

from tensegrity_eval.analysis.stats import wilson_interval
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.sampling import correlated_samples, default_marginals, random_samples
from tensegrity_eval.runtime.pool import Pool, executor_settings, twin
from tensegrity_eval.trial.backend import BackendError, LinkLost, TwinBackend
from tensegrity_eval.trial.gait import Gait
from tensegrity_eval.trial.run import Trial, run_trial


class ProbeError(ValueError):
    """A probe that cannot be made: two faces that share no edge."""


#: Scale of the failed-trial margin: a COM this far inside the tipping edge scores -1 [m].
MARGIN_CAP = 0.02


#: Scale of the success margin: the longest stroke from 200 mm (+56 mm) [m].
STROKE_REF = ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH


#: Direction labels: within 45 deg of downhill, of uphill, else across the slope.
DOWNHILL_CONE_DEG = 45.0


# ---- samples ------------------------------------------------------------------------------
def uncertainty_samples(seed: int, n: int, std_factor: float | None = None):
    """``n`` samples of the robustness campaign's own uncertainty model (SI dicts): the
    marginals, sampler and correlation of the default robustness config, a given seed."""
    cfg = load_config("robustness")
    marg = cfg.marginals if std_factor is None else default_marginals(std_factor)
    if cfg.sampler == "random":
        return [s.values for s in random_samples(n, seed, marg)]
    return [s.values for s in correlated_samples(n, seed, marg, cfg.correlation)]


# ---- one trial (runs in a worker) -------------------------------------------------------
@dataclass(frozen=True)
class Probe:
    """What one trial of a candidate reports to the search."""

    face: str
    outcome: str  # success | failure | timeout | infeasible | aborted
    margin: float  # [-1, 1]: see the module docstring
    dx: float  # centroid displacement in the ground plane [m]
    dy: float

    @property
    def success(self) -> bool:
        return self.outcome == TrialOutcome.SUCCESS


#: The search looks at the centre of mass every MARGIN_LOOK s of sim time (its margin's
#: resolution), whatever the executor's poll: the looks do not change the trajectory (the
#: twin advances by whole steps either way, tested).
MARGIN_LOOK = 0.02


def place(backend, start: str, params: Mapping[str, float] | None = None) -> None:
    """Configure the fresh in-process twin behind ``backend`` (a ``TwinBackend(...,
    fresh=True)``: the design point updated with ``params``, sim time 0) and set it down
    on ``start``. Raises what ``configure`` / ``reset`` raise (BackendError: cannot
    stand; LinkLost: diverged)."""
    backend.configure({**(params or {}), "start_face": start})
    backend.reset()


def tipping_edge(start: str, target: str) -> tuple[tuple[int, int], int]:
    """The two nodes shared by adjacent faces, and the start face's third node."""
    desc = robot_description()
    a, b = desc.face(start).nodes, desc.face(target).nodes
    edge = tuple(sorted(set(a) & set(b)))
    third = [x for x in a if x not in edge]
    if len(edge) != 2 or len(third) != 1:
        raise ProbeError(f"{start} and {target} share no edge")
    return (edge[0], edge[1]), third[0]


def edge_margin(physics: Physics, edge: tuple[int, int], third: int) -> float:
    """Signed distance [m] of the centre of mass, projected along gravity onto the
    ground, past the line through the edge nodes (positive: away from the third node)."""
    g = np.asarray(physics.config.gravity_vector)
    def ground(p):
        return (p - p[2] / g[2] * g)[:2]
    com = ground(physics.center_of_mass())
    a, b, c = (ground(physics.P[i]) for i in (*edge, third))
    t = b - a
    nrm = np.array((t[1], -t[0])) / math.hypot(*t)
    if nrm @ (c - a) > 0:
        nrm = -nrm
    return float(nrm @ (com - a))


def probe_trial(task: tuple[tuple[float, ...], str, str, Mapping[str, float]]) -> Probe:
    """Run one gait ``(delta, start, target, parameters)`` from a rebuilt world at sim
    time 0 (:func:`~tensegrity_eval.trial.run.run_trial`, the executor settings of the pool's campaign) and
    report its face, outcome, edge margin and displacement. A ``physics`` entry of the
    parameters runs it on that engine's twin (default: the pool's)."""
    delta, start, target, params = task
    params = dict(params)
    engine = params.pop("physics", None)  # a model-form design may pick the engine
    ph = twin(str(engine) if engine else None)
    edge, third = tipping_edge(start, target)

    class _Margin(TwinBackend):
        margin = -math.inf  # furthest COM distance past the edge [m]
        tip_fraction: float | None = None  # excursion / STROKE_REF when the COM crossed it

        def wait(self, dt: float) -> None:
            ph = self.physics
            steps = max(1, int(round(dt / ph.dt)))
            look = max(1, int(round(MARGIN_LOOK / ph.dt)))
            while steps > 0:  # the same whole steps, looked at every MARGIN_LOOK
                n = min(look, steps)
                super().wait(n * ph.dt)
                steps -= n
                self._look()

        def _look(self) -> None:
            ph = self.physics
            m = edge_margin(ph, edge, third)
            if m > 0 and self.margin <= 0 and self.tip_fraction is None:
                if np.all(ph.targets == ACTUATOR_REST_LENGTH):
                    self.tip_fraction = 1.0  # tipped on the way back
                else:  # the largest excursion from 200 mm, of any actuator
                    L = ph.actuator_lengths()
                    self.tip_fraction = float(min(1.0, np.max(
                        np.abs(np.asarray(L) - ACTUATOR_REST_LENGTH)) / STROKE_REF))
            self.margin = max(self.margin, m)

    backend = _Margin(ph, fresh=True)
    c0: list = []
    r = run_trial(Trial(Gait(0, start, target, tuple(delta)), {**params, "start_face": start}),
                  backend, executor_settings(), ready=lambda: c0.append(ph.centroid()))
    if r.outcome == TrialOutcome.ABORTED and not c0:  # diverged while placing
        return Probe("unknown", "aborted", math.nan, math.nan, math.nan)
    if not c0:  # the sample cannot stand on the start face (or it was refused)
        return Probe("none", "infeasible", math.nan, math.nan, math.nan)
    c1 = ph.centroid()
    if r.outcome == TrialOutcome.SUCCESS:
        tip = backend.tip_fraction if backend.tip_fraction is not None else 1.0
        margin = 1.0 - max(0.0, tip)
    else:
        past = backend.margin if math.isfinite(backend.margin) else -MARGIN_CAP
        margin = min(0.0, max(-1.0, past / MARGIN_CAP))
    return Probe(r.final_face, r.outcome, round(margin, 9), float(c1[0] - c0[0][0]),
                 float(c1[1] - c0[0][1]))


def feasible_on(task: tuple[str, Mapping[str, float]]) -> bool:
    """Whether the sampled robot stands on the start face (the campaign's feasibility)."""
    start, params = task
    try:
        place(TwinBackend(twin(), fresh=True), start, params)
    except (BackendError, LinkLost):
        return False
    return True


def com_response(task: tuple[str, int, float]) -> np.ndarray:
    """Actuate actuator ``i`` (-1: none) by ``d`` [m] from ``start`` at the design point
    and settle; returns the COM projected along gravity onto the ground (x, y) and the
    12 node positions, flattened [m]."""
    start, i, d = task
    ph = twin()
    place(TwinBackend(ph, fresh=True), start)
    if i >= 0:

        ph.set_targets({ACTUATOR_NAMES[i]: ACTUATOR_REST_LENGTH + d})
        ph.run(abs(d) / ACTUATOR_MAX_SPEED + 0.5)
        ph.settle(10.0)
    g = np.asarray(ph.config.gravity_vector)
    com = ph.center_of_mass()
    p = com - com[2] / g[2] * g
    return np.concatenate(([p[0], p[1]], ph.P.ravel()))


def edge_push(response: tuple[np.ndarray, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per face across an edge of the start face: each actuator's quasi-static push of
    the centre of mass across that edge (m per m of dL, A1..A6), from the COM
    ``response`` (J, edge normals) of :func:`quasi_static_response`."""
    J, normals = response
    return {f: normals[f] @ J for f in sorted(normals)}


def edge_normals(start: str, nodes: np.ndarray) -> dict[str, np.ndarray]:
    """Outward unit normal (ground plane) of each edge of ``start``, keyed by the face
    across it, for the reference shape placed on ``start``."""
    out = {}
    for f in robot_description().neighbours(start):
        (a, b), c = tipping_edge(start, f)
        t = nodes[b, :2] - nodes[a, :2]
        nrm = np.array((t[1], -t[0])) / math.hypot(*t)
        if nrm @ (nodes[c, :2] - nodes[a, :2]) > 0:
            nrm = -nrm
        out[f] = nrm
    return out


# ---- evaluation and labels ----------------------------------------------------------------
def direction_label(dx: float, dy: float, downhill: float = 0.0) -> tuple[str, float]:
    """('downhill' | 'uphill' | 'across', angle from downhill [deg, -180..180])."""
    ang = math.degrees(math.atan2(dy, dx) - downhill)
    ang = (ang + 180.0) % 360.0 - 180.0
    if abs(ang) <= DOWNHILL_CONE_DEG:
        return "downhill", ang
    if abs(ang) >= 180.0 - DOWNHILL_CONE_DEG:
        return "uphill", ang
    return "across", ang


def evaluate(pool: Pool, gait: Gait, samples: list[dict],
             probes_out: list | None = None) -> dict[str, Any]:
    """Robustness of ``gait`` on ``samples`` (infeasible samples not counted); the
    per-sample probes are appended to ``probes_out`` when given."""
    probes = pool.map(probe_trial, [(gait.delta, gait.start_face, gait.expected_face, s)
                                    for s in samples])
    if probes_out is not None:
        probes_out.extend(probes)
    counted = [p for p in probes if p.outcome in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE, TrialOutcome.TIMEOUT)]
    wins = [p for p in counted if p.success]
    lo, hi = wilson_interval(len(wins), len(counted)) if counted else (0.0, 1.0)
    dx = float(np.mean([p.dx for p in wins])) if wins else math.nan
    dy = float(np.mean([p.dy for p in wins])) if wins else math.nan
    label, ang = direction_label(dx, dy) if wins else ("none", math.nan)
    return {"successes": len(wins), "trials": len(counted),
            "infeasible": sum(p.outcome == TrialOutcome.INFEASIBLE for p in probes),
            "rate": len(wins) / len(counted) if counted else 0.0,
            "ci_low": round(lo, 4), "ci_high": round(hi, 4),
            "direction": label, "angle_deg": round(ang, 1),
            "displacement_m": [round(dx, 4), round(dy, 4)],
            "distance_m": round(math.hypot(dx, dy), 4) if wins else math.nan}
