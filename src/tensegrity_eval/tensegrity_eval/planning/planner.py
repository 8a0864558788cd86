"""Long-distance rolling: a transition model of the directional gaits, a
robustness-weighted planner and a fewest-gaits baseline.

**Pose on the ground.** The robot resting on face F is described by its heading psi:
its attitude is R = Rz(psi) R_place(F), where R_place(F) is the twin's placement of F
(:func:`tensegrity_sim.physics.placement_rotation`: the canonical face turned to the
ground, any other face placed as its canonical face mapped by the symmetry element g,
mirrored in the xz plane when g is improper). psi is estimated from the node positions
(Kabsch fit of the reference shape), so it is observable on the twin and, with the
IMU's node estimate, on the robot.

**Transitions.** A directional gait G is measured from its canonical face with the
slope falling towards theta_c in the robot's canonical frame (``slope_direction`` of
the twin): success probability p(theta_c) with its Wilson CI, mean ground displacement
d(theta_c) of its successes, the attitude it ends in relative to the placement of its
expected face, and where its failures end. Run from face F = g(canonical) at heading
psi on a slope falling towards theta (world), the same gait is G mapped by g; by the
symmetry (and the mirror M = diag(1, -1, 1) when g is improper) it behaves as G on a
slope towards theta_c = theta - psi (proper g) or psi - theta (improper g): it lands on
g(expected face), displaced by Rz(psi) M d(theta_c), with attitude
Rz(psi) M R_rel R_place(E) g^-1, from which the next heading follows. p and d are
interpolated periodically between the measured directions.

**Planning.** A* over (face, heading bin, position cell) to within ``tolerance`` of
the goal. The robust plan minimises sum(-log p) + ``gait_cost`` per gait, with the
admissible heuristic (distance left / largest displacement of any gait) x the smallest
cost of any gait; the baseline minimises the number of gaits with the same heuristic
and cost 1. A plan's predicted success probability is the product of its p.
"""
from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from tensegrity_eval.planning.model import (GaitResponse, PlannerError, Transition, TransitionModel,
                                            wrap_angle)


# ---- planning -----------------------------------------------------------------------------
@dataclass(frozen=True)
class State:
    face: str
    heading: float  # [rad]
    xy: tuple[float, float]  # centroid on the ground [m]


@dataclass(frozen=True)
class Step:
    transition: Transition
    before: State
    after: State


@dataclass(frozen=True)
class Plan:
    objective: str
    steps: tuple[Step, ...]
    expansions: int

    @property
    def probability(self) -> float:
        return float(np.prod([s.transition.p for s in self.steps])) if self.steps else 1.0

    def table(self) -> str:
        lines = [f"{self.objective} plan: {len(self.steps)} gaits, predicted success "
                 f"{self.probability:.3f}",
                 f"{'#':>3} {'from':<6} {'to':<6} {'gait':>5} {'p':>5} {'x [m]':>7} {'y [m]':>7} "
                 f"{'heading':>8}"]
        for k, s in enumerate(self.steps, 1):
            lines.append(f"{k:>3} {s.before.face:<6} {s.after.face:<6} {s.transition.source_id:>5} "
                         f"{s.transition.p:>5.2f} {s.after.xy[0]:>7.3f} {s.after.xy[1]:>7.3f} "
                         f"{math.degrees(s.after.heading):>7.1f}d")
        return "\n".join(lines)


@dataclass(frozen=True)
class PlannerSettings:
    tolerance: float = 0.10  #: [m]
    cell: float = 0.04  #: [m]
    heading_bin: float = math.radians(15.0)
    gait_cost: float = 0.05
    min_p: float = 0.02  #: gaits less likely than this are not used
    max_expansions: int = 200000
    #: A* weight on the heuristic: 1 = optimal plans; w > 1 = plans at most w times the
    #: optimal cost, found much faster (weighted A*)
    weight: float = 1.0
    workspace: float = 10.0  #: goals farther than this from the start are refused [m]
    #: wall-clock budget of one search [s] (the state budget above is the deterministic
    #: one; this bounds how long a user waits: a goal the search cannot reach ends with
    #: the reason after this long, not after max_expansions states at ~1 ms each).
    #: inf: no time limit (the studies, whose results must not depend on the machine)
    time_budget: float = 60.0
    #: called with a :class:`SearchProgress` about every ``progress_every`` s of a search
    #: (the first after that long: quick plans say nothing)
    progress: Callable[["SearchProgress"], None] | None = field(default=None, compare=False)
    progress_every: float = 2.0  #: [s]


@dataclass(frozen=True)
class SearchProgress:
    """Where a search stands: for a progress line and its estimate of how long it may
    still take."""

    objective: str
    goal: tuple[float, float]
    expansions: int  #: states expanded so far
    elapsed: float  #: [s] wall
    closest: float  #: [m] nearest any expanded state came to the goal (centre)
    frontier: int  #: states waiting to be expanded
    max_expansions: int
    time_budget: float  #: [s]

    @property
    def rate(self) -> float:
        """States expanded per second so far."""
        return self.expansions / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def eta(self) -> float:
        """[s] until the search gives up if it finds no plan: the sooner of the time
        budget and the state budget at the rate so far."""
        by_states = ((self.max_expansions - self.expansions) / self.rate if self.rate > 0
                     else math.inf)
        return max(0.0, min(self.time_budget - self.elapsed, by_states))

    def line(self) -> str:
        return (f"planning {self.objective} to ({self.goal[0]:g}, {self.goal[1]:g}) m: "
                f"{self.expansions} states in {self.elapsed:.0f} s ({self.rate:.0f}/s), "
                f"closest {self.closest:.2f} m from the goal; gives up in <= {self.eta:.0f} s "
                f"without a plan (budget {self.max_expansions} states or "
                f"{self.time_budget:g} s)")


@dataclass(frozen=True)
class Objective:
    """What a plan minimises: one entry of :data:`OBJECTIVES`, the one place an objective
    is added (``plan``/``navigate``/``navigate-study``, the navigator node's ``objective``
    parameter and the docs table read it).

    ``cost(pricing, transition, state)``: the cost of taking ``transition`` at ``state``
    (> 0). ``kind_cost(best_p, settings)``: a lower bound of that cost for a gait of one
    kind of face (TC or TO) whose success probabilities at their best direction are
    ``best_p`` (those >= ``min_p``; may be empty) -- the admissible heuristic's part.
    ``least_cost``: a lower bound of any gait's cost (the heuristic when the model has
    not both kinds of face)."""

    name: str
    description: str
    cost: Callable[["_Pricing", "Transition", "State"], float]
    kind_cost: Callable[[Sequence[float], "PlannerSettings"], float]
    least_cost: float
    needs_failures: bool = False  #: prices where failures end (the model's landings)


def _robust_cost(pricing: "_Pricing", t: "Transition", s: "State") -> float:
    return -math.log(t.p) + pricing.st.gait_cost


def _robust_kind_cost(best: Sequence[float], st: "PlannerSettings") -> float:
    return -math.log(min(1.0, max(best))) + st.gait_cost if best else math.inf


def _one_gait(pricing: "_Pricing", t: "Transition", s: "State") -> float:
    return 1.0


def _one_per_gait(best: Sequence[float], st: "PlannerSettings") -> float:
    return 1.0


def _recovery_cost(pricing: "_Pricing", t: "Transition", s: "State") -> float:
    """1 plus, with probability 1 - p, the progress the failure loses (where the
    model's failures end), in gaits at the fewest-gaits rate per metre."""
    if t.p >= 1.0:
        return 1.0
    ok = pricing.left((s.xy[0] + t.displacement[0], s.xy[1] + t.displacement[1]))
    lost = sum(f.share * max(0.0, pricing.left((s.xy[0] + f.displacement[0],
                                                s.xy[1] + f.displacement[1])) - ok)
               for f in t.failures) if t.failures else pricing.left(s.xy) - ok
    return 1.0 + (1.0 - t.p) * max(0.0, lost) * pricing.per_metre


#: The planners' objectives (see :func:`plan`), by name.
OBJECTIVES: dict[str, Objective] = {o.name: o for o in (
    Objective("robust", "most likely to run as planned", _robust_cost, _robust_kind_cost,
              0.0),
    Objective("fewest", "fewest gaits", _one_gait, _one_per_gait, 1.0),
    Objective("recovery", "fewest expected gaits, pricing where failures end",
              _recovery_cost, _one_per_gait, 1.0, needs_failures=True),
)}


def objectives_markdown() -> str:
    """The docs table of the planner objectives (:data:`OBJECTIVES`)."""
    lines = ["| objective | the plan it finds |", "|---|---|"]
    lines += [f"| `{o.name}` | {o.description} |" for o in OBJECTIVES.values()]
    return "\n".join(lines)


def _key(s: State, st: PlannerSettings) -> tuple:
    return (s.face, int(round(wrap_angle(s.heading) / st.heading_bin)),
            int(round(s.xy[0] / st.cell)), int(round(s.xy[1] / st.cell)))


def check_goal(start: State, goal: Sequence[float], st: PlannerSettings) -> tuple[float, float]:
    try:
        gx, gy = (float(v) for v in goal)
    except (TypeError, ValueError):
        raise PlannerError(f"goal {goal!r}: give two numbers X,Y in metres") from None
    if not (math.isfinite(gx) and math.isfinite(gy)):
        raise PlannerError(f"goal ({gx}, {gy}) is not finite: give X,Y in metres")
    dist = math.hypot(gx - start.xy[0], gy - start.xy[1])
    if dist > st.workspace:
        raise PlannerError(f"goal ({gx:g}, {gy:g}) m is {dist:.2f} m away, beyond the "
                           f"{st.workspace:g} m workspace")
    return gx, gy


def _cost_per_metre(model: TransitionModel, objective: str, st: PlannerSettings
                    ) -> tuple[float, float]:
    """An admissible A* heuristic: (cost per metre, slack [m]). A roll always changes the
    kind of face (TC <-> TO; the library has no TO -> TO gait), so any gait sequence
    alternates the two kinds: k pairs cost at least k (c_TC + c_TO) and move at most
    k (d_TC + d_TO), and one unpaired gait moves at most max(d_TC, d_TO) -- the slack.
    c_K is the cheapest gait of kind K (at its best direction), d_K the longest."""
    kinds: dict[str, list[GaitResponse]] = {}
    for r in model.responses:
        kinds.setdefault(r.gait.start_face[:2], []).append(r)
    obj = OBJECTIVES[objective]
    if set(kinds) != {"TC", "TO"}:
        step = model.max_step()
        return (obj.least_cost / step if obj.least_cost else 0.0), 0.0
    c: dict[str, float] = {}
    d: dict[str, float] = {}
    for k, rs in kinds.items():
        best = [max(r.p) for r in rs if max(r.p) >= st.min_p]
        c[k] = obj.kind_cost(best, st)
        d[k] = max(math.hypot(*x) for r in rs for x in r.displacement)
    if not all(math.isfinite(v) for v in c.values()):
        return 0.0, 0.0
    return (c["TC"] + c["TO"]) / (d["TC"] + d["TO"]), max(d.values())


def plan(model: TransitionModel, start: State, goal: Sequence[float], objective: str = "robust",
         settings: PlannerSettings | None = None, exclude: frozenset = frozenset()) -> Plan:
    """Best gait sequence from ``start`` to within tolerance of ``goal`` (A*).

    ``objective``: one of :data:`OBJECTIVES` -- ``robust`` (sum -log p + gait_cost: the
    plan most likely to run as planned), ``fewest`` (number of gaits) or ``recovery``
    (expected gaits with re-planning, one step ahead: a gait costs 1 plus, with
    probability 1 - p, the progress its failure loses -- where its failures end, from
    the model, priced by the fewest-gaits heuristic's gaits per metre).
    ``exclude``: (face, gait id) pairs known to fail on this robot (closed-loop runs)."""
    st = settings or PlannerSettings()
    if objective not in OBJECTIVES:
        raise PlannerError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    gx, gy = check_goal(start, goal, st)
    dmax = model.max_step()
    if not dmax > 0:
        raise PlannerError("the transition model has no gait that moves the robot")
    pmax = max(max(r.p) for r in model.responses)
    if pmax < st.min_p:
        raise PlannerError(f"goal ({gx:g}, {gy:g}) m is unreachable: no gait of the model "
                           f"succeeds with p >= {st.min_p:g}")
    pricing = _Pricing(model, objective, (gx, gy), st)
    search = _Search(objective, (gx, gy), st)
    steps, expansions = _astar(model, start, pricing, st, exclude, search)
    if steps is not None:
        return Plan(objective, steps, expansions)
    where = (f"{expansions} states searched in {search.elapsed():.0f} s, the closest "
             f"{search.closest:.2f} m from the goal")
    if search.out_of_time:
        raise PlannerError(f"no plan to ({gx:g}, {gy:g}) m within the {st.time_budget:g} s "
                           f"planning budget ({where}): try a nearer goal, a larger tolerance "
                           f"or a larger budget")
    if expansions > st.max_expansions:
        raise PlannerError(f"no plan to ({gx:g}, {gy:g}) m within the search budget of "
                           f"{st.max_expansions} states ({where}): on this slope the goal is "
                           "reachable, if at all, only through very unlikely gaits")
    raise PlannerError(f"goal ({gx:g}, {gy:g}) m is unreachable with these gaits on this slope "
                       f"({where}); try a nearer goal or a larger tolerance")


class _Search:
    """A search's clock, closest approach and progress reports."""

    def __init__(self, objective: str, goal: tuple[float, float], st: PlannerSettings):
        self.objective, self.goal, self.st = objective, goal, st
        self.t0 = time.monotonic()
        self.next_report = self.t0 + st.progress_every
        self.closest = math.inf
        self.out_of_time = False

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def saw(self, s: "State") -> None:
        d = math.hypot(self.goal[0] - s.xy[0], self.goal[1] - s.xy[1])
        if d < self.closest:
            self.closest = d

    def check(self, expansions: int, frontier: int) -> bool:
        """Every 256 expansions: report progress when due; False once out of time."""
        now = time.monotonic()
        if now - self.t0 > self.st.time_budget:
            self.out_of_time = True
            return False
        if self.st.progress is not None and now >= self.next_report:
            self.next_report = now + self.st.progress_every
            self.st.progress(SearchProgress(self.objective, self.goal, expansions, now - self.t0,
                                            self.closest, frontier, self.st.max_expansions,
                                            self.st.time_budget))
        return True


class _Pricing:
    """An objective's gait cost and its admissible heuristic, for one goal."""

    def __init__(self, model: TransitionModel, objective: str, goal: tuple[float, float],
                 st: PlannerSettings):
        self.objective, self.goal, self.st = objective, goal, st
        self.rate, self.slack = _cost_per_metre(model, objective, st)
        self.needs_failures = OBJECTIVES[objective].needs_failures
        self._cost = OBJECTIVES[objective].cost
        self.per_metre = _cost_per_metre(model, "fewest", st)[0]  # gaits per metre

    def arrived(self, s: State) -> bool:
        return math.hypot(self.goal[0] - s.xy[0], self.goal[1] - s.xy[1]) <= self.st.tolerance

    def left(self, xy) -> float:
        """Distance still to go from ``xy`` to the tolerance circle [m]."""
        return max(0.0, math.hypot(self.goal[0] - xy[0], self.goal[1] - xy[1]) - self.st.tolerance)

    def h(self, s: State) -> float:
        return max(0.0, self.left(s.xy) - self.slack) * self.rate

    def cost(self, t: Transition, s: State) -> float:
        return self._cost(self, t, s)


def _astar(model: TransitionModel, start: State, pricing: _Pricing, st: PlannerSettings,
           exclude: frozenset, search: "_Search | None" = None
           ) -> tuple[tuple[Step, ...] | None, int]:
    """(steps to the goal or None, states expanded): (weighted) A* over (face, heading
    bin, position cell); ``search`` keeps the clock (time budget, progress)."""
    counter = 0
    w = st.weight
    frontier: list = [(w * pricing.h(start), 0.0, counter, start, None)]
    best: dict[tuple, float] = {_key(start, st): 0.0}
    parents: dict[int, tuple] = {}
    expansions = 0
    while frontier:
        _f, g_cost, idx, s, link = heapq.heappop(frontier)
        if pricing.arrived(s):
            steps = []
            while link is not None:
                prev_idx, step = link
                steps.append(step)
                link = parents.get(prev_idx)
            return tuple(reversed(steps)), expansions
        expansions += 1
        if expansions > st.max_expansions:
            break
        if search is not None:
            search.saw(s)
            if not expansions & 0xFF and not search.check(expansions, len(frontier)):
                break
        for t in model.options(s.face, s.heading, frozenset(
                gid for f, gid in exclude if f == s.face), failures=pricing.needs_failures):
            if t.p < st.min_p:
                continue
            nxt = State(t.next_face, t.next_heading,
                        (s.xy[0] + float(t.displacement[0]), s.xy[1] + float(t.displacement[1])))
            ng = g_cost + pricing.cost(t, s)
            k = _key(nxt, st)
            if ng >= best.get(k, math.inf) - 1e-12:
                continue
            best[k] = ng
            counter += 1
            parents[counter] = (idx, Step(t, s, nxt))
            heapq.heappush(frontier, (ng + w * pricing.h(nxt), ng, counter, nxt,
                                      (idx, Step(t, s, nxt))))
    return None, expansions
