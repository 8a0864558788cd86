"""The transition model's geometry and the planners (synthetic responses, real symmetry)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tensegrity_eval.trial.gait import Gait
from tensegrity_eval.planning.model import GaitResponse, PlannerError, TransitionModel, heading
from tensegrity_eval.planning.planner import PlannerSettings, State, plan
from tensegrity_msgs_py.symmetry import element_mapping

DIRS = (0.0, math.pi / 2, math.pi, -math.pi / 2)
DL = (0.03, 0.0, 0.0, -0.03, 0.0, -0.03)


def response(gid, start, target, p, disp, yaw=0.0):
    return GaitResponse(Gait(gid, start, target, DL), DIRS, tuple(p), ((0.0, 1.0),) * 4,
                        tuple(disp), (yaw,) * 4, ({},) * 4, (24,) * 4)


# measured in the twin at design (old library gaits 1, 10, 13): displacement [m] and the
# heading on the new face relative to the start heading [deg]
ROLLS = {("TC-6", "TO-11"): ((0.090, 0.007), 136.0), ("TO-5", "TC-1"): ((0.053, 0.037), 93.0),
         ("TO-5", "TC-2"): ((-0.002, -0.052), -151.0)}


def physical(gid, start, target, p):
    d, yaw = ROLLS[(start, target)]
    return response(gid, start, target, [p] * 4, [d] * 4, math.radians(yaw))


def model(p_fast=0.5, p_slow=0.95):
    """From TC-6 one roll; from TO-5 a reliable and an unreliable one."""
    r = [physical(101, "TC-6", "TO-11", 0.9),
         physical(102, "TO-5", "TC-1", p_fast),
         physical(103, "TO-5", "TC-2", p_slow)]
    return TransitionModel(r, math.radians(5.0))


def test_a_gait_at_heading_zero_on_its_canonical_face_is_what_was_measured():
    opts = {t.source_id: t for t in model().options("TC-6", 0.0)}
    assert set(opts) == {101}
    assert opts[101].next_face == "TO-11" and opts[101].p == 0.9
    assert opts[101].displacement == pytest.approx([0.090, 0.007])
    assert math.degrees(opts[101].next_heading) == pytest.approx(136.0, abs=0.5)
    assert opts[101].gait.delta == DL


def test_turning_the_robot_turns_its_displacement_and_the_slope_it_feels():
    r = response(101, "TC-6", "TO-11", [0.9, 0.5, 0.1, 0.7], [(0.1, 0.0)] * 4)
    m = TransitionModel([r], math.radians(5.0))
    t = m.options("TC-6", math.pi / 2)[0]
    assert t.displacement == pytest.approx([0.0, 0.1], abs=1e-12)
    assert t.p == pytest.approx(0.7)  # the slope now falls towards -90 deg in its frame
    t = m.options("TC-6", math.pi / 4)[0]
    assert t.p == pytest.approx((0.9 + 0.7) / 2)  # interpolated between 0 and -90 deg


def test_interpolation_over_slope_directions_stays_between_the_measured_values():
    dirs = (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)  # as plan-model writes them
    r = GaitResponse(Gait(101, "TC-6", "TO-11", DL), dirs, (0.84, 0.63, 1.0, 1.0),
                     ((0.0, 1.0),) * 4, ((0.1, 0.0),) * 4, (0.0,) * 4, ({},) * 4, (24,) * 4)
    for k, d in enumerate(dirs):
        assert r.at(d)[0] == pytest.approx(r.p[k])
    for th in np.linspace(-math.pi, math.pi, 73):
        assert 0.63 - 1e-12 <= r.at(th)[0] <= 1.0 + 1e-12
    assert r.at(-3 * math.pi / 4)[0] == pytest.approx(1.0)  # between 180 and 270 deg


def test_a_face_reached_by_an_improper_symmetry_mirrors_the_gait():
    m = TransitionModel([response(101, "TC-6", "TO-11", [0.9] * 4, [(0.1, 0.04)] * 4)],
                        math.radians(5.0))
    face = next(f for f in ("TC-1", "TC-2", "TC-3", "TC-4", "TC-5", "TC-7", "TC-8")
                if not element_mapping("TC-6", f).proper)
    t = m.options(face, 0.0)[0]
    assert t.displacement == pytest.approx([0.1, -0.04])
    assert t.next_face == element_mapping("TC-6", face).map_face("TO-11")


def test_each_planner_is_optimal_for_its_own_objective():
    start = State("TC-6", 0.0, (0.0, 0.0))
    m = model(p_fast=0.1)
    robust = plan(m, start, (0.6, 0.3), "robust")
    fewest = plan(m, start, (0.6, 0.3), "fewest")
    cost = lambda p: sum(-math.log(s.transition.p) + 0.05 for s in p.steps)  # noqa: E731
    assert len(fewest.steps) <= len(robust.steps)
    assert cost(robust) <= cost(fewest) + 1e-9
    assert robust.probability >= fewest.probability * (1 - 1e-9)
    for p in (robust, fewest):
        assert math.hypot(p.steps[-1].after.xy[0] - 0.6, p.steps[-1].after.xy[1] - 0.3) <= 0.1
        for a, b in zip(p.steps, p.steps[1:], strict=False):  # a chain: each gait starts where the last ended
            assert b.before == a.after and b.transition.gait.start_face == a.after.face


def test_of_two_gaits_that_go_the_same_way_the_robust_plan_takes_the_reliable_one():
    r = [physical(101, "TC-6", "TO-11", 0.9), physical(102, "TO-5", "TC-1", 0.3),
         physical(104, "TO-5", "TC-1", 0.9)]
    m = TransitionModel(r, math.radians(5.0))
    s = State("TC-6", 0.0, (0.0, 0.0))
    for _ in range(6):  # the goal: where six rolls of this (branch-free) chain end
        t = m.options(s.face, s.heading)[0]
        s = State(t.next_face, t.next_heading, tuple(np.add(s.xy, t.displacement)))
    p = plan(m, State("TC-6", 0.0, (0.0, 0.0)), s.xy, settings=PlannerSettings(tolerance=0.02))
    used = {s.transition.source_id for s in p.steps}
    assert 104 in used and 102 not in used


@pytest.mark.parametrize("goal,match", [((math.nan, 0.0), "not finite"),
                                        ((50.0, 0.0), "workspace"),
                                        (("a", 1), "two numbers")])
def test_bad_goals_are_refused_with_the_reason(goal, match):
    with pytest.raises(PlannerError, match=match):
        plan(model(), State("TC-6", 0.0, (0.0, 0.0)), goal)


def test_a_goal_no_gait_sequence_reaches_is_unreachable():
    m = TransitionModel([physical(101, "TC-6", "TO-11", 0.0)], math.radians(5.0))
    with pytest.raises(PlannerError, match="unreachable"):
        plan(m, State("TC-6", 0.0, (0.0, 0.0)), (1.0, 0.0),
             settings=PlannerSettings(max_expansions=2000))


def test_the_heading_of_the_robot_set_down_by_the_twin_is_near_zero():
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    with TensegrityPhysics(SimConfig()) as ph:
        for face in ("TC-6", "TO-5", "TC-2"):
            ph.reset(face)
            ph.settle(10.0)
            assert abs(heading(face, ph.P)) < math.radians(10.0)


def test_a_model_round_trips_through_json(tmp_path):
    m = model()
    m.save(tmp_path / "m.json")
    n = TransitionModel.load(tmp_path / "m.json")
    assert [r.as_dict() for r in n.responses] == [r.as_dict() for r in m.responses]
    with pytest.raises(PlannerError, match="plan-model"):
        TransitionModel.load(tmp_path / "absent.json")


def failing(gid, start, target, p, ends):
    """A physical roll whose failures end at ``ends``: face -> (count, (dx, dy))."""
    r = physical(gid, start, target, p)
    counts = {f: n for f, (n, _d) in ends.items()}
    motion = {f: (d[0], d[1], 0.0) for f, (_n, d) in ends.items()}
    return GaitResponse(r.gait, r.directions, r.p, r.ci, r.displacement, r.end_yaw,
                        (counts,) * 4, r.trials, (motion,) * 4)


def test_where_failures_end_is_predicted_as_it_was_measured():
    r = failing(101, "TC-6", "TO-11", 0.5, {"TC-6": (3, (0.001, 0.0)), "TC-2": (1, (0.2, 0.05))})
    t = TransitionModel([r], math.radians(5.0)).options("TC-6", 0.0)[0]
    ends = {f.face: f for f in t.failures}
    assert ends["TC-6"].share == pytest.approx(0.75) and ends["TC-2"].share == pytest.approx(0.25)
    assert ends["TC-2"].displacement == pytest.approx([0.2, 0.05])
    assert t.landing("TO-11").displacement == pytest.approx([0.090, 0.007])
    assert t.landing("TO-4") is None  # never seen: no prediction
    # turned by 90 deg, the failure's displacement turns with the robot
    t90 = TransitionModel([r], math.radians(5.0)).options("TC-6", math.pi / 2)[0]
    assert t90.landing("TC-2").displacement == pytest.approx([-0.05, 0.2], abs=1e-12)


def test_the_recovery_plan_takes_the_gait_whose_failures_lose_least():
    # two equally likely rolls TO-5 -> TC-1: one leaves the robot where it stood when it
    # fails, the other over-rolls it 0.15 m back: robust and fewest cannot tell them apart
    r = [physical(101, "TC-6", "TO-11", 0.9),
         failing(102, "TO-5", "TC-1", 0.6, {"TC-2": (4, (-0.15, 0.0))}),
         failing(104, "TO-5", "TC-1", 0.6, {"TO-5": (4, (0.0, 0.0))})]
    m = TransitionModel(r, math.radians(5.0))
    s = State("TC-6", 0.0, (0.0, 0.0))
    for _ in range(4):
        t = m.options(s.face, s.heading)[0]
        s = State(t.next_face, t.next_heading, tuple(np.add(s.xy, t.displacement)))
    p = plan(m, State("TC-6", 0.0, (0.0, 0.0)), s.xy, "recovery", PlannerSettings(tolerance=0.02))
    used = {s.transition.source_id for s in p.steps}
    assert 104 in used and 102 not in used


def test_a_model_without_failure_ends_prices_a_failure_as_staying_put():
    m = model()
    t = m.options("TO-5", 0.0)[0]
    assert t.failures == ()
    p = plan(m, State("TC-6", 0.0, (0.0, 0.0)), (0.3, 0.0), "recovery")
    assert p.steps and p.objective == "recovery"


def test_the_shipped_model_records_where_failures_end():
    from tensegrity_eval.nodes.navigator_node import default_model_path

    m = TransitionModel.load(default_model_path())
    r = next(r for r in m.responses if any(m_ for m_ in r.failure_motion))
    assert all(set(f) == set(fm) for f, fm in zip(r.failures, r.failure_motion, strict=True))


@pytest.mark.parametrize("name", ["current", "v1-nested"])
def test_each_named_model_holds_the_gaits_of_the_library_it_is_named_for(name):
    from tensegrity_eval.trial.gait import GaitLibrary, library_path

    lib = GaitLibrary.load(library_path(name, directional=True))
    m = TransitionModel.load(name)
    assert [r.gait.as_dict() for r in m.responses] == [g.as_dict() for g in lib.gaits]


def test_an_unknown_model_name_says_which_names_are_shipped():
    with pytest.raises(PlannerError, match="name one shipped with the package: current, "
                                           "v1-nested"):
        TransitionModel.load("v0-missing")
