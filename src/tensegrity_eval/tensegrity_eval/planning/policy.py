"""Long-distance rolling as a policy (issue 38): a stochastic-shortest-path solution over
the measured transition model, for every state of a window around the start and goal.

**The problem.** A state is (face, heading bin, position cell) on the planner's grid
(:class:`~.planner.PlannerSettings`: ``cell``, ``heading_bin``). From a state every gait
of its face's kind can run (:meth:`~.model.TransitionModel.options` at the bin's heading);
a gait costs one gait and ends as the model measured it: with probability p on its
expected face, displaced and turned as its successes were; with 1 - p where its failures
ended, each end with its share and mean motion (a gait whose failures were never
recorded stays put). The goal is every cell whose centre is within ``tolerance`` of it
(cost 0). Leaving the window, or giving up, costs ``dead_end`` gaits (the step limit's
worth: a navigation that does not arrive), so every state has a finite value -- the
"give-up" form of SSP with dead ends (Kolobov, Mausam & Weld, UAI 2012).

**The solution.** Value iteration, V(s) = min(dead_end, min_a [1 + sum_o P(o | s, a)
V(s'_o)]), vectorised: the model is translation invariant, so each (face, heading,
gait, outcome) is one shifted window of the next face's value array, the same for every
cell; one gather (numpy) per face and sweep. Sweeps are Gauss-Seidel by face (a face's
new values serve the faces after it in the same sweep). It starts from ``dead_end``
everywhere and decreases to the fixed point. ``dead_end`` (1000 gaits) is far above any
expected cost, so the policy first maximises the probability of arriving at all, then
minimises the gaits. A state whose value is ``dead_end`` has no gait worth trying: the
policy gives up there (the navigation ends with that reason). Q(s, a) is kept for every gait,
so a navigation that learns a gait fails for its robot (it stayed on its face) takes
the next best one at once: a table lookup, no search.

**What it predicts.** V(start) is the expected number of gaits to the goal under the
model; the probability of arriving within a step limit is that of the policy's Markov
chain (:meth:`Policy.reach_probability`). Rounding a displacement to the nearest cell
and a heading to its bin is the model's discretisation; docs/navigation.md measures it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tensegrity_msgs_py.robot import robot_description

from tensegrity_eval.planning.model import PlannerError, Transition, TransitionModel, wrap_angle
from tensegrity_eval.planning.planner import OBJECTIVES, PlannerSettings, State, check_goal

FACE_NAMES = frozenset(robot_description().face_names())

#: The objective name of the policy where the A* objectives are chosen (plan, navigate).
POLICY = "policy"
#: What the policy minimises, as the objectives' descriptions say it.
POLICY_DESCRIPTION = ("fewest expected gaits over where every outcome lands, closed loop (a "
                      "stochastic-shortest-path policy)")


def navigation_objectives() -> dict[str, str]:
    """Every way to navigate, name -> what it minimises: the A* objectives registered in
    :data:`.planner.OBJECTIVES` as the registry stands now, then the policy."""
    return {**{n: o.description for n, o in OBJECTIVES.items()}, POLICY: POLICY_DESCRIPTION}


@dataclass(frozen=True)
class PolicySettings:
    """The policy's window and its price of not arriving.

    ``margin`` [m]: the window is the box around start and goal widened by this;
    ``dead_end`` [gaits]: the cost of leaving the window or giving up (a navigation's
    step limit: what a run that does not arrive spends); ``tolerance`` [1]: value
    iteration stops when no value changes by more than this [gaits];
    ``max_iterations``: or after this many sweeps (the result says whether it converged)."""

    margin: float = 0.5
    dead_end: float = 1000.0
    tolerance: float = 1e-6
    max_iterations: int = 5000

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise PlannerError(f"policy margin must be >= 0 m, got {self.margin!r}")
        if not (math.isfinite(self.dead_end) and self.dead_end > 1.0):
            raise PlannerError(f"policy dead_end must be > 1 gait, got {self.dead_end!r}")


@dataclass(frozen=True)
class _Outcome:
    p: float
    face: int  #: -1: an end on no face (``none``, ``unknown``): a dead end
    heading: int
    dx: int  # [cells]
    dy: int


@dataclass
class Policy:
    """The solved policy of one goal: values and Q-values over the window."""

    goal: tuple[float, float]
    faces: tuple[str, ...]
    #: per face index, the gaits (directional ids) that can run there, in Q's order
    actions: tuple[tuple[int, ...], ...]
    origin: tuple[float, float]  #: centre of cell (0, 0) [m]
    shape: tuple[int, int]  #: cells along x, y
    headings: int  #: heading bins over a turn
    planner: PlannerSettings
    settings: PolicySettings
    value: np.ndarray  #: (faces, headings, nx, ny) expected gaits to the goal
    q: list[np.ndarray]  #: per face (gaits, headings, nx, ny)
    goal_mask: np.ndarray  #: (nx, ny) cells within tolerance of the goal
    iterations: int = 0
    converged: bool = False
    solve_s: float = 0.0
    #: per face, its outcomes as index arrays into the padded windows (:func:`_gather`)
    _gather: list = field(default_factory=list, repr=False)
    _margin: int = 0  #: the padding [cells]: the longest step
    #: step limit -> every state's arrival probability (:meth:`reach_probability`)
    _reach: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def states(self) -> int:
        return int(self.value.size)

    def index(self, s: State) -> tuple[int, int, int, int] | None:
        """(face, heading bin, ix, iy) of ``s``, or None outside the window or on a face
        the window does not hold."""
        if s.face not in self.faces:
            return None
        ix = int(round((s.xy[0] - self.origin[0]) / self.planner.cell))
        iy = int(round((s.xy[1] - self.origin[1]) / self.planner.cell))
        if not (0 <= ix < self.shape[0] and 0 <= iy < self.shape[1]):
            return None
        h = int(round(wrap_angle(s.heading) / self.planner.heading_bin)) % self.headings
        return self.faces.index(s.face), h, ix, iy

    def expected_gaits(self, s: State) -> float:
        """V(s): the expected number of gaits to the goal (``dead_end`` where the policy
        gives up or ``s`` is outside the window)."""
        i = self.index(s)
        return float(self.value[i]) if i is not None else self.settings.dead_end

    def action(self, s: State, exclude: frozenset = frozenset()) -> int | None:
        """The gait (directional id) to run at ``s``: least Q among those not in
        ``exclude`` ((face, gait id) pairs known to fail on this robot); None where every
        one costs ``dead_end`` (give up) or ``s`` is outside the window."""
        i = self.index(s)
        if i is None:
            return None
        f, h, ix, iy = i
        best, best_q = None, self.settings.dead_end - 1e-9
        for a, gid in enumerate(self.actions[f]):
            if (s.face, gid) in exclude:
                continue
            qv = float(self.q[f][a, h, ix, iy])
            if qv < best_q:
                best, best_q = gid, qv
        return best

    def reach_probability(self, s: State, step_limit: int) -> float:
        """The probability that the policy (without exclusions) arrives within
        ``step_limit`` gaits from ``s``, under the model: its Markov chain, where leaving
        the window, an end on no face or giving up never arrives."""
        i = self.index(s)
        if i is None:
            return 0.0
        if step_limit not in self._reach:  # every state's at once, kept: a study's
            self._reach[step_limit] = self._arrivals(step_limit)  # navigations share it
        return float(self._reach[step_limit][i])

    def _arrivals(self, step_limit: int) -> np.ndarray:
        """(faces, headings, nx, ny) the probability of arriving within ``step_limit``."""
        m, (nx, ny) = self._margin, self.shape
        choice = self._greedy()
        reach = np.zeros_like(self.value)
        reach[:, :, self.goal_mask] = 1.0
        pad = np.zeros((len(self.faces) + 1, self.headings, nx + 2 * m, ny + 2 * m))
        windows = np.lib.stride_tricks.sliding_window_view(pad, (nx, ny), axis=(2, 3))
        for _ in range(step_limit):
            pad[:-1, :, m:m + nx, m:m + ny] = reach
            new = np.zeros_like(reach)
            for f, g in enumerate(self._gather):
                if g is None:
                    continue
                face_i, head_i, dx_i, dy_i, prob = g
                by_action = np.einsum("ahk,ahkxy->ahxy", prob, windows[face_i, head_i, dx_i, dy_i])
                a = np.maximum(choice[f], 0)
                new[f] = np.where(choice[f] >= 0,
                                  np.take_along_axis(by_action, a[None], axis=0)[0], 0.0)
            new[:, :, self.goal_mask] = 1.0
            reach = new
        return reach

    def _greedy(self) -> np.ndarray:
        """(faces, headings, nx, ny) the action index of each state (-1: give up)."""
        out = np.full(self.value.shape, -1, dtype=int)
        for f, q in enumerate(self.q):
            if len(q):
                a = np.argmin(q, axis=0)
                worth = np.take_along_axis(q, a[None], axis=0)[0] < self.settings.dead_end - 1e-9
                out[f] = np.where(worth, a, -1)
        return out

    def table(self, start: State, step_limit: int) -> str:
        """What ``plan --objective policy`` prints."""
        v = self.expected_gaits(start)
        gid = self.action(start)
        return "\n".join([
            f"policy: expected gaits {v:.2f} from {start.face} at ({start.xy[0]:.2f}, "
            f"{start.xy[1]:.2f}) m; P(goal within {step_limit} gaits) "
            f"{self.reach_probability(start, step_limit):.3f}; first gait "
            f"{gid if gid is not None else 'none (gives up)'}",
            f"  window {self.shape[0]} x {self.shape[1]} cells of {self.planner.cell * 100:g} cm, "
            f"{len(self.faces)} faces x {self.headings} headings: {self.states} states; "
            f"{self.iterations} sweeps ({'converged' if self.converged else 'NOT converged'}) "
            f"in {self.solve_s:.1f} s"])


#: The last policies solved (:func:`policy_for`): a study's navigations to one goal, on
#: one model, share one.
_SOLVED: list[tuple[TransitionModel, tuple, Policy]] = []
_KEEP = 4


def policy_for(model: TransitionModel, start: State, goal: Sequence[float],
               planner: PlannerSettings | None = None,
               settings: PolicySettings | None = None) -> Policy:
    """:func:`solve_policy`, or the policy solved before for this model, goal, start face
    and settings when its window holds ``start`` (the policy is the same for every state
    of its window)."""
    st, ps = planner or PlannerSettings(), settings or PolicySettings()
    key = (start.face, (float(goal[0]), float(goal[1])), st, ps)
    for m, k, pol in _SOLVED:
        if m is model and k == key and pol.index(start) is not None:
            return pol
    pol = solve_policy(model, start, goal, st, ps)
    _SOLVED.insert(0, (model, key, pol))
    del _SOLVED[_KEEP:]
    return pol


def _margin_cells(outcomes) -> int:
    return max((max(abs(o.dx), abs(o.dy)) for outs in outcomes.values() for o in outs),
               default=0) + 1


def solve_policy(model: TransitionModel, start: State, goal: Sequence[float],
                 planner: PlannerSettings | None = None,
                 settings: PolicySettings | None = None) -> Policy:
    """The SSP policy to ``goal`` [m] over a window holding ``start`` (see the module)."""
    st = planner or PlannerSettings()
    ps = settings or PolicySettings()
    t0 = time.perf_counter()
    gx, gy = check_goal(start, goal, st)
    if not model.max_step() > 0:
        raise PlannerError("the transition model has no gait that moves the robot")
    cell, nh = st.cell, max(1, int(round(2 * math.pi / st.heading_bin)))
    lo = (min(start.xy[0], gx) - ps.margin, min(start.xy[1], gy) - ps.margin)
    hi = (max(start.xy[0], gx) + ps.margin, max(start.xy[1], gy) + ps.margin)
    shape = (int(math.ceil((hi[0] - lo[0]) / cell)) + 1, int(math.ceil((hi[1] - lo[1]) / cell)) + 1)
    faces, actions, outcomes = _outcome_tables(model, start.face, nh, st)
    nx, ny = shape
    xs = lo[0] + cell * np.arange(nx)
    ys = lo[1] + cell * np.arange(ny)
    goal_mask = np.hypot(xs[:, None] - gx, ys[None, :] - gy) <= st.tolerance
    if not goal_mask.any():
        raise PlannerError(f"the goal's tolerance ({st.tolerance:g} m) holds no cell of "
                           f"{cell:g} m: use a larger tolerance or a finer cell")
    m = _margin_cells(outcomes)
    gather = [_gather(outcomes, f, len(acts), nh, m, len(faces)) for f, acts in enumerate(actions)]
    value = np.full((len(faces), nh, nx, ny), ps.dead_end)
    value[:, :, goal_mask] = 0.0
    q = [np.full((len(acts), nh, nx, ny), ps.dead_end) for acts in actions]
    # the value arrays with a margin of dead ends around the window, and one more face
    # (index -1) that is all dead end: where an end on no face leads
    pad = np.full((len(faces) + 1, nh, nx + 2 * m, ny + 2 * m), ps.dead_end)
    pad[:-1, :, m:m + nx, m:m + ny] = value
    windows = np.lib.stride_tricks.sliding_window_view(pad, (nx, ny), axis=(2, 3))
    iterations, converged = 0, False
    while iterations < ps.max_iterations:
        iterations += 1
        change = 0.0
        for f, g in enumerate(gather):  # Gauss-Seidel by face: its new values serve the
            if g is None:               # faces after it in this sweep
                continue
            face_i, head_i, dx_i, dy_i, prob = g
            q[f] = 1.0 + np.einsum("ahk,ahkxy->ahxy", prob, windows[face_i, head_i, dx_i, dy_i])
            new = np.minimum(q[f].min(axis=0), ps.dead_end)
            new[:, goal_mask] = 0.0
            change = max(change, float(np.max(np.abs(new - value[f]))))
            value[f] = new
            pad[f, :, m:m + nx, m:m + ny] = new
        if change < ps.tolerance:
            converged = True
            break
    return Policy((gx, gy), faces, actions, (float(lo[0]), float(lo[1])), shape, nh, st, ps,
                  value, q, goal_mask, iterations, converged, time.perf_counter() - t0,
                  gather, m)


def _gather(outcomes, f: int, n_actions: int, nh: int, m: int, n_faces: int):
    """Index arrays (face, heading, x offset, y offset) and probabilities, each (actions,
    headings, most outcomes), of face ``f``'s outcomes into the padded value windows
    (an unused slot: probability 0; an end on no face: the dead-end face, index -1);
    None for a face without gaits."""
    if not n_actions:
        return None
    k = max(len(outcomes[(f, h, a)]) for h in range(nh) for a in range(n_actions))
    shape = (n_actions, nh, k)
    face_i = np.full(shape, n_faces, dtype=np.intp)
    head_i = np.zeros(shape, dtype=np.intp)
    dx_i = np.full(shape, m, dtype=np.intp)
    dy_i = np.full(shape, m, dtype=np.intp)
    prob = np.zeros(shape)
    for h in range(nh):
        for a in range(n_actions):
            for j, o in enumerate(outcomes[(f, h, a)]):
                face_i[a, h, j] = o.face if o.face >= 0 else n_faces
                head_i[a, h, j], dx_i[a, h, j], dy_i[a, h, j] = o.heading, m + o.dx, m + o.dy
                prob[a, h, j] = o.p
    return face_i, head_i, dx_i, dy_i, prob


def _outcome_tables(model: TransitionModel, start_face: str, nh: int, st: PlannerSettings):
    """(faces, actions per face, {(face, heading bin, action): outcomes}) of every face
    reachable from ``start_face``, each (face, heading bin) priced at the bin's heading."""
    faces: list[str] = [start_face]
    actions: list[tuple[int, ...]] = []
    outcomes: dict[tuple[int, int, int], tuple[_Outcome, ...]] = {}
    k = 0
    while k < len(faces):  # breadth first: a face enters when an outcome reaches it
        face = faces[k]
        per_heading = [model.options(face, h * st.heading_bin, failures=True) for h in range(nh)]
        ids = tuple(t.source_id for t in per_heading[0])
        actions.append(ids)
        for h, opts in enumerate(per_heading):
            for a, t in enumerate(opts):
                outcomes[(k, h, a)] = tuple(_ends(t, face, h * st.heading_bin, faces, nh, st))
        k += 1
    return tuple(faces), tuple(actions), outcomes


def _ends(t: Transition, face: str, psi: float, faces: list[str], nh: int, st: PlannerSettings):
    """The outcomes of ``t`` run at ``face``, heading ``psi``: success and failure ends,
    faces added to ``faces`` as they are met; probabilities sum to 1."""
    ends = [(t.p, t.next_face, t.next_heading, t.displacement)]
    fail = 1.0 - t.p
    if t.failures:
        ends += [(fail * f.share, f.face, f.heading, f.displacement) for f in t.failures]
    else:  # never seen failing (or no failure recorded): it stays put
        ends.append((fail, face, psi, np.zeros(2)))
    for p, nf, nhd, d in ends:
        if p <= 0.0:
            continue
        if nf not in FACE_NAMES:
            yield _Outcome(float(p), -1, 0, 0, 0)
            continue
        if nf not in faces:
            faces.append(nf)
        yield _Outcome(float(p), faces.index(nf),
                       int(round(wrap_angle(nhd) / st.heading_bin)) % nh,
                       int(round(float(d[0]) / st.cell)), int(round(float(d[1]) / st.cell)))
