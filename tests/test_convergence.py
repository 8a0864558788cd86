"""The time-step convergence summary: agreement with the finest step decides."""
from __future__ import annotations

from tensegrity_eval.analysis.convergence import TrialPoint, chosen_step, summarise, table


def _points(dt, outcomes, touching=3):
    return [TrialPoint(dt, gid, s, o, "TO-11" if o == "success" else "TC-6", touching, 0.1)
            for (gid, s), o in outcomes.items()]


def _grid(flip=()):
    """Two gaits x 50 samples, all successes except the samples in ``flip``."""
    return {(g, s): ("failure" if (g, s) in flip else "success") for g in (1, 10) for s in range(50)}


def test_a_step_whose_trials_all_agree_with_the_finest_is_converged():
    pts = _points(0.004, _grid()) + _points(0.002, _grid()) + _points(0.001, _grid())
    summary = summarise(pts)
    assert [s.dt for s in summary] == [0.004, 0.002, 0.001]
    assert summary[0].agreement == 1.0 and summary[0].max_rate_diff == 0.0
    assert chosen_step(summary) == 0.004


def test_a_step_with_a_success_rate_off_by_more_than_4_points_is_not_converged():
    # 3 flips in gait 1 only: agreement 97 % (>= 95 %) but gait 1's rate is off by 6 pp
    coarse = _grid(flip={(1, 0), (1, 1), (1, 2)})
    pts = _points(0.004, coarse) + _points(0.002, _grid()) + _points(0.001, _grid())
    summary = summarise(pts)
    assert summary[0].agreement == 0.97 and abs(summary[0].max_rate_diff - 0.06) < 1e-12
    assert not summary[0].converged
    assert chosen_step(summary) == 0.002


def test_flips_that_cancel_in_the_rate_still_count_against_agreement():
    # 3 successes lost and 3 gained in gait 1: same rate, agreement 94 %
    coarse = _grid(flip={(1, 0), (1, 1), (1, 2)})
    fine = _grid(flip={(1, 3), (1, 4), (1, 5)})
    summary = summarise(_points(0.004, coarse) + _points(0.001, fine))
    assert summary[0].max_rate_diff == 0.0 and summary[0].agreement == 0.94
    assert chosen_step(summary) is None


def test_rests_on_fewer_than_three_nodes_are_counted_and_infeasible_samples_left_out():
    pts = _points(0.004, _grid(), touching=2) + _points(0.001, _grid())
    pts.append(TrialPoint(0.004, 1, 99, "infeasible", "none", 5, float("nan")))
    summary = summarise(pts)
    assert summary[0].short_rests == 100 and summary[0].infeasible == 1
    assert summary[0].compared == 100
    assert "| 4 | 100 | 100.0 % | 0.0 | 100 | 1 | 0 |" in table(summary)


def test_a_sample_feasible_at_one_step_only_is_a_disagreement():
    """The reviewer's case: 20 of 50 samples infeasible at 4 ms but fine at 1 ms."""
    coarse = _points(0.004, _grid())
    for p in list(coarse):
        if p.sample < 20:
            coarse.remove(p)
            coarse.append(TrialPoint(0.004, p.gait_id, p.sample, "infeasible", "none", 5,
                                     float("nan")))
    summary = summarise(coarse + _points(0.001, _grid()))
    assert summary[0].agreement == 0.6 and summary[0].infeasible == 40
    assert chosen_step(summary) is None


def test_a_step_at_which_the_twin_diverged_is_not_converged():
    coarse = _points(0.004, _grid())
    coarse[0] = TrialPoint(0.004, coarse[0].gait_id, coarse[0].sample, "diverged", "none", 0,
                           float("nan"))
    summary = summarise(coarse + _points(0.002, _grid()) + _points(0.001, _grid()))
    assert summary[0].diverged == 1 and not summary[0].converged
    assert chosen_step(summary) == 0.002
