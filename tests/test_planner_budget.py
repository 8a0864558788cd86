"""Planning to a far or unreachable goal (issue 21, item 11): before, the search ran
silently for 200-270 s (200000 states at ~1 ms each) and then said "no plan". Now it
reports its progress with an estimate of when it gives up, and ends at a wall-clock
budget with the reason (states searched, how close it came). Assertions are about what
happened (which budget ended the search, what was reported), never about durations."""
from __future__ import annotations

import math

import pytest

from tensegrity_eval.planning.study import STUDY_PLANNER
from tensegrity_eval.nodes.navigator_node import default_model_path
from tensegrity_eval.planning.model import PlannerError, TransitionModel
from tensegrity_eval.planning.planner import PlannerSettings, SearchProgress, State, plan

FAR = (-6.0, 3.0)  # 6.7 m uphill and across: far beyond what the search reaches
START = State("TC-6", 0.0, (0.0, 0.0))


@pytest.fixture(scope="module")
def model():
    return TransitionModel.load(default_model_path())


def test_a_far_goal_ends_at_the_time_budget_with_the_reason(model):
    st = PlannerSettings(time_budget=2.0)
    with pytest.raises(PlannerError) as e:
        plan(model, START, FAR, "robust", st)
    msg = str(e.value)
    assert msg.startswith("no plan to (-6, 3) m within the 2 s planning budget (")
    assert "states searched in" in msg and "m from the goal" in msg
    searched = int(msg.split("(")[2].split(" states")[0])
    assert 0 < searched < st.max_expansions  # the time budget ended it, not the state one


def test_a_long_search_reports_progress_and_when_it_gives_up(model):
    seen: list[SearchProgress] = []
    st = PlannerSettings(time_budget=3.0, progress=seen.append, progress_every=0.5)
    with pytest.raises(PlannerError):
        plan(model, START, FAR, "fewest", st)
    assert seen, "no progress was reported"
    for a, b in zip(seen, seen[1:], strict=False):
        assert b.expansions > a.expansions and b.elapsed > a.elapsed
        assert b.closest <= a.closest  # the closest approach never gets worse
    for p in seen:
        assert p.objective == "fewest" and p.goal == FAR
        assert 0.0 <= p.eta <= 3.0 - p.elapsed + 1e-9
        assert math.isfinite(p.closest) and p.closest < math.hypot(*FAR) + 0.5
        assert "gives up in <=" in p.line() and "budget 200000 states or 3 s" in p.line()


def test_a_quick_plan_reports_nothing(model):
    seen: list[SearchProgress] = []
    first = model.options("TC-6", 0.0)[0]
    goal = tuple(1.5 * first.displacement)
    p = plan(model, START, goal, "robust", PlannerSettings(progress=seen.append))
    assert p.steps and seen == []


def test_the_state_budget_still_ends_a_search_deterministically(model):
    st = PlannerSettings(max_expansions=500, time_budget=math.inf)
    with pytest.raises(PlannerError, match="within the search budget of 500 states"):
        plan(model, START, FAR, "robust", st)


def test_the_navigation_study_plans_without_a_time_limit():
    assert STUDY_PLANNER.time_budget == math.inf  # its results must not depend on the machine


@pytest.mark.slow
def test_plan_on_the_command_line_prints_progress_and_ends_with_one_line(capsys):
    from tensegrity_eval.cli import main

    assert main(["plan", "--goal=-6,3", "--budget", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any(line.startswith("planning robust to (-6, 3) m: ") for line in err[:-1])
    assert err[-1].startswith("tensegrity-eval plan: no plan to (-6, 3) m within the 3 s "
                              "planning budget")


def test_a_budget_that_is_not_a_positive_time_is_refused(capsys):
    from tensegrity_eval.cli import main

    assert main(["plan", "--goal=1,0", "--budget", "0"]) == 2
    assert "--budget 0 s: give a time in seconds > 0" in capsys.readouterr().err
