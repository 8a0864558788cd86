"""The stochastic-shortest-path policy over the transition model (issue 38): planted
models whose expected gaits are known, the failures it prices where the A* planners do
not, its table lookups, and its predictions against its own execution on the model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tensegrity_eval.planning.model import GaitResponse, PlannerError, TransitionModel
from tensegrity_eval.planning.planner import PlannerSettings, State, plan
from tensegrity_eval.planning.policy import PolicySettings, solve_policy
from tensegrity_eval.planning.rollout import rollouts
from tensegrity_eval.trial.gait import Gait

DIRS = (0.0, math.pi / 2, math.pi, -math.pi / 2)
DL = (0.03, 0.0, 0.0, -0.03, 0.0, -0.03)
#: measured in the twin at design: TC-6 -> TO-11 [m], and the heading it ends in [deg]
ROLL, YAW = (0.090, 0.007), 136.0
START = State("TC-6", 0.0, (0.0, 0.0))
FINE = PlannerSettings(cell=0.01, tolerance=0.02)
SMALL = PolicySettings(margin=0.1)


def roll(gid: int, p: float, fails: dict[str, tuple[int, tuple[float, float]]] | None = None):
    """TC-6 -> TO-11 with success ``p`` at every slope direction; its failures end at
    ``fails`` (face -> (count, displacement [m])), or stay put where None."""
    counts = {f: n for f, (n, _d) in (fails or {}).items()}
    motion = {f: (d[0], d[1], 0.0) for f, (_n, d) in (fails or {}).items()}
    return GaitResponse(Gait(gid, "TC-6", "TO-11", DL), DIRS, (p,) * 4, ((0.0, 1.0),) * 4,
                        (ROLL,) * 4, (math.radians(YAW),) * 4, (counts,) * 4, (24,) * 4,
                        (motion,) * 4 if fails else ())


def model(*responses) -> TransitionModel:
    return TransitionModel(list(responses), math.radians(5.0))


def test_a_gait_tried_until_it_rolls_costs_one_over_its_success_probability():
    pol = solve_policy(model(roll(101, 0.9)), START, ROLL, FINE, SMALL)
    assert pol.converged
    assert pol.expected_gaits(START) == pytest.approx(1 / 0.9, abs=1e-5)
    assert pol.reach_probability(START, 1) == pytest.approx(0.9)
    assert pol.reach_probability(START, 2) == pytest.approx(0.99)
    assert pol.action(START) == 101


def test_the_policy_takes_the_less_likely_gait_whose_failures_it_recovers_from():
    # 101 rolls more often, but its failures throw the robot 3 m away (out of the
    # window: a navigation that never arrives); 103's failures leave it where it was
    likely = roll(101, 0.6, {"TC-2": (1, (3.0, 0.0))})
    safe = roll(103, 0.4, {"TC-6": (1, (0.0, 0.0))})
    pol = solve_policy(model(likely, safe), START, ROLL, FINE, SMALL)
    assert pol.action(START) == 103
    assert pol.expected_gaits(START) == pytest.approx(1 / 0.4, abs=1e-5)
    robust = plan(model(likely, safe), START, ROLL, "robust", FINE)
    assert [s.transition.source_id for s in robust.steps] == [101]  # -log p alone


def test_a_gait_known_to_fail_for_this_robot_gives_way_to_the_next_best():
    likely = roll(101, 0.6, {"TC-2": (1, (3.0, 0.0))})
    safe = roll(103, 0.4, {"TC-6": (1, (0.0, 0.0))})
    pol = solve_policy(model(likely, safe), START, ROLL, FINE, SMALL)
    assert pol.action(START, frozenset({("TC-6", 103)})) == 101
    assert pol.action(START, frozenset({("TC-6", 103), ("TC-6", 101)})) is None


def test_where_no_gait_ever_rolls_the_policy_gives_up_and_never_arrives():
    pol = solve_policy(model(roll(101, 0.0)), START, ROLL, FINE, SMALL)
    assert pol.action(START) is None
    assert pol.expected_gaits(START) == SMALL.dead_end
    assert pol.reach_probability(START, 40) == 0.0


def test_a_state_outside_the_window_has_no_action_and_the_dead_end_value():
    pol = solve_policy(model(roll(101, 0.9)), START, ROLL, FINE, SMALL)
    far = State("TC-6", 0.0, (2.0, 0.0))
    assert pol.index(far) is None and pol.action(far) is None
    assert pol.expected_gaits(far) == SMALL.dead_end


@pytest.mark.parametrize("kwargs, match", [({"margin": -1.0}, "margin must be >= 0"),
                                           ({"dead_end": 0.5}, "dead_end must be > 1")])
def test_bad_policy_settings_are_refused_with_the_reason(kwargs, match):
    with pytest.raises(PlannerError, match=match):
        PolicySettings(**kwargs)


def test_a_goal_beyond_the_workspace_is_refused_as_the_planners_refuse_it():
    with pytest.raises(PlannerError, match="workspace"):
        solve_policy(model(roll(101, 0.9)), START, (50.0, 0.0))


@pytest.mark.slow
def test_the_shipped_models_policy_predicts_what_its_execution_on_the_model_gives():
    """The grid rounds every displacement to 4 cm and every heading to 15 deg, once per
    gait. Run on the model without rounding (1 m downhill, every try a fresh draw as the
    policy assumes), the policy arrives as often within 40 gaits as it predicts (1.000)
    and in 4 % more gaits than the 13.02 it predicts (2299 runs, 3 seeds: 13.56 +- 0.07):
    the grid's own error, bounded here at 6 % on 300 runs (13.46 +- 0.19)."""
    tm = TransitionModel.load("current")
    goal = (1.0, 0.0)
    pol = solve_policy(tm, START, goal)
    assert pol.converged
    gaits = rollouts(pol, tm, START, goal, 300, 40, "try", seed=0).arrived
    mean, predicted = float(np.mean(gaits)), pol.expected_gaits(START)
    assert abs(mean - predicted) < 0.06 * predicted, (mean, predicted)
    assert abs(len(gaits) / 300 - pol.reach_probability(START, 40)) < 0.02


# ---- model robots whose outcomes persist (planning.rollout) -------------------------------

def _rate_near(r, truth: float) -> None:
    """The arrival rate within 4 binomial standard errors of ``truth``."""
    assert abs(r.rate - truth) < 4 * math.sqrt(truth * (1 - truth) / r.runs) + 1e-9, \
        (r.rate, truth, r.ended)


def test_a_gait_that_fails_for_a_robot_fails_again_and_half_the_robots_arrive():
    """One gait, p 0.5, its failures stay put. Drawn afresh each try the robot arrives
    within 10 gaits 1 - 0.5^10 of the time; when the outcome is the robot's, the half whose
    gait works arrive at once and the rest drop the gait and give up (or, not dropping
    it, fail until the step limit)."""
    tm = model(roll(101, 0.5))
    pol = solve_policy(tm, START, ROLL, FINE, SMALL)
    fresh = rollouts(pol, tm, START, ROLL, 2000, 10, "try")
    _rate_near(fresh, 1 - 0.5 ** 10)
    kept = rollouts(pol, tm, START, ROLL, 2000, 10, "gait", drop_failed=True)
    _rate_near(kept, 0.5)
    lo, hi = kept.interval()  # 95 % Wilson
    assert lo < kept.rate < hi and hi - lo < 0.05
    assert set(kept.arrived) == {1} and set(kept.ended) == {"policy gives up"}
    stubborn = rollouts(pol, tm, START, ROLL, 2000, 10, "gait")
    assert set(stubborn.ended) == {"step limit"}


def test_a_robot_whose_outcome_is_shared_by_its_gaits_has_no_second_chance():
    """Two gaits to the goal, p 0.6 and 0.4, failures staying put, the failed one
    dropped: with an outcome per robot and gait, a robot arrives unless both fail (1 -
    0.4 x 0.6 = 0.76); with one per robot for every gait, only where the likelier works
    (0.6)."""
    tm = model(roll(101, 0.6, {"TC-6": (1, (0.0, 0.0))}), roll(103, 0.4, {"TC-6": (1, (0.0, 0.0))}))
    pol = solve_policy(tm, START, ROLL, FINE, SMALL)
    _rate_near(rollouts(pol, tm, START, ROLL, 2000, 10, "gait", drop_failed=True), 0.76)
    _rate_near(rollouts(pol, tm, START, ROLL, 2000, 10, "robot", drop_failed=True), 0.6)


def test_an_unknown_persistence_is_refused_with_the_choices():
    tm = model(roll(101, 0.5))
    pol = solve_policy(tm, START, ROLL, FINE, SMALL)
    with pytest.raises(PlannerError, match="use one of try, gait, robot"):
        rollouts(pol, tm, START, ROLL, 1, 1, "sometimes")


# ---- execution: the navigation looks the gait up after every one ------------------------------

def _twin(**values):
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    ph = TensegrityPhysics(SimConfig())
    b = TwinBackend(ph, with_nodes=True)
    b.configure({"start_face": "TC-6", **values})
    b.reset()
    return ph, b


#: The navigation model's one gait per face kind makes one chain of rolls, which 15 deg
#: heading bins and 4 cm cells round off course (the policy gives up); at 5 deg and 2 cm
#: the grid's chain is the model's (5 rolls, 5 / 0.9 = 5.56 expected gaits).
CHAIN = PlannerSettings(heading_bin=math.radians(5.0), cell=0.02)


def test_the_grid_follows_a_single_chain_of_rolls_only_when_fine_enough(model):
    start = State("TC-6", 0.0, (0.0, 0.0))
    coarse = solve_policy(model, start, (0.25, 0.0))
    assert coarse.action(start) is None
    fine = solve_policy(model, start, (0.25, 0.0), CHAIN)
    assert fine.expected_gaits(start) == pytest.approx(5 / 0.9, abs=1e-5)
    assert len(plan(model, start, (0.25, 0.0), "fewest").steps) == 5


@pytest.mark.slow
def test_a_policy_navigation_on_the_twin_reaches_a_goal_a_few_rolls_downhill(model):
    from tensegrity_eval.planning.navigation import navigate

    ph, b = _twin()
    with ph:
        res = navigate(b, model, (0.25, 0.0), "policy", settings=CHAIN, step_limit=10)
    assert res.reached, res.reason
    assert res.plans == []  # looked up, never searched
    assert res.records[0].final_face == "TO-11"
    assert 0.0 < res.predicted_reach <= 1.0 and res.expected_gaits >= len(res.records) / 2
    assert res.planning_cpu_s > 0.0  # the solve and the look-ups, counted


@pytest.mark.slow
def test_a_policy_navigation_drops_a_gait_that_fails_for_its_robot_and_then_gives_up(model):
    from tensegrity_eval.planning.navigation import navigate

    ph, b = _twin(actuation_factor=0.2)  # nothing rolls: the one gait from TC-6 stays put
    with ph:
        res = navigate(b, model, (0.25, 0.0), "policy", settings=CHAIN, step_limit=6)
    assert not res.reached
    assert len(res.records) == 1 and res.records[0].final_face == "TC-6"
    assert res.reason.startswith("the policy gives up on TC-6 at (")


def test_the_navigation_objectives_are_the_planners_and_the_policy():
    from tensegrity_eval.nodes.navigator_node import navigator_parameters
    from tensegrity_eval.planning.planner import OBJECTIVES
    from tensegrity_eval.planning.policy import navigation_objectives

    assert tuple(navigation_objectives()) == (*OBJECTIVES, "policy")
    assert navigator_parameters()["objective"].choices == tuple(navigation_objectives())


def test_a_state_outside_the_last_policys_window_gets_a_policy_whose_window_holds_it():
    """What a navigation does when its robot rolls out of the window: the policy of a
    window around where it is (a policy solved before for the same model, goal and
    settings is reused while its window holds the state)."""
    from tensegrity_eval.planning.policy import policy_for

    m = model(roll(101, 0.9))
    first = policy_for(m, START, ROLL, FINE, SMALL)
    assert policy_for(m, State("TC-6", 0.0, (0.05, 0.0)), ROLL, FINE, SMALL) is first
    away = State("TC-6", 0.0, (-0.5, 0.3))
    assert first.index(away) is None
    again = policy_for(m, away, ROLL, FINE, SMALL)
    assert again is not first and again.index(away) is not None
