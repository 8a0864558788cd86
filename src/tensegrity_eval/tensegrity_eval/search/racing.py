"""Gait search for robustness: racing over the campaign's own uncertainty, per direction.

The paper generated its gaits with a genetic algorithm over strut actuations evaluated
by dynamic simulation. Its table is not available; what matters for a robustness study
is that the search optimises *robustness*, not the nominal roll. An earlier search here
scored 3 mildly perturbed parameter sets: every candidate scored 3/3, the objective
saturated and the search optimised its tie-breaker (a small actuation) -- every gait
ended on the edge of tipping. This search:

* **Objective** -- success rate over ``samples`` (>= 24) parameter samples drawn from
  the campaign's own uncertainty distribution (the robustness config's marginals,
  sampler and correlation) with a seed different from the campaign's; the same samples
  for every candidate (common random numbers). Samples on which the robot cannot stand
  on the start face are dropped first (they say nothing about a gait, exactly as the
  campaign does not count them).
* **Tie-breakers** -- the TO->TC candidates saturate (24 of 24), so what breaks their
  ties decides their gaits. Two keys, in order:

  1. *stress rate*: among the candidates of a direction tied at its best full-set rate,
     the :data:`STRESS_TOP` best by margin are re-run on the same samples with their
     actuation scaled by :data:`STRESS_SCALE` (the study's smallest scale, 0.6: "the
     gait must still roll when the actuators deliver 60 %") and ranked by that rate
     (the others of the tie rank after them);
  2. *margin*, the mean over the samples of a per-trial value in [-1, 1]: for a trial
     that did not roll onto the target, how far the centre of mass (projected along
     gravity onto the ground) got towards the tipping edge -- the edge shared by the
     start and target faces -- as (distance past the edge) / :data:`MARGIN_CAP`, in
     [-1, 0]; for a trial that did, 1 - (the largest actuator excursion from 200 mm
     when the centre of mass crossed the edge) / :data:`STROKE_REF` (56 mm), in [0, 1]:
     a gait that tips early in absolute stroke needs little actuation, whatever it
     commands (a tip during the return phase counts 0). Unlike the fraction of the
     *commanded* stroke used before (sessions 1-9), it does not reward commanding the
     stroke ends, and it does not depend on which actuators are used, so a gait and the
     gait with one actuator left out are measured on one scale (the necessity rule).

* **Every used actuator matters, by a rule** (:data:`RULES`, ``SearchSettings.rule``;
  an arm of the F1 experiment, each rule searched into its own library): ``design``
  (:func:`necessity`) -- at the design point, leaving out any one of its actuators
  either stops the roll onto its target or costs at least :data:`NECESSITY_MARGIN` of
  design-point margin (2.8 mm more excursion before the tip), a threshold set above what
  a known-inert actuator costs (the previous library's gait 4 is its gait 1 plus A3 at
  +56 mm: leaving A3 out costs 0.025, 0.539 vs 0.514, and changes no outcome on any of
  the study's 45 samples on either engine); ``outcome`` (:func:`outcome_necessity`) --
  leaving it out changes whether the gait rolls onto its target on at least
  ``outcome_k`` of the search samples; ``none``. Each actuator count is searched on its
  own (its set and lengths jointly), so nesting is a result, not a construction
  (reported per direction) -- except that from n = 4 on a cell is also seeded with the
  (n-1)-actuator winner plus each unused actuator, so a nested winner may be that seed.
* **Encoding** -- a candidate is a set of ``n`` actuators and their dL, each of
  magnitude >= :data:`MIN_ACTUATION` (so every actuator a gait claims to use moves at
  least 10 mm even in the 0.6-scaled study gait) and within the 156-256 mm stroke.
* **Racing (successive halving), an equal budget per cell** -- from each canonical
  start face and each n, a scrambled Sobol screen of ``screen`` candidates at the design
  point sorts candidates by the face they roll onto (the *direction*; a *cell* is a
  start face, target and n), with per face the COM-seeded actuations and the face's
  (n-1)-actuator winner plus each unused actuator (:func:`nested_candidates`). Each
  cell's candidates are raced (those extensions first, then the seeded, then the screen,
  up to ``race_cap``): all get ``rungs[0]`` samples, the best third (ranked by success
  rate, then margin) the next rung, up to the last but one. A refinement generation then
  perturbs the best ``parents`` (Gaussian, ``sigma`` on their actuators) into
  ``children`` each; children that still reach the face at the design point are raced
  the same way. Then the cell's budget (:func:`select_finalists`): the first
  ``finalists`` of all its candidates (deepest rung first, then by rank) that pass the
  rule run on the full set; the best of them wins.
* **Independent evaluation** -- each winner is re-run on ``eval_samples`` samples of a
  third seed (neither the search's nor the campaign's); the library records that
  success rate and its Wilson 95 % CI, the rolling direction relative to the slope and
  the mean ground displacement.

Every trial starts at sim time 0 on a rebuilt world, so its result is bit-identical to
a fresh twin whatever the worker ran before (tested): a search is reproducible from its
seed on any number of workers. Every evaluated candidate is logged (``search_log``), so
the distribution of objective values at each rung can be inspected for saturation.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from scipy.stats import qmc

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.symmetry import CANONICAL_FACES
from tensegrity_msgs_py.robot import robot_description

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.trial.gait import ACTUATOR_COUNTS, SCALES, Gait, GaitLibrary
from tensegrity_eval.runtime.pool import Pool
from tensegrity_eval.analysis.stats import wilson_interval
from tensegrity_sim.registry import DEFAULT_ENGINE, ENGINE_NAMES
from tensegrity_sim.engine import Physics

#: The rules every used actuator of a finalist must satisfy, by name (SearchSettings.rule;
#: each is an arm of the F1 experiment, searched into its own library; docs/gaits.md says
#: what each means physically).
RULES = {
    "none": "no rule: every candidate that rolls onto its target at the design point "
            "competes (an n-actuator gait may be an (n-1)-actuator one plus an actuator "
            "that changes nothing)",
    "outcome": "leaving any one used actuator out changes the outcome (onto the target or "
               "not) of at least outcome_k of the search samples, either way",
    "design": "at the design point, leaving any one used actuator out stops the roll onto "
              "the target or costs >= NECESSITY_MARGIN of margin",
}

#: Gait type -> the canonical face its gaits start from (symmetry.CANONICAL_FACES).
CANONICAL = {f"{k}-{'TO' if k == 'TC' else 'TC'}": f for k, f in CANONICAL_FACES.items()}
#: Smallest |dL| of a used actuator in a base gait [m]: 10 mm at the smallest scale.
MIN_ACTUATION = 0.010 / min(SCALES)
DL_MIN = ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH  #: -44 mm
DL_MAX = ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH  #: +56 mm
#: Scale of the failed-trial margin: a COM this far inside the tipping edge scores -1 [m].
MARGIN_CAP = 0.02
#: Scale of the success margin: the longest stroke from 200 mm (+56 mm) [m].
STROKE_REF = DL_MAX
#: An actuator matters if leaving it out costs at least this design-point margin (1).
NECESSITY_MARGIN = 0.05
#: The stress tie-breaker: this many tied candidates per direction, actuation x scale.
STRESS_TOP = 3
STRESS_SCALE = min(SCALES)
#: Direction labels: within 45 deg of downhill, of uphill, else across the slope.
DOWNHILL_CONE_DEG = 45.0


class SearchError(RuntimeError):
    """The search could not do what it was asked; the text says what to change."""


@dataclass(frozen=True)
class SearchSettings:
    """Budget and seeds of a search (see the module docstring)."""

    seed: int = seeds.SEARCH  #: search samples (not the campaign's seeds.CAMPAIGN)
    eval_seed: int = seeds.SEARCH_EVAL  #: independent evaluation samples
    samples: int = 24
    eval_samples: int = 50
    screen: int = 128  #: a power of 2 (scrambled Sobol balance)
    race_cap: int = 27
    rungs: tuple[int, ...] = (3, 8, 24)
    keep: float = 1 / 3
    parents: int = 3
    children: int = 4
    seed_sets: int = 4  #: actuator sets seeded per direction from the COM response
    seed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5)
    sigma: float = 0.006  #: [m]
    workers: int = 2
    #: where the probe trials run, an in-process executor (runtime/executors.py) and so the
    #: pool's mode: local processes, or "dask" (a Dask cluster)
    pool_mode: str = "local"
    scheduler: str | None = None  #: dask: a running scheduler's address (else a LocalCluster)
    physics: str = DEFAULT_ENGINE  #: the twin's physics engine (tensegrity_sim.registry)
    start_faces: tuple[str, ...] = tuple(CANONICAL_FACES.values())  #: TC-6, TO-5
    counts: tuple[int, ...] = ACTUATOR_COUNTS
    #: how the executor runs every probe: the robustness campaign's (the study it serves)
    executor: ExecutorSettings = field(default_factory=gait_executor_settings)
    #: what every used actuator of a finalist must satisfy (:data:`RULES`): an arm of the
    #: experiment, each searched into its own library
    rule: str = "design"
    #: the outcome rule's k: leaving an actuator out changes >= k search samples' outcomes
    outcome_k: int = 2
    #: the cell's budget: candidates per (start face, target, n) evaluated on every
    #: search sample, each passing the rule (fewer only where fewer exist; logged)
    finalists: int = 4
    #: the most candidates per cell the rule is checked on before the cell is short
    rule_checks: int = 16

    def validated(self) -> "SearchSettings":
        def need(ok, name, msg):
            if not ok:
                raise SearchError(f"search setting '{name}': {msg}")
        need(self.samples >= 1, "samples", "must be >= 1")
        need(self.eval_samples >= 1, "eval_samples", "must be >= 1")
        need(self.seed != self.eval_seed, "eval_seed", "must differ from seed (the "
             "evaluation must not reuse the search samples)")
        need(len(self.rungs) >= 1 and list(self.rungs) == sorted(set(self.rungs))
             and self.rungs[-1] == self.samples, "rungs",
             f"increasing sample counts ending at samples={self.samples}, got {self.rungs}")
        need(self.screen >= 1 and self.race_cap >= 1, "screen", "must be >= 1")
        need(0 < self.keep <= 1, "keep", "a fraction in (0, 1]")
        need(self.workers >= 1, "workers", "must be >= 1")
        need(self.sigma > 0, "sigma", "must be > 0")
        need(self.rule in RULES, "rule", f"one of {', '.join(RULES)}")
        need(self.rule != "outcome" or 1 <= self.outcome_k <= self.samples, "outcome_k",
             f"a count of search samples, 1..{self.samples}")
        need(self.finalists >= 1, "finalists", "must be >= 1")
        need(self.rule_checks >= self.finalists, "rule_checks", "must be >= finalists")
        need(self.physics in ENGINE_NAMES, "physics", f"one of {', '.join(ENGINE_NAMES)}")
        desc = robot_description()
        for f in self.start_faces:
            desc.face(f)
        for n in self.counts:
            need(1 <= n <= 6, "counts", f"actuator counts lie in 1..6, got {n}")
        return self


# ---- encoding -----------------------------------------------------------------------------
def _allowed(u: float) -> float:
    """Map u in [0, 1] onto the allowed dL set [DL_MIN, -MIN] U [MIN, DL_MAX], uniformly."""
    neg = -MIN_ACTUATION - DL_MIN
    pos = DL_MAX - MIN_ACTUATION
    x = u * (neg + pos)
    return DL_MIN + x if x < neg else MIN_ACTUATION + (x - neg)


def decode(u: Sequence[float], n: int) -> tuple[float, ...]:
    """A point of [0, 1)^7 -> actuation dL of A1..A6 [m] with exactly ``n`` used:
    u[0] picks the actuator set (uniformly among the C(6, n)), u[1..6] the lengths."""
    subsets = list(itertools.combinations(range(6), n))
    used = subsets[min(len(subsets) - 1, int(u[0] * len(subsets)))]
    return tuple(round(_allowed(float(u[1 + i])), 6) if i in used else 0.0 for i in range(6))


def project(delta: Iterable[float]) -> tuple[float, ...]:
    """The nearest valid actuation with the same used set (|dL| >= MIN, within stroke)."""
    out = []
    for d in delta:
        if d == 0.0:
            out.append(0.0)
            continue
        d = min(DL_MAX, max(DL_MIN, d))
        if abs(d) < MIN_ACTUATION:
            d = math.copysign(MIN_ACTUATION, d)
        out.append(round(float(d), 6))
    return tuple(out)


# ---- samples ------------------------------------------------------------------------------
def uncertainty_samples(seed: int, n: int, std_factor: float | None = None):
    """``n`` samples of the robustness campaign's own uncertainty model (SI dicts): the
    marginals, sampler and correlation of the default robustness config, a given seed."""
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.sampling import correlated_samples, default_marginals, random_samples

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
        raise SearchError(f"{start} and {target} share no edge")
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
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.runtime.pool import executor_settings, twin
    from tensegrity_eval.trial.run import Trial, run_trial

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
    from tensegrity_eval.trial.backend import BackendError, LinkLost, TwinBackend
    from tensegrity_eval.runtime.pool import twin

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
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.runtime.pool import twin

    start, i, d = task
    ph = twin()
    place(TwinBackend(ph, fresh=True), start)
    if i >= 0:
        from tensegrity_msgs_py.robot import ACTUATOR_NAMES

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


def seeded_candidates(J: np.ndarray, normal: np.ndarray, n: int, subsets: int,
                      fractions: Sequence[float]) -> list[tuple[float, ...]]:
    """Actuations that push the COM towards one edge, from the quasi-static response
    ``J`` (2 x 6, COM shift per metre of dL): rank the actuator sets by the predicted
    COM shift across the edge with every used actuator at its stroke end in its helpful
    direction; for the best ``subsets`` sets, that extreme actuation scaled by each of
    ``fractions`` (never below MIN_ACTUATION)."""
    gain = normal @ J  # COM shift across the edge per metre of each dL
    best = np.where(gain > 0, DL_MAX, DL_MIN)
    sets = sorted(itertools.combinations(range(6), n),
                  key=lambda S: (-sum(gain[i] * best[i] for i in S), S))
    out = []
    for S in sets[:subsets]:
        for fr in fractions:
            out.append(project([best[i] * fr if i in S else 0.0 for i in range(6)]))
    return out


# ---- racing -------------------------------------------------------------------------------
@dataclass
class Candidate:
    """One actuation raced towards one target face; probes[k] is its trial on sample k,
    stress[k] the same trial with the actuation x STRESS_SCALE (only for tied leaders);
    ``necessary`` is None until :func:`necessity` has looked at it."""

    key: str
    delta: tuple[float, ...]
    target: str
    origin: str  # "screen" or "child of <key>"
    probes: list[Probe] = field(default_factory=list)
    stress: list[Probe] = field(default_factory=list)
    necessary: bool | None = None
    why: str = ""  # necessity: what leaving each actuator out did

    @property
    def rate(self) -> float:
        return sum(p.success for p in self.probes) / len(self.probes) if self.probes else 0.0

    @property
    def stress_rate(self) -> float:
        """Success rate at STRESS_SCALE; -1 when not stressed (ranks after those that were)."""
        return sum(p.success for p in self.stress) / len(self.stress) if self.stress else -1.0

    @property
    def margin(self) -> float:
        return float(np.mean([p.margin for p in self.probes])) if self.probes else -1.0

    def rank_key(self):
        return (-self.rate, -self.stress_rate, -self.margin, self.key)


def _without(delta: Sequence[float], i: int) -> tuple[float, ...]:
    return tuple(0.0 if k == i else float(d) for k, d in enumerate(delta))


def necessity(pool: Pool, cands: Sequence[Candidate], start: str) -> None:
    """Set ``necessary`` and ``why`` of each candidate (one batch): at the design point,
    the candidate must roll onto its target, and leaving out any one used actuator must
    either not roll onto it or lose at least :data:`NECESSITY_MARGIN` of margin."""
    from tensegrity_msgs_py.robot import ACTUATOR_NAMES

    design = P.design_values()
    todo = [c for c in cands if c.necessary is None]
    tasks, owners = [], []
    for c in todo:
        tasks.append((c.delta, start, c.target, design))
        owners.append((c, -1))
        for i, d in enumerate(c.delta):
            if d != 0.0:
                tasks.append((_without(c.delta, i), start, c.target, design))
                owners.append((c, i))
    full: dict[str, Probe] = {}
    loo: dict[str, list[tuple[int, Probe]]] = {c.key: [] for c in todo}
    for (c, i), pr in zip(owners, pool.map(probe_trial, tasks), strict=True):
        if i < 0:
            full[c.key] = pr
        else:
            loo[c.key].append((i, pr))
    for c in todo:
        f = full[c.key]
        if not f.success:
            c.necessary, c.why = False, f"does not roll onto {c.target} at design ({f.face})"
            continue
        notes, ok = [], True
        for i, pr in loo[c.key]:
            name = ACTUATOR_NAMES[i]
            if not pr.success:
                notes.append(f"{name}: needed ({pr.outcome} without it)")
            elif f.margin - pr.margin >= NECESSITY_MARGIN:
                notes.append(f"{name}: margin {f.margin:.3f} vs {pr.margin:.3f} without it")
            else:
                ok = False
                notes.append(f"{name}: inert (margin {f.margin:.3f} vs {pr.margin:.3f})")
        c.necessary, c.why = ok, "; ".join(notes)


def outcome_necessity(pool: Pool, cands: Sequence[Candidate], start: str,
                      samples: Sequence[Mapping[str, float]], k: int,
                      push: Mapping[str, Sequence[float] | np.ndarray] | None = None) -> None:
    """Set ``necessary`` and ``why`` of each candidate by the outcome rule: leaving out
    any one used actuator must change whether the gait rolls onto its target on at least
    ``k`` of the search ``samples`` (either way: an actuator whose removal helps matters
    too). Each candidate must have its probes on every sample. The actuators are left
    out one per round over all candidates at once (one batch), the weakest push across
    the candidate's edge first (``push``: per target, A1..A6); the first inert one ends
    that candidate's check (the rest are not needed to refuse it)."""
    from tensegrity_msgs_py.robot import ACTUATOR_NAMES

    todo = [c for c in cands if c.necessary is None]
    queue: dict[int, list[int]] = {}
    for c in todo:
        if len(c.probes) < len(samples):
            raise SearchError(f"candidate {c.key} has {len(c.probes)} of {len(samples)} probes")
        gain = push.get(c.target) if push else None
        used = [i for i, d in enumerate(c.delta) if d != 0.0]
        queue[id(c)] = sorted(used, key=lambda i: abs(gain[i])) if gain is not None else used
    notes: dict[int, list[str]] = {id(c): [] for c in todo}
    alive = list(todo)
    while alive:
        tasks, owners = [], []
        for c in alive:
            i = queue[id(c)].pop(0)
            for j, smp in enumerate(samples):
                tasks.append((_without(c.delta, i), start, c.target, smp))
                owners.append((c, i, j))
        flips: dict[int, list[int]] = {}
        for (c, i, j), pr in zip(owners, pool.map(probe_trial, tasks), strict=True):
            lost_gained = flips.setdefault(id(c), [i, 0, 0])
            if c.probes[j].success and not pr.success:
                lost_gained[1] += 1
            elif pr.success and not c.probes[j].success:
                lost_gained[2] += 1
        going = []
        for c in alive:
            i, lost, gained = flips[id(c)]
            what = f"{lost} lost, {gained} gained of {len(samples)} without it"
            if lost + gained >= k:
                notes[id(c)].append(f"{ACTUATOR_NAMES[i]}: changes {lost + gained} ({what})")
                if queue[id(c)]:
                    going.append(c)
                else:
                    c.necessary, c.why = True, "; ".join(notes[id(c)])
            else:
                rest = " ".join(ACTUATOR_NAMES[x] for x in queue[id(c)])
                notes[id(c)].append(f"{ACTUATOR_NAMES[i]}: inert under uncertainty ({what})"
                                    + (f"; not checked: {rest}" if rest else ""))
                c.necessary, c.why = False, "; ".join(notes[id(c)])
        alive = going


def _run_to(pool: Pool, cands: Sequence[Candidate], k: int, start: str,
            samples: Sequence[Mapping[str, float]]) -> None:
    """Give every candidate its probes on the first ``k`` samples (one batch)."""
    tasks, owners = [], []
    for c in cands:
        for j in range(len(c.probes), k):
            tasks.append((c.delta, start, c.target, samples[j]))
            owners.append(c)
    for c, p in zip(owners, pool.map(probe_trial, tasks), strict=True):
        c.probes.append(p)


def select_finalists(pool: Pool, order: Mapping[str, Sequence[Candidate]], start: str,
                     samples: Sequence[Mapping[str, float]], settings: SearchSettings,
                     log: list[dict], stage: str, n: int,
                     push: Mapping[str, Sequence[float] | np.ndarray] | None = None
                     ) -> dict[str, list[Candidate]]:
    """The cell's budget: per target, the first ``settings.finalists`` candidates of
    ``order`` that pass ``settings.rule`` (:data:`RULES`), each evaluated on every
    search sample, ranked (``push``: the outcome rule's order of the actuators, per
    target, :func:`outcome_necessity`). The rule is checked in that order on at most
    ``settings.rule_checks`` candidates per target, lazily and over all targets at once
    (keeps the pool busy): ``design`` before the full set (it needs only design-point
    trials), ``outcome`` after it (it needs the full set's outcomes)."""
    full = len(samples)
    pending = {f: list(cs) for f, cs in order.items()}
    checked: dict[str, list[Candidate]] = {f: [] for f in order}
    kept: dict[str, list[Candidate]] = {f: [] for f in order}
    cap = settings.rule_checks if settings.rule != "none" else math.inf
    while True:
        batch = []
        for f, cs in pending.items():
            need = min(settings.finalists - len(kept[f]), cap - len(checked[f]))
            if need > 0 and cs:
                take = cs[:int(need)]
                pending[f] = cs[len(take):]
                checked[f] += take
                batch += take
        if not batch:
            break
        if settings.rule == "design":
            necessity(pool, batch, start)
            _run_to(pool, [c for c in batch if c.necessary], full, start, samples)
        else:
            _run_to(pool, batch, full, start, samples)
            if settings.rule == "outcome":
                outcome_necessity(pool, batch, start, samples, settings.outcome_k, push)
            else:
                for c in batch:
                    c.necessary, c.why = True, "no rule"
        if settings.rule != "none":
            for c in batch:
                log.append(_log_row(stage, "necessity", start, c))
        kept = {f: [c for c in checked[f] if c.necessary][:settings.finalists]
                for f in order}
    for f, cs in kept.items():
        cs.sort(key=Candidate.rank_key)
        for c in cs:
            log.append(_log_row(stage, f"rung{len(settings.rungs) - 1}", start, c))
        log.append({"stage": stage, "rung": "budget", "start_face": start, "target_face": f,
                    "n_actuators": n, "candidate": "",
                    "origin": "", "samples": full, "successes": "", "rate": "",
                    "margin": "", "necessary": "",
                    "note": f"{len(cs)} of {settings.finalists} finalist(s) on all {full} "
                            f"samples (rule {settings.rule}); {len(checked[f])} "
                            + ("taken" if settings.rule == "none" else
                               f"checked by the rule (at most {settings.rule_checks})")
                            + f" of {len(order[f])} raced", "delta_mm": ""})
    return kept


def _log_row(stage: str, rung: str, start: str, c: Candidate) -> dict:
    probes = c.stress if rung == "stress" else c.probes
    wins = sum(p.success for p in probes)
    note = c.why if rung == "necessity" else ""
    return {"stage": stage, "rung": rung, "start_face": start, "target_face": c.target,
            "n_actuators": sum(d != 0 for d in c.delta), "candidate": c.key,
            "origin": c.origin, "samples": len(probes), "successes": wins,
            "rate": round(wins / len(probes), 6) if probes else "",
            "margin": round(c.margin, 6), "necessary": "" if c.necessary is None
            else c.necessary, "note": note,
            "delta_mm": " ".join(f"{d * 1e3:.3f}" for d in c.delta)}


def quasi_static_response(pool: Pool, start: str, step: float = 0.02
                          ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """COM response J (2 x 6, per metre of each dL; central differences of +-``step``
    in the twin at design, settled) and the outward edge normals of ``start``."""
    tasks = [(start, -1, 0.0)] + [(start, i, s * step) for i in range(6) for s in (1, -1)]
    res = pool.map(com_response, tasks)
    J = np.array([(res[1 + 2 * i][:2] - res[2 + 2 * i][:2]) / (2 * step)
                  for i in range(6)]).T
    return J, edge_normals(start, res[0][2:].reshape(12, 3))


def nested_candidates(previous: Sequence[float], gain: np.ndarray,
                      fractions: Sequence[float]) -> list[tuple[float, ...]]:
    """The (n-1)-actuator winner ``previous`` plus each actuator it does not use, at
    its stroke end in the direction that pushes the centre of mass across the edge
    (``gain``: COM shift across it per metre of each dL, :func:`seeded_candidates`),
    scaled by each of ``fractions``: the n-cell's seeds from the (n-1)-cell's winner."""
    best = np.where(gain > 0, DL_MAX, DL_MIN)
    out = []
    for i in range(6):
        if previous[i] != 0.0:
            continue
        for fr in fractions:
            d = list(previous)
            d[i] = float(best[i]) * fr
            out.append(project(d))
    return out


#: The order a cell's candidates are raced in (up to race_cap per target): the seeds
#: from the (n-1)-actuator winner, then the COM-seeded ones, then the Sobol screen.
ORIGIN_ORDER = {"nested": 0, "seeded": 1, "sobol": 2}


def search_direction_set(pool: Pool, start: str, n: int, samples: list[dict],
                         settings: SearchSettings, log: list[dict],
                         rng: np.random.Generator, response=None,
                         previous: Mapping[str, Candidate] | None = None
                         ) -> dict[str, Candidate]:
    """Best candidate per adjacent face from ``start`` with ``n`` actuators (a *cell*
    per face). The screen is a scrambled Sobol set plus, per adjacent face, actuations
    seeded by the quasi-static COM ``response`` (see :func:`seeded_candidates`: a
    closed triangle is so stable that few random actuations roll it at all) and the
    face's (n-1)-actuator winner in ``previous`` plus each actuator it leaves unused
    (:func:`nested_candidates`). Each cell races its candidates over every rung but the
    last, refines its best, and evaluates its budget -- ``settings.finalists``
    candidates that pass ``settings.rule`` -- on every sample
    (:func:`select_finalists`); the best of them wins."""
    design = P.design_values()
    neighbours = robot_description().neighbours(start)
    u = qmc.Sobol(d=7, scramble=True, seed=rng).random(settings.screen)
    deltas = [decode(row, n) for row in u]
    origins = ["sobol"] * len(deltas)
    push = edge_push(response) if response is not None else None
    if response is not None and push is not None:
        J, normals = response
        extra: list[tuple[tuple[float, ...], str]] = []
        for f in neighbours:
            extra += [(d, "seeded") for d in seeded_candidates(
                J, normals[f], n, settings.seed_sets, settings.seed_fractions)]
            if previous and f in previous:
                extra += [(d, "nested") for d in nested_candidates(
                    previous[f].delta, push[f], settings.seed_fractions)]
        for d, origin in extra:
            if d not in deltas:
                deltas.append(d)
                origins.append(origin)
            elif ORIGIN_ORDER[origin] < ORIGIN_ORDER[origins[deltas.index(d)]]:
                origins[deltas.index(d)] = origin  # an (n-1) extension is raced as one
    probes = pool.map(probe_trial, [(d, start, neighbours[0], design) for d in deltas])
    by_face: dict[str, list[Candidate]] = {f: [] for f in neighbours}
    stage = f"{start} n={n}"
    for i, (d, p) in enumerate(zip(deltas, probes, strict=True)):
        log.append({"stage": stage, "rung": "screen", "start_face": start,
                    "target_face": p.face, "n_actuators": n, "candidate": f"s{i:03d}",
                    "origin": origins[i], "samples": 0, "successes": 0, "rate": "",
                    "margin": "", "delta_mm": " ".join(f"{x * 1e3:.3f}" for x in d)})
        if p.face in by_face and p.outcome in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE):
            by_face[p.face].append(Candidate(f"s{i:03d}", d, p.face, origins[i]))
    pools = {f: sorted(c, key=lambda x: ORIGIN_ORDER[x.origin])[:settings.race_cap]
             for f, c in by_face.items() if c}
    head = settings.rungs[:-1] or settings.rungs  # the rungs before the full set
    # race every direction in one batch per rung (keeps the pool busy)
    survivors = _race_all(pool, pools, start, samples, settings, log, stage, head)
    # refinement: children of the best parents, raced among themselves; a child the
    # stroke clips back onto a candidate the cell already has is not a new candidate
    kids = {f: children(alive[:settings.parents], settings, rng,
                        {c.delta for c in pools[f]}) for f, alive in survivors.items()}
    flat = [c for f in kids for c in kids[f]]
    checks = pool.map(probe_trial, [(c.delta, start, c.target, design) for c in flat])
    for c, p in zip(flat, checks, strict=True):
        if not p.success:
            kids[c.target].remove(c)
    _race_all(pool, {f: k for f, k in kids.items() if k}, start, samples, settings, log,
              stage + " refine", head)
    # every candidate of the cell, deepest rung first, then by rank there: the order the
    # budget is filled in (a candidate cut early is run on, where the rule needs it)
    order = {f: sorted(pools[f] + kids.get(f, []), key=lambda c: (-len(c.probes),
                                                                  c.rank_key()))
             for f in pools}
    finalists = select_finalists(pool, order, start, samples, settings, log, stage, n, push)
    stress_ties(pool, finalists, start, samples, log, stage)
    best: dict[str, Candidate] = {}
    for f, full in finalists.items():
        if full:
            best[f] = full[0]
            log.append(_log_row(stage, "best", start, full[0]))
    return best


def children(parents: Sequence[Candidate], settings: SearchSettings,
             rng: np.random.Generator, seen: set[tuple[float, ...]]) -> list[Candidate]:
    """``settings.children`` perturbations of each parent (Gaussian, ``settings.sigma``
    on its used actuators, projected onto the stroke), skipping any that equal a
    candidate in ``seen`` or an earlier child -- at a stroke end, noise pointing
    outwards clips back onto the parent. The noise is drawn for every child either way
    (the random stream does not depend on which were skipped). ``seen`` grows."""
    out = []
    for par in parents:
        idx = [i for i, d in enumerate(par.delta) if d != 0.0]
        for ci in range(settings.children):
            child = np.array(par.delta)
            child[idx] += rng.normal(0.0, settings.sigma, len(idx))
            d = project(child)
            if d in seen:
                continue
            seen.add(d)
            out.append(Candidate(f"{par.key}c{ci}", d, par.target, f"child of {par.key}"))
    return out


def _race_all(pool, groups: Mapping[str, list[Candidate]], start, samples, settings, log,
              stage, rungs: Sequence[int]) -> dict[str, list[Candidate]]:
    """Successive halving of several targets at once over ``rungs`` (sample counts),
    one batch per rung: every candidate alive gets the rung's samples, the best
    ``settings.keep`` of each target (at least 2) go on to the next; returns each
    target's candidates alive at the last of ``rungs``, in rank order."""
    alive = {f: list(c) for f, c in groups.items()}
    for r, rung in enumerate(rungs):
        _run_to(pool, [c for cs in alive.values() for c in cs], rung, start, samples)
        for cs in alive.values():
            cs.sort(key=Candidate.rank_key)
            for c in cs:
                log.append(_log_row(stage, f"rung{r}", start, c))
        if r + 1 < len(rungs):
            alive = {f: cs[:max(2, math.ceil(len(cs) * settings.keep))]
                     for f, cs in alive.items()}
    return {f: cs for f, cs in alive.items() if cs}


def stress_ties(pool, finalists: Mapping[str, list[Candidate]], start, samples, log,
                stage) -> None:
    """The stress tie-breaker: per target, the :data:`STRESS_TOP` best (by margin) of the
    candidates tied at the best full-set rate (when two or more tie) are re-run on the
    same samples with the actuation x :data:`STRESS_SCALE`; each list is re-ranked."""
    tasks, owners = [], []
    for cs in finalists.values():
        cs.sort(key=Candidate.rank_key)
        tied = [c for c in cs if c.rate == cs[0].rate] if cs else []
        if len(tied) < 2:
            continue
        for c in tied[:STRESS_TOP]:
            scaled = tuple(d * STRESS_SCALE for d in c.delta)
            for s in samples[len(c.stress):]:
                tasks.append((scaled, start, c.target, s))
                owners.append(c)
    for c, p in zip(owners, pool.map(probe_trial, tasks), strict=True):
        c.stress.append(p)
    for cs in finalists.values():
        cs.sort(key=Candidate.rank_key)
        for c in cs:
            if c.stress:
                log.append(_log_row(stage, "stress", start, c))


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


# ---- the whole search ---------------------------------------------------------------------
@dataclass
class SearchResult:
    """The study set (18 gaits, ids 1..18; None when the search did not cover both
    canonical faces and every actuator count), the directional library, the search log."""

    study: GaitLibrary | None
    directional: GaitLibrary
    log: list[dict]
    #: per direction whose every actuator count has a gait, its own study set
    directions: dict[str, GaitLibrary] = field(default_factory=dict)

    def save(self, out_dir) -> list:
        """Write the libraries (gaits.json: the study set, when there is one;
        directional_gaits.json) and search_log.csv into directory ``out_dir``; returns
        their paths."""
        from pathlib import Path

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = []
        if self.study is not None:
            self.study.save(out / "gaits.json")
            files.append(out / "gaits.json")
        self.directional.save(out / "directional_gaits.json")
        for old in (out / "directions").glob("*.json"):  # an earlier search's
            old.unlink()
        for name, lib in sorted(self.directions.items()):
            (out / "directions").mkdir(exist_ok=True)
            lib.save(out / "directions" / f"{name}.json")
            files.append(out / "directions" / f"{name}.json")
        (out / "search_log.csv").write_text(log_csv(self.log))
        return files + [out / "directional_gaits.json", out / "search_log.csv"]


def _feasible_samples(pool: Pool, start: str, seed: int, n: int) -> list[dict]:
    """The first ``n`` samples (of a draw of 2n) on which the robot stands on ``start``."""
    drawn = uncertainty_samples(seed, 2 * n)
    ok = pool.map(feasible_on, [(start, s) for s in drawn])
    kept = [s for s, k in zip(drawn, ok, strict=True) if k][:n]
    if len(kept) < n:
        raise SearchError(f"only {len(kept)} of {2 * n} samples stand on {start}")
    return kept


def run_search(settings: SearchSettings, progress: Callable[[str], None] = print,
               bar=None) -> SearchResult:
    """Search the directional library and pick the study set from it."""
    from tensegrity_eval import code_version
    from tensegrity_sim.config import SimConfig

    settings = settings.validated()
    t0 = time.perf_counter()
    rng = np.random.default_rng(settings.seed)
    log: list[dict] = []
    dirs: list[Gait] = []
    meta: list[dict] = []
    #: per start face and target: each actuator's quasi-static push across the edge
    push: dict[str, dict[str, list[float]]] = {}
    tick = (lambda k: bar.update(k)) if bar is not None else None
    with Pool(settings.workers, settings.pool_mode, settings.scheduler, settings.physics,
              settings.executor, tick) as pool:
        for start in settings.start_faces:
            samples = _feasible_samples(pool, start, settings.seed, settings.samples)
            evals = uncertainty_samples(settings.eval_seed, settings.eval_samples)
            response = quasi_static_response(pool, start)
            push[start] = {f: [round(float(x), 4) for x in v]
                           for f, v in edge_push(response).items()}
            progress(f"{start}: push per actuator (mm of COM across the edge per mm of dL, "
                     "A1..A6): " + "; ".join(f"{f} " + " ".join(f"{x:+.3f}" for x in v)
                                             for f, v in push[start].items()))
            winners: dict[int, dict[str, Candidate]] = {}
            for n in sorted(settings.counts):
                ts = time.perf_counter()
                best = search_direction_set(pool, start, n, samples, settings, log, rng,
                                            response, previous=winners.get(n - 1))
                winners[n] = best
                for target, c in sorted(best.items()):
                    gid = 101 + len(dirs)
                    g = Gait(gid, start, target, c.delta)
                    ev = evaluate(pool, g, evals)
                    dirs.append(g)
                    meta.append({"gait_id": gid, "start_face": start, "target_face": target,
                                 "n_actuators": n, "candidate": c.key, "origin": c.origin,
                                 "search_successes": sum(p.success for p in c.probes),
                                 "search_samples": len(c.probes),
                                 "search_margin": round(c.margin, 4),
                                 "search_stress_rate": (round(c.stress_rate, 4)
                                                        if c.stress else None),
                                 "necessity": c.why,
                                 "evaluation": ev})
                    progress(f"{start} -> {target} n={n}: search {meta[-1]['search_successes']}"
                             f"/{len(c.probes)}, independent {ev['successes']}/{ev['trials']} "
                             f"[{ev['ci_low']:.2f}, {ev['ci_high']:.2f}], {ev['direction']} "
                             f"({ev['angle_deg']} deg), dL {[round(d * 1e3, 1) for d in c.delta]} mm")
                progress(f"{start} n={n}: {len(best)} direction(s) in "
                         f"{time.perf_counter() - ts:.0f} s")
        trials = pool.trials
    prov = {
        "method": "racing (successive halving) over the campaign's uncertainty; see "
                  "tensegrity_eval.search.racing",
        "settings": {k: (list(v) if isinstance(v, tuple) else
                         asdict(v) if isinstance(v, ExecutorSettings) else v)
                     for k, v in settings.__dict__.items()},
        "rule": {"name": settings.rule, "means": RULES[settings.rule]},
        "push_per_actuator": push,
        "min_actuation_m": MIN_ACTUATION, "margin_cap_m": MARGIN_CAP,
        "design_parameters": P.design_values(),
        "sim_config": SimConfig(physics=settings.physics).as_dict(),
        "code_version": code_version(), "trials": trials,
        "total_wall_s": round(time.perf_counter() - t0, 1),
    }
    directional = GaitLibrary(dirs, {**prov, "gaits": meta})
    full = (set(CANONICAL.values()) <= set(settings.start_faces)
            and set(ACTUATOR_COUNTS) <= set(settings.counts))
    study = study_set(directional, meta, prov) if full else None
    return SearchResult(study, directional, log, direction_sets(directional, meta, prov))


def study_set(directional: GaitLibrary, meta: Sequence[Mapping], prov: Mapping) -> GaitLibrary:
    """The paper's 18 gaits (ids 1..18): per type, the direction whose base gaits score
    best on average *in the search* (the independent evaluation is not used for
    picking, so it stays unbiased) among those with a gait for the most actuator counts
    (every n = 3, 4, 5 where one has), then scales 1.0, 0.8, 0.6. The ids keep their
    meaning -- type, n and scale -- so an n no direction of a type has leaves its three
    ids out (the necessity rule can leave an n without a gait) and the provenance says
    so (``missing``)."""
    gaits: list[Gait] = []
    base: list[dict] = []
    missing: list[dict] = []
    for k, start in enumerate(CANONICAL.values()):
        rows = [m for m in meta if m["start_face"] == start]
        scores: dict[str, list[float]] = {}
        for m in rows:
            scores.setdefault(m["target_face"], []).append(
                m["search_successes"] / m["search_samples"] + 1e-3 * m["search_margin"])
        if not scores:
            raise SearchError(f"no direction from {start} has a gait; enlarge the screen")
        covered = {f: {m["n_actuators"] for m in rows if m["target_face"] == f} for f in scores}
        most = max(len(c & set(ACTUATOR_COUNTS)) for c in covered.values())
        full = {f: s for f, s in scores.items()
                if len(covered[f] & set(ACTUATOR_COUNTS)) == most}
        target = max(sorted(full), key=lambda f: float(np.mean(full[f])))
        _type_gaits(directional, rows, k, start, target, gaits, base, missing)
    return GaitLibrary(gaits, {**prov, "base_gaits": base, "missing": missing})


def _type_gaits(directional: GaitLibrary, rows: Sequence[Mapping], k: int, start: str,
                target: str, gaits: list[Gait], base: list[dict], missing: list[dict]) -> None:
    """Append the study-set gaits of type ``k`` (its ids) rolling ``start`` -> ``target``
    (each n's directional gait of ``rows`` at every scale) to ``gaits``, their
    provenance to ``base``, and each n without a gait to ``missing``."""
    for j, n in enumerate(ACTUATOR_COUNTS):
        gid = 1 + len(SCALES) * (len(ACTUATOR_COUNTS) * k + j)
        found = next((x for x in rows if x["start_face"] == start
                      and x["target_face"] == target and x["n_actuators"] == n), None)
        if found is None:
            missing.append({"start_face": start, "target_face": target, "n_actuators": n,
                            "gait_ids": list(range(gid, gid + len(SCALES)))})
            continue
        src = directional.get(found["gait_id"])
        b = Gait(gid, start, target, src.delta, 1.0, gid)
        base.append({**found, "gait_id": gid, "directional_id": found["gait_id"]})
        gaits.append(b)
        for i, sc in enumerate(SCALES[1:], start=1):
            gaits.append(b.scaled(sc, gid + i))


def direction_sets(directional: GaitLibrary, meta: Sequence[Mapping],
                   prov: Mapping) -> dict[str, GaitLibrary]:
    """Per rolling direction ("<start>_<target>") whose every actuator count has a gait:
    a study set of that direction alone (its type's ids, every scale; the other type's
    ids absent), so F1 can be measured per direction (``study --library``)."""
    out = {}
    for k, start in enumerate(CANONICAL.values()):
        rows = [m for m in meta if m["start_face"] == start]
        for target in sorted({m["target_face"] for m in rows}):
            counts = {m["n_actuators"] for m in rows if m["target_face"] == target}
            if not set(ACTUATOR_COUNTS) <= counts:
                continue
            gaits: list[Gait] = []
            base: list[dict] = []
            _type_gaits(directional, rows, k, start, target, gaits, base, [])
            out[f"{start}_{target}"] = GaitLibrary(gaits, {
                **prov, "base_gaits": base, "direction": [start, target]})
    return out


def nesting(lib: GaitLibrary) -> list[dict]:
    """Per direction and adjacent actuator counts n, n+1 of a library: whether the n+1
    gait's actuator set contains the n gait's (``nested``) and whether it is that gait
    plus one actuator, lengths unchanged (``extends``)."""
    from tensegrity_msgs_py.robot import ACTUATOR_NAMES

    index = {name: i for i, name in enumerate(ACTUATOR_NAMES)}
    by: dict[tuple[str, str], dict[int, Gait]] = {}
    for g in lib.gaits:
        if g.scale == 1.0:
            by.setdefault((g.start_face, g.expected_face), {})[g.n_actuators] = g
    rows = []
    for (start, target), gs in sorted(by.items()):
        for n in sorted(gs):
            if n + 1 not in gs:
                continue
            a, b = gs[n], gs[n + 1]
            used_a = {index[name] for name in a.used}
            used_b = {index[name] for name in b.used}
            rows.append({"start_face": start, "target_face": target, "n": n,
                         "gait": a.gait_id, "gait_plus_one": b.gait_id,
                         "nested": used_a <= used_b,
                         "extends": used_a <= used_b and all(
                             abs(a.delta[i] - b.delta[i]) < 1e-9 for i in used_a),
                         "added": " ".join(ACTUATOR_NAMES[i] for i in sorted(used_b - used_a))})
    return rows


def nesting_markdown(lib: GaitLibrary) -> str:
    lines = ["| start | target | n -> n+1 | gaits | set nested | n gait + one actuator | "
             "added |", "|---|---|---|---|---|---|---|"]
    for r in nesting(lib):
        lines.append(f"| {r['start_face']} | {r['target_face']} | {r['n']} -> {r['n'] + 1} | "
                     f"{r['gait']} -> {r['gait_plus_one']} | {'yes' if r['nested'] else 'no'} | "
                     f"{'yes' if r['extends'] else 'no'} | {r['added'] or '-'} |")
    return "\n".join(lines)


LOG_COLUMNS = ("stage", "rung", "start_face", "target_face", "n_actuators", "candidate",
               "origin", "samples", "successes", "rate", "margin", "necessary", "note",
               "delta_mm")


def log_csv(rows: Iterable[Mapping]) -> str:
    """search_log.csv (csv-quoted: a necessity note holds commas and semicolons)."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, extrasaction="ignore", restval="",
                       lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def rung_summary(rows: Iterable[Mapping]) -> str:
    """Distribution of the objective (success rate) per rung, and of the stress
    tie-breaker's rate: the saturation check."""
    groups: dict[tuple[str, int], list[float]] = {}
    for r in rows:
        if r["rung"].startswith("rung") or r["rung"] == "stress":
            groups.setdefault((r["rung"], int(r["samples"])), []).append(float(r["rate"]))
    lines = ["| rung | samples | candidates | min | p25 | median | p75 | max | at 100 % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (rung, k), v in sorted(groups.items(),
                               key=lambda kv: (kv[0][0] == "stress", kv[0][1], kv[0][0])):
        q = np.percentile(v, [0, 25, 50, 75, 100])
        lines.append(f"| {rung} | {k} | {len(v)} | " + " | ".join(f"{x:.2f}" for x in q)
                     + f" | {sum(x == 1.0 for x in v)} |")
    return "\n".join(lines)


def necessity_summary(rows: Iterable[Mapping]) -> str:
    """Per stage: candidates checked by the necessity rule, and how many it refused."""
    by: dict[str, list[bool]] = {}
    for r in rows:
        if r["rung"] == "necessity":
            by.setdefault(r["stage"].replace(" refine", ""), []).append(
                str(r["necessary"]) == "True")
    lines = ["| stage | checked | every actuator matters | refused (an actuator inert or "
             "no roll) |", "|---|---|---|---|"]
    for st, v in by.items():
        lines.append(f"| {st} | {len(v)} | {sum(v)} | {len(v) - sum(v)} |")
    return "\n".join(lines)


def budget_summary(rows: Iterable[Mapping]) -> str:
    """Per cell (start face, target, n): how many finalists passing the rule were
    evaluated on every search sample, of the budget -- the search's equal budget."""
    lines = ["| start | target | n | budget |", "|---|---|---|---|"]
    for r in rows:
        if r["rung"] == "budget":
            lines.append(f"| {r['start_face']} | {r['target_face']} | {r['n_actuators']} | "
                         f"{r['note']} |")
    return "\n".join(lines)
