"""Closed-loop navigation: execute a plan gait by gait through a backend, observe the
face, heading and centroid after every gait, and re-plan from what was observed.

The goal is given relative to where the robot starts (x downhill on the design slope,
metres). The robot follows its plan while it lands where the plan said (face, and
within two position cells); when a gait lands elsewhere it plans again from what was
observed. A gait that leaves the robot on its face is remembered as failing *for this
robot* from that face (its parameters do not change between tries, so trying it again
would fail again) and the planner avoids it; a gait that lands on another face than
planned simply leads to a new plan from there. Without re-planning, the first plan is
followed until the robot is off it (the navigation then fails). A lost link stops the
run: the robot is told to stop (:func:`halt`) and what was logged is kept.

**Where the robot is.** The twin reports its node positions, so face, heading and
centroid are measured. The physical robot has no position sensor (its IMU gives the
face, not where it is): without node positions the state is *dead-reckoned* -- the face
is observed, heading and position are the model's prediction for the gait that ran and
the face it landed on (the expected face, or one of the ends its failures were measured
to reach, :class:`~tensegrity_eval.planning.model.Landing`). A face the model has no prediction
for ends the run with that reason: where the robot is is then unknown.
"""
from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from tensegrity_msgs_py.interfaces import ActuatorCommand, InterfaceError, TrialOutcome
from tensegrity_msgs_py.parameters import ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from tensegrity_eval.analysis.stats import mcnemar_exact, wilson_interval
from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.planning.model import PlannerError, Transition, TransitionModel, heading
from tensegrity_eval.planning.planner import OBJECTIVES, Plan, PlannerSettings, State, Step, plan
from tensegrity_eval.planning.policy import POLICY, Policy, PolicySettings, policy_for
from tensegrity_eval.runtime.pool import executor_settings, twin
from tensegrity_eval.trial.backend import BackendError, LinkLost, TwinBackend
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.trial.probe import place
from tensegrity_eval.trial.run import Trial, run_trial


@dataclass
class GaitRecord:
    """One executed gait of a navigation."""

    k: int
    gait_id: int  # directional gait
    start_face: str
    planned_face: str
    final_face: str
    outcome: str
    p: float
    xy: tuple[float, float]  # centroid after, relative to the start [m]
    heading: float  # after [rad]
    predicted_xy: tuple[float, float]
    duration: float  # backend seconds
    position: str = "measured"  # or "dead-reckoned" (no position sensor)

    def as_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass
class NavigationResult:
    goal: tuple[float, float]
    objective: str
    replan: bool
    reached: bool
    reason: str
    records: list[GaitRecord] = field(default_factory=list)
    plans: list[Plan] = field(default_factory=list)
    duration: float = 0.0  # backend seconds
    start: State | None = None
    #: objective ``policy``: what the policy predicted from the start, the probability of
    #: arriving within the step limit and the expected gaits (None for a planner)
    predicted_reach: float | None = None
    expected_gaits: float | None = None
    #: policy: how often the robot left the window of the policy it followed (each time a
    #: policy of a window around it was solved)
    windows_left: int = 0
    #: CPU seconds this process spent choosing gaits (planning and re-planning, or solving
    #: the policy and looking its actions up), the robot's motion not included
    planning_cpu_s: float = 0.0

    @property
    def gaits(self) -> int:
        return len(self.records)

    def final_distance(self) -> float:
        xy = self.records[-1].xy if self.records else (0.0, 0.0)
        return math.hypot(self.goal[0] - xy[0], self.goal[1] - xy[1])


def observe(backend, origin: np.ndarray | None = None) -> State | None:
    """The robot's face, heading and centroid (relative to ``origin``) from its state;
    None when the state has a face but no node positions (the robot: dead reckoning)."""
    rs = backend.robot_state()
    if rs is None:
        raise LinkLost("no robot state (is the robot's state topic alive?)")
    if rs.nodes is None or rs.centroid is None:
        return None
    nodes = np.array(rs.nodes, dtype=float)
    c = np.array(rs.centroid[:2], dtype=float)
    if origin is not None:
        c = c - origin
    return State(rs.face, heading(rs.face, nodes), (float(c[0]), float(c[1])))


def dead_reckon(before: State, t: Transition, face: str) -> State | None:
    """Where the model puts the robot after gait ``t`` from ``before`` landed on
    ``face``; None when the model has no prediction for that face."""
    end = t.landing(face)
    if end is None:
        # a gait that left the robot on its face returned it to where it stood
        return before if face == before.face else None
    return State(face, end.heading, (before.xy[0] + float(end.displacement[0]),
                                     before.xy[1] + float(end.displacement[1])))


def halt(backend) -> str:
    """Tell the robot to stop where it is (best effort: the link may be gone). The
    backend's own ``halt`` (the hardware node's ~/stop) if it has one, else a command
    holding every actuator at its last measured length. Returns what was done."""
    try:
        if hasattr(backend, "halt"):
            return backend.halt()
        a = backend.actuator_state()
        if a is None:
            return "no actuator state: could not command a hold"
        lengths = [float(np.clip(v, ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH)) for v in a.lengths]
        backend.send(ActuatorCommand.create(list(ACTUATOR_NAMES), lengths))
        return "actuators held at their measured lengths"
    except (BackendError, InterfaceError, OSError) as e:
        return f"stop not confirmed: {e}"


class _Stop(Exception):
    """Ends a navigation; the text is its reason."""


def navigate(backend, model: TransitionModel, goal: Sequence[float], objective: str = "robust",
             replan: bool = True, settings: PlannerSettings | None = None,
             step_limit: int = 40, executor: ExecutorSettings | None = None,
             on_gait: Callable[[GaitRecord], None] | None = None,
             policy: PolicySettings | None = None) -> NavigationResult:
    """Drive the robot on ``backend`` to ``goal`` (x, y relative to its start) [m], each
    gait a :func:`~tensegrity_eval.trial.run.run_trial` from where the robot stands with ``executor`` (default:
    the robustness campaign's settings, :func:`.campaign.gait_executor_settings`)."""
    nav = _Navigation(backend, model, settings or PlannerSettings(), objective, replan)
    res = NavigationResult((float(goal[0]), float(goal[1])), objective, replan, False, "",
                           start=nav.state)
    cpu0 = time.process_time()
    if objective == POLICY:
        nav.goal, nav.policy_settings = res.goal, policy
        nav.policy = policy_for(model, nav.state, res.goal, nav.settings, policy)
        res.predicted_reach = nav.policy.reach_probability(nav.state, step_limit)
        res.expected_gaits = nav.policy.expected_gaits(nav.state)
    res.planning_cpu_s = time.process_time() - cpu0
    settings_ = executor or gait_executor_settings()
    t0 = backend.now()
    try:
        for k in range(step_limit):
            if nav.distance(res.goal) <= nav.settings.tolerance:
                res.reached, res.reason = True, f"within {nav.settings.tolerance:g} m of the goal"
                break
            cpu0 = time.process_time()
            try:
                step = nav.next_step(res)
            finally:
                res.planning_cpu_s += time.process_time() - cpu0
            r = run_trial(Trial(step.transition.gait, None), backend, settings_)
            if r.outcome == TrialOutcome.ABORTED:
                raise LinkLost(r.reason.removeprefix("link lost: "))
            rec = nav.landed(k, step, r.outcome, r.duration)
            res.records.append(rec)
            if on_gait:
                on_gait(rec)
        else:
            res.reason = f"step limit ({step_limit} gaits) reached"
    except _Stop as e:
        res.reason = str(e)
    except LinkLost as e:
        res.reason = f"link lost: {e}; {halt(backend)}"
    res.duration = backend.now() - t0
    res.windows_left = nav.windows
    if not res.reached and res.records and res.final_distance() <= nav.settings.tolerance:
        res.reached = True
    return res


class _Navigation:
    """The navigator's belief (state, plan, gaits known to fail) between gaits."""

    def __init__(self, backend, model: TransitionModel, settings: PlannerSettings,
                 objective: str, replan: bool):
        self.backend, self.model, self.settings = backend, model, settings
        self.objective, self.replan = objective, replan
        rs = backend.robot_state()
        if rs is None:
            raise LinkLost("no robot state (is the robot's state topic alive?)")
        self.measured = rs.centroid is not None and rs.nodes is not None
        self.origin = np.array(rs.centroid[:2], dtype=float) if self.measured else None
        first = observe(backend, self.origin) if self.measured else None
        # without a position sensor the start defines the frame: heading 0 at (0, 0)
        self.state: State = first if first is not None else State(rs.face, 0.0, (0.0, 0.0))
        self.failed: set[tuple[str, int]] = set()
        self.current: Plan | None = None
        self.index = 0
        self.policy: Policy | None = None  #: objective policy: looked up, never re-searched
        self.goal: tuple[float, float] = (0.0, 0.0)
        self.policy_settings: PolicySettings | None = None
        self.windows = 0  #: policy: how often the robot left the window (solved around it again)

    def distance(self, goal: tuple[float, float]) -> float:
        return math.hypot(goal[0] - self.state.xy[0], goal[1] - self.state.xy[1])

    def _off_plan(self) -> bool:
        if self.current is None or self.index == 0:
            return False
        if self.index >= len(self.current.steps):
            return True  # done, but not there: drifted
        last = self.current.steps[self.index - 1].after
        return (self.state.face != last.face
                or math.dist(self.state.xy, last.xy) > 2 * self.settings.cell)

    def next_step(self, res: NavigationResult) -> Step:
        """The gait to run now: the policy's for the state observed, or the current
        plan's next, after re-planning if needed."""
        s = self.state
        if self.policy is not None:
            return self._policy_step(s)
        if self.current is None or (self.replan and self._off_plan()):
            try:
                self.current = plan(self.model, s, res.goal, self.objective, self.settings,
                                    frozenset(self.failed))
            except PlannerError as e:
                raise _Stop(f"no plan from {s.face} at ({s.xy[0]:.2f}, {s.xy[1]:.2f}) m: "
                            f"{e}") from None
            res.plans.append(self.current)
            self.index = 0
        if self.index >= len(self.current.steps):
            raise _Stop("plan finished short of the goal")
        step = self.current.steps[self.index]
        if step.before.face != s.face:
            raise _Stop(f"off plan: on {s.face}, the plan expected {step.before.face}")
        return step

    def _policy_step(self, s: State) -> Step:
        """The policy's gait at ``s`` (the next best where one is known to fail for this
        robot), priced at the heading observed."""
        pol = self.policy
        assert pol is not None
        where = f"{s.face} at ({s.xy[0]:.2f}, {s.xy[1]:.2f}) m"
        if pol.index(s) is None:  # the robot went where the model did not expect: the
            self.windows += 1     # policy of a window around it and the goal
            try:
                pol = self.policy = policy_for(self.model, s, self.goal, self.settings,
                                               self.policy_settings)
            except PlannerError as e:
                raise _Stop(f"no policy from {where}: {e}") from None
        gid = pol.action(s, frozenset(self.failed))
        if gid is None:
            raise _Stop(f"the policy gives up on {where}: no gait left whose expected cost "
                        f"is below the dead end ({pol.settings.dead_end:g} gaits)")
        t = next(o for o in self.model.options(s.face, s.heading) if o.source_id == gid)
        return Step(t, s, State(t.next_face, t.next_heading,
                                (s.xy[0] + float(t.displacement[0]), s.xy[1] + float(t.displacement[1]))))

    def landed(self, k: int, step: Step, outcome: str, duration: float) -> GaitRecord:
        """Observe (or dead-reckon) where the gait left the robot; update the belief."""
        t, before = step.transition, self.state
        new = observe(self.backend, self.origin) if self.measured else None
        if new is None:
            rs = self.backend.robot_state()
            face = rs.face if rs is not None else "unknown"
            full = next((o for o in self.model.options(before.face, before.heading)
                         if o.source_id == t.source_id), t)  # with its failure ends
            new = dead_reckon(before, full, face)
            if new is None:
                raise _Stop(f"landed on {face}, for which the model has no prediction: "
                            "without a position sensor where the robot is is unknown")
        if new.face == before.face:
            self.failed.add((before.face, t.source_id))
        self.index += 1
        self.state = new
        return GaitRecord(k, t.source_id, before.face, t.next_face, new.face, outcome, t.p,
                          new.xy, new.heading, step.after.xy, duration,
                          "measured" if self.measured else "dead-reckoned")


# ---- the navigation study (in-process twin, parallel over samples) ---------------------
_MODELS: dict[str, TransitionModel] = {}


def navigation_trial(task: tuple[str, Sequence[float], str, bool, dict, int]) -> dict[str, Any]:
    """One navigation on the in-process twin: (model path, goal, objective, replan,
    sample parameters, step limit) -> summary (reached, gaits, sim time, distance)."""
    path, goal, objective, replan, params, limit = task
    if path not in _MODELS:
        _MODELS[path] = TransitionModel.load(path)
    model = _MODELS[path]
    b = TwinBackend(twin(), with_nodes=True, fresh=True)
    try:
        place(b, DEFAULT_START_FACE, params)
    except BackendError:
        return {"outcome": "infeasible", "reached": False, "gaits": 0, "sim_s": 0.0,
                "distance_m": math.nan, "reason": "cannot stand on TC-6"}
    try:
        r = navigate(b, model, goal, objective, replan, settings=STUDY_PLANNER, step_limit=limit,
                     executor=executor_settings())
    except PlannerError as e:
        return {"outcome": "no plan", "reached": False, "gaits": 0, "sim_s": 0.0,
                "distance_m": math.hypot(*goal), "reason": str(e)}
    return {"outcome": "reached" if r.reached else "failed", "reached": r.reached,
            "gaits": r.gaits, "sim_s": round(r.duration, 2),
            "distance_m": round(r.final_distance(), 4), "reason": r.reason,
            "predicted_p": round(r.plans[0].probability if r.plans else r.predicted_reach or 0.0, 4),
            "plan_cpu_s": round(r.planning_cpu_s, 4),
            **({"windows_left": r.windows_left} if objective == POLICY else {}),
            "track": [list(x.xy) for x in r.records]}


#: The study plans with weighted A* (plans at most 3 x the optimal cost, within 20000
#: states): optimal A* needs minutes for the 1 m across-slope goal in Python.
STUDY_PLANNER = PlannerSettings(weight=3.0, max_expansions=20000,
                                time_budget=math.inf)  # results independent of the machine
#: The study's goals: 1 m downhill, uphill and across the design slope (x falls downhill).
STUDY_GOALS = {"downhill": (1.0, 0.0), "uphill": (-1.0, 0.0), "across": (0.0, 1.0)}
#: (planner, re-planning): every objective of OBJECTIVES with re-planning, then those
#: that do not price failures without (recovery pricing only matters with re-planning),
#: then the policy (closed loop by construction: a lookup after every gait)
STUDY_VARIANTS = (tuple((o, True) for o in OBJECTIVES)
                  + tuple((o, False) for o, obj in OBJECTIVES.items() if not obj.needs_failures)
                  + ((POLICY, True),))


def navigation_study(model_path: str, samples: Sequence[dict], pool, step_limit: int = 40,
                     goals: dict[str, tuple[float, float]] | None = None,
                     planners: Sequence[str] | None = None) -> list[dict]:
    """Every (goal, planner, re-planning) on every sample: one row per navigation;
    ``planners``: the objectives to include (default all of STUDY_VARIANTS')."""
    goals = goals or STUDY_GOALS
    variants = [v for v in STUDY_VARIANTS if planners is None or v[0] in planners]
    keys, tasks = [], []
    for gname, goal in goals.items():
        for objective, replan in variants:
            for j, s in enumerate(samples):
                keys.append((gname, objective, replan, j))
                tasks.append((str(model_path), goal, objective, replan, s, step_limit))
    out = pool.map(navigation_trial, tasks)
    return [{"goal": g, "objective": o, "replan": r, "sample": j, **res}
            for (g, o, r, j), res in zip(keys, out, strict=True)]


def study_table(rows: Sequence[dict]) -> list[dict]:
    """Per (goal, planner, re-planning): success rate with its Wilson CI, gaits and sim
    time of the successful runs, the predicted success probability of the first plan, the
    planning CPU per navigation (mean and most; NaN for runs of a study that did not
    record it)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["outcome"] == TrialOutcome.INFEASIBLE:
            continue
        groups.setdefault((r["goal"], r["objective"], r["replan"]), []).append(r)
    table = []
    for (g, o, rp), rs in groups.items():
        ok = [r for r in rs if r["reached"]]
        lo, hi = wilson_interval(len(ok), len(rs))
        table.append({"goal": g, "planner": o, "replan": rp, "runs": len(rs),
                      "reached": len(ok), "rate": len(ok) / len(rs), "ci_low": lo, "ci_high": hi,
                      "gaits_mean": float(np.mean([r["gaits"] for r in ok])) if ok else math.nan,
                      "sim_s_mean": float(np.mean([r["sim_s"] for r in ok])) if ok else math.nan,
                      "predicted_p": float(np.mean([r.get("predicted_p", 0.0) for r in rs])),
                      **_cpu(rs),
                      "ended": dict(Counter(_why(r) for r in rs if not r["reached"]))})
    return table


def _cpu(rs: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Planning CPU seconds per navigation of ``rs``: mean and most."""
    cpu = [r["plan_cpu_s"] for r in rs if "plan_cpu_s" in r]
    if len(cpu) < len(rs):
        return {"plan_cpu_mean": math.nan, "plan_cpu_max": math.nan}
    return {"plan_cpu_mean": float(np.mean(cpu)), "plan_cpu_max": float(np.max(cpu))}


def _why(row: Mapping[str, Any]) -> str:
    """What ended a navigation that did not reach its goal, in a few words."""
    reason = row.get("reason", "")
    for key, short in (("no plan", "no plan"), ("step limit", "step limit"),
                       ("finished short", "plan finished short"), ("off plan", "off plan"),
                       ("link lost", "link lost"), ("no prediction", "unknown face"),
                       ("policy gives up", "policy gives up"), ("no policy", "no policy")):
        if key in reason:
            return short
    return "other"


def study_markdown(table: Sequence[dict]) -> str:
    """The study table, and what ended the runs that did not arrive."""
    md = ["| goal (1 m) | planner | re-planning | reached | rate [95 % CI] | gaits (reached) | "
          "sim time [s] | predicted p (first plan as planned; policy: arrival within the "
          "step limit) | planning CPU per navigation [s] mean / most |",
          "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        md.append(f"| {t['goal']} | {t['planner']} | {'yes' if t['replan'] else 'no'} | "
                  f"{t['reached']}/{t['runs']} | {t['rate']:.2f} [{t['ci_low']:.2f}, "
                  f"{t['ci_high']:.2f}] | {t['gaits_mean']:.1f} | {t['sim_s_mean']:.0f} | "
                  f"{t['predicted_p']:.3f} | {_seconds(t.get('plan_cpu_mean'))} / "
                  f"{_seconds(t.get('plan_cpu_max'))} |")
    md += ["", "What ended the runs that did not reach the goal:", "",
           "| goal (1 m) | planner | re-planning | ended by |", "|---|---|---|---|"]
    for t in table:
        ended = ", ".join(f"{k} {v}" for k, v in sorted(t["ended"].items())) or "-"
        md.append(f"| {t['goal']} | {t['planner']} | {'yes' if t['replan'] else 'no'} | "
                  f"{ended} |")
    return "\n".join(md) + "\n"


def _seconds(v: float | None) -> str:
    return "-" if v is None or math.isnan(v) else f"{v:.2f}"


def paired_comparisons(rows: Sequence[dict]) -> list[dict]:
    """The study's comparisons paired on the same sampled robots, per goal: re-planning
    against open loop for each planner run both ways, then each two planners with
    re-planning. Per comparison: the samples both runs counted (neither infeasible), how
    many only the first / only the second reached, and the exact McNemar p."""
    got = _reached(rows)
    goals = list(dict.fromkeys(r["goal"] for r in rows))
    planners = list(dict.fromkeys(r["objective"] for r in rows))
    pairs = [(f"{o}: re-planning vs open loop", (o, True), (o, False)) for o in planners]
    pairs += [(f"re-planning: {a} vs {b}", (a, True), (b, True))
              for a, b in combinations(planners, 2)]
    out = []
    for goal in goals:
        for what, a, b in pairs:
            ra, rb = got.get((goal, *a)), got.get((goal, *b))
            if ra is None or rb is None:
                continue  # a variant the study did not run
            out.append({"goal": goal, "comparison": what, **_discordant(ra, rb)})
    return out


def _reached(rows: Sequence[dict]) -> dict[tuple, dict[int, bool]]:
    """(goal, planner, re-planning) -> sample -> reached, the infeasible samples left out."""
    got: dict[tuple, dict[int, bool]] = {}
    for r in rows:
        if r["outcome"] != TrialOutcome.INFEASIBLE:
            got.setdefault((r["goal"], r["objective"], r["replan"]), {})[r["sample"]] = \
                bool(r["reached"])
    return got


def _discordant(a: Mapping[int, bool], b: Mapping[int, bool]) -> dict[str, Any]:
    """Two runs' arrivals (sample -> reached) paired on the samples both counted: how many,
    how many only ``a`` / only ``b`` reached, and the exact McNemar p."""
    common = set(a) & set(b)
    only_a = sum(a[j] and not b[j] for j in common)
    only_b = sum(b[j] and not a[j] for j in common)
    return {"samples": len(common), "only_first": only_a, "only_second": only_b,
            "p_mcnemar": mcnemar_exact(only_a, only_b)}


class StudyMismatchError(ValueError):
    """Two navigation studies that are not of the same sampled robots."""


def between_studies(first: Sequence[dict], second: Sequence[dict]) -> list[dict]:
    """Two navigation studies of the same sampled robots (the same ``--seed`` and
    ``--samples``; e.g. two transition models) paired per (goal, planner, re-planning)
    both ran: the samples both counted, how many each reached, how many only the first /
    only the second reached, and the exact McNemar p. Raises :class:`StudyMismatchError` when
    they cannot be of the same robots: standing on TC-6 is the robot's, decided before
    any model is read, so the infeasible samples must be the same, and so must each
    variant's sample indices."""
    def infeasible(rows):
        return {r["sample"] for r in rows if r["outcome"] == TrialOutcome.INFEASIBLE}

    def samples(rows):
        out: dict[tuple, set[int]] = {}
        for r in rows:
            out.setdefault((r["goal"], r["objective"], r["replan"]), set()).add(r["sample"])
        return out

    bad_a, bad_b = infeasible(first), infeasible(second)
    if bad_a != bad_b:
        raise StudyMismatchError(
            f"not the same sampled robots: cannot stand on TC-6 in the first only "
            f"{sorted(bad_a - bad_b)}, in the second only {sorted(bad_b - bad_a)}; run both "
            "studies with the same --seed and --samples")
    sa, sb = samples(first), samples(second)
    both = [k for k in sa if k in sb]
    if not both:
        raise StudyMismatchError("the two studies have no (goal, planner, re-planning) in common")
    for k in both:
        if sa[k] != sb[k]:
            raise StudyMismatchError(
                f"{k[0]}, {k[1]}, {'re-planning' if k[2] else 'open loop'}: the studies ran "
                f"{len(sa[k])} and {len(sb[k])} samples; run both with the same --samples")
    ra, rb = _reached(first), _reached(second)
    out = []
    for k in both:
        a, b = ra.get(k, {}), rb.get(k, {})
        out.append({"goal": k[0], "planner": k[1], "replan": k[2],
                    "first": sum(a.values()), "second": sum(b.values()), **_discordant(a, b)})
    return out


def between_markdown(rows: Sequence[Mapping[str, Any]], names: tuple[str, str]) -> str:
    """:func:`between_studies` as a table, with the arrivals summed over its rows (no
    p-value for the sum: its rows share the sampled robots)."""
    a, b = names
    md = [f"| goal (1 m) | planner | re-planning | samples | reached: {a} / {b} | "
          f"{a} only / {b} only | exact McNemar p |", "|---|---|---|---|---|---|---|"]
    md += [f"| {r['goal']} | {r['planner']} | {'yes' if r['replan'] else 'no'} | "
           f"{r['samples']} | {r['first']} / {r['second']} | {r['only_first']} / "
           f"{r['only_second']} | {r['p_mcnemar']:.2g} |" for r in rows]
    fewer = sum(r["first"] < r["second"] for r in rows)
    more = sum(r["first"] > r["second"] for r in rows)

    def n(k: int, what: str) -> str:
        return f"{k} {what}{'' if k == 1 else 's'}"

    md += ["", f"Over the {n(len(rows), 'row')}: the goal reached by "
               f"{n(sum(r['first'] for r in rows), 'run')} with {a} and "
               f"{sum(r['second'] for r in rows)} with {b}; {a} "
               f"reaches more in {n(more, 'row')}, fewer in {n(fewer, 'row')}, as many in "
               f"{n(len(rows) - more - fewer, 'row')}."]
    return "\n".join(md) + "\n"


def paired_markdown(pairs: Sequence[Mapping[str, Any]]) -> str:
    md = ["| goal (1 m) | comparison | samples | reached by the first only / the second only "
          "| exact McNemar p |", "|---|---|---|---|---|"]
    md += [f"| {c['goal']} | {c['comparison']} | {c['samples']} | {c['only_first']} / "
           f"{c['only_second']} | {c['p_mcnemar']:.2g} |" for c in pairs]
    return "\n".join(md) + "\n"


def plot_study(rows: Sequence[dict], table: Sequence[dict], path) -> None:
    """Success rates per goal and planner (bars with CIs) and the ground tracks of the
    re-planning variant that reached the goals most often (the first of a tie)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    goals = list(dict.fromkeys(t["goal"] for t in table))
    variants = list(dict.fromkeys((t["planner"], t["replan"]) for t in table))
    w = 0.8 / max(1, len(variants))
    for k, (o, rp) in enumerate(variants):
        ts = [next((t for t in table if t["goal"] == g and t["planner"] == o and t["replan"] == rp),
                   None) for g in goals]
        x = np.arange(len(goals)) + (k - (len(variants) - 1) / 2) * w
        y = [t["rate"] if t else 0 for t in ts]
        err = [[t["rate"] - t["ci_low"] if t else 0 for t in ts],
               [t["ci_high"] - t["rate"] if t else 0 for t in ts]]
        ax[0].bar(x, y, w, yerr=err, capsize=3,
                  label=f"{o}, {'re-planning' if rp else 'open loop'}")
    ax[0].set_xticks(range(len(goals)), goals)
    ax[0].set_ylabel("goal reached (95 % Wilson CI)")
    ax[0].set_ylim(0, 1.05)
    ax[0].legend(fontsize=7)
    closed = [t for t in table if t["replan"]] or list(table)
    best = max(dict.fromkeys(t["planner"] for t in closed),
               key=lambda o: sum(t["reached"] for t in closed if t["planner"] == o), default="")
    for r in rows:
        if r["objective"] == best and r["replan"] and r.get("track"):
            xy = np.array([[0.0, 0.0]] + r["track"])
            ax[1].plot(xy[:, 0], xy[:, 1], "-", lw=0.7, alpha=0.5,
                       color="g" if r["reached"] else "r")
    for g, (gx, gy) in STUDY_GOALS.items():
        ax[1].plot(gx, gy, "k*", ms=10)
        ax[1].annotate(g, (gx, gy), fontsize=8)
    ax[1].set_aspect("equal")
    ax[1].set_xlabel("x [m] (downhill)")
    ax[1].set_ylabel("y [m]")
    ax[1].set_title(f"{best} with re-planning: most arrivals (green: reached)", fontsize=9)
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_study(rows: Sequence[dict], out, header: str) -> tuple[Any, list[dict]]:
    """The navigation study's files in directory ``out``: the runs
    (navigation_runs.json), the figure (navigation.png) and navigation.md (``header``:
    its first paragraph, how it was produced). Returns (navigation.md's path, the table)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = study_table(rows)
    (out / "navigation_runs.json").write_text(json.dumps(list(rows), indent=0) + "\n")
    plot_study(rows, table, out / "navigation.png")
    planners = list(dict.fromkeys(r["objective"] for r in rows))
    md = (f"# Long-distance rolling: {', '.join(planners)}\n\n"
          + header + "\n\n" + study_markdown(table)
          + "\nPaired on the same sampled robots:\n\n" + paired_markdown(paired_comparisons(rows))
          + "\n![navigation](navigation.png)\n")
    (out / "navigation.md").write_text(md)
    return out / "navigation.md", table
