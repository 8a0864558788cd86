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

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from tensegrity_msgs_py.interfaces import ActuatorCommand, InterfaceError, TrialOutcome
from tensegrity_msgs_py.parameters import ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES

from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.planning.model import PlannerError, Transition, TransitionModel, heading
from tensegrity_eval.planning.planner import Plan, PlannerSettings, State, Step, plan
from tensegrity_eval.planning.policy import POLICY, Policy, PolicySettings, policy_for
from tensegrity_eval.trial.backend import BackendError, LinkLost
from tensegrity_eval.trial.executor import ExecutorSettings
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
