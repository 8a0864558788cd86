"""Calibration on planted truths (issue 35; docs/calibration.md).

A known outcome function of the five parameters stands in for the twin (each gait rolls
when a linear score of the standardised parameters is positive, stays below a second
threshold, else ends on another face). Robots are drawn from the prior, each
experiment is drawn from its hidden robot, and the inference must recover what it was
not shown: the hidden hyperparameters inside their intervals as often as the intervals
say, and the robustness of gaits the experiment never ran.
"""
from __future__ import annotations

import numpy as np
import pytest

from tensegrity_msgs_py.interfaces import TrialRecord

from tensegrity_eval.calibration.bank import Bank, Proposal
from tensegrity_eval.calibration.inference import (CalibrationSettings, Experiment, Model,
                                                   calibrate, calibrated_robustness)
from tensegrity_eval.calibration.model import (HYPERPARAMETERS, CalibrationError, Prior,
                                               outcome_class, trial_values)
from tensegrity_eval.calibration.surrogate import Surrogate
from tensegrity_eval.campaigns.sampling import max_prestress

from planted import DESIGN, GAITS, MARGINALS, STD, UNSEEN, experiment, planted, write_trials

@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(20261224)
    bank = Bank.synthetic(Proposal.covering(MARGINALS), list(GAITS), 1500, planted, rng)
    return Model(bank, Prior(MARGINALS), CalibrationSettings(draws=3000, samples=256))


def test_a_trial_is_observed_as_its_outcome_class():
    def record(outcome, final):
        return TrialRecord("c", "t", 1, "TC-6", "TO-11", final, {}, 0, outcome)

    assert outcome_class(record("success", "TO-11")) == "success"
    assert outcome_class(record("failure", "TC-6")) == "stayed"
    assert outcome_class(record("failure", "TC-2")) == "other:TC-2"
    assert outcome_class(record("timeout", "none")) == "timeout"
    # the robot did not stand on the start face: nothing about the gait, but about the robot
    assert outcome_class(record("infeasible", "none")) == "infeasible"
    assert outcome_class(record("aborted", "none")) is None  # nothing about either


def test_the_prior_draws_robots_of_the_configs_marginals():
    thetas = Prior(MARGINALS).sample(20000, np.random.default_rng(1))
    k, a_sd = thetas[:, 0], thetas[:, HYPERPARAMETERS.index("actuation_sd")]
    assert k.mean() == pytest.approx(104.0, rel=0.02) and k.std() == pytest.approx(41.6, rel=0.05)
    # the spread of a robot's actuation error: half-normal, at most the config's spread
    assert np.all(a_sd >= 0) and np.median(a_sd) == pytest.approx(0.674 * 0.4, rel=0.05)
    assert np.all(thetas[:, 1] <= np.vectorize(max_prestress)(k) + 1e-9)  # buildable ropes only


def test_the_surrogate_learns_the_planted_classes_far_better_than_their_frequencies(model):
    for g in GAITS:
        s = model.surrogate(g)
        assert s.labels == ("other:TC-2", "stayed", "success")
        assert s.held_out_log_loss < 0.3 * s.base_log_loss, (g, s)


def test_a_gait_the_bank_never_ran_is_refused(model):
    with pytest.raises(CalibrationError, match=r"no trial of gait\(s\) \[9\]"):
        calibrate(model, Experiment(np.array([9]), np.array(["success"], dtype=object)))


def test_many_repeats_of_a_planted_robot_recover_its_actuation_inside_a_narrow_interval(model):
    truth = np.array([104.0, 6.497, 0.0345, 0.85, 0.05, np.radians(5.0), np.radians(1.0)])
    post = calibrate(model, experiment(truth, 60, np.random.default_rng(7)))
    rows = {r["name"]: r for r in post.summary()}
    a = rows["actuation_mean"]
    assert a["low"] <= 0.85 <= a["high"]
    assert a["contraction"] > 0.8  # 180 trials pin the actuation down
    assert a["high"] - a["low"] < 0.5 * (a["prior_high"] - a["prior_low"])


@pytest.mark.slow
def test_on_robots_drawn_from_the_prior_the_intervals_cover_the_hidden_truth_and_predict_unseen_gaits(model):
    """30 hidden robots, each calibrated from 3 gaits x 10 repeats (a lab's afternoon).
    A 90 % interval should hold the truth 90 % of the time: 30 robots give each rate a
    binomial sd of 0.055, so >= 0.70 (3.6 sd below) fails an inference that is wrong,
    not one that is unlucky. The calibrated robustness of the 3 gaits it did not run must be
    closer to their true rates (20000 planted trials each) than the prior's."""
    rng = np.random.default_rng(35)
    hits = np.zeros(len(HYPERPARAMETERS))
    err_post, err_prior, covered, near = [], [], [], []
    robots = Prior(MARGINALS).sample(30, rng)
    for truth in robots:
        post = calibrate(model, experiment(truth, 10, rng))
        rows = post.summary()
        hits += [r["low"] <= truth[j] <= r["high"] for j, r in enumerate(rows)]
        trials = trial_values(truth, 20000, MARGINALS, rng)
        for r in calibrated_robustness(model, post, UNSEEN, n=300):
            true = float(np.mean(planted(r["gait_id"], trials) == "success"))
            err_post.append(abs(r["mean"] - true))
            err_prior.append(abs(r["prior_mean"] - true))
            covered.append(r["low"] <= true <= r["high"])
            # a smooth surrogate never predicts exactly 0 or 1: a true rate of 0 against an
            # interval from 1e-5 is a miss above, and not one within a 1 pp tolerance
            near.append(r["low"] - 0.01 <= true <= r["high"] + 0.01)
    coverage = hits / len(robots)
    print("coverage", dict(zip(HYPERPARAMETERS, coverage.round(2), strict=True)), "robustness coverage",
          round(float(np.mean(covered)), 2), "within 1 pp", round(float(np.mean(near)), 2),
          "error", round(float(np.mean(err_post)), 3), "prior's", round(float(np.mean(err_prior)), 3))
    assert np.all(coverage >= 0.70), dict(zip(HYPERPARAMETERS, coverage, strict=True))
    assert np.mean(err_post) < 0.85 * np.mean(err_prior), (np.mean(err_post), np.mean(err_prior))
    assert np.mean(covered) >= 0.65, np.mean(covered)
    assert np.mean(near) >= 0.80, np.mean(near)


# ---- standing on the start face: an infeasible trial is an observation of the robot --------
def _soft_robots_roll_off(gait: int, x: np.ndarray) -> np.ndarray:
    """:func:`planted` where the robot stands, ``infeasible`` where it does not: a soft
    robot (low k) on a steep slope rolls off the start face."""
    z = (x - DESIGN) / STD
    return np.where(z[:, 0] - z[:, 4] < -1.0, "infeasible", planted(gait, x)).astype(object)


@pytest.fixture(scope="module")
def standing_model():
    rng = np.random.default_rng(20261225)
    bank = Bank.synthetic(Proposal.covering(MARGINALS), [1, 2], 1500, _soft_robots_roll_off, rng,
                          start_faces={1: "TC-6", 2: "TC-6"})
    return Model(bank, Prior(MARGINALS), CalibrationSettings(draws=3000, samples=256))


def _robot(k_z: float) -> np.ndarray:
    return np.array([DESIGN[0] + k_z * STD[0], 6.0, 0.0345, 1.0, 0.1, DESIGN[4], 0.3 * STD[4]])


def test_the_robustness_is_that_of_the_trials_that_stand_and_the_share_that_stands_is_reported(
        standing_model):
    """A campaign counts the trials that stand on the start face: a robot's calibrated
    robustness is its success rate among those (not its share of successes in all
    placements), with the share that stands beside it -- both against 20000 planted trials."""
    truth = _robot(-0.9)
    x = trial_values(truth, 20000, MARGINALS, np.random.default_rng(3))
    for g in (1, 2):
        c = _soft_robots_roll_off(g, x)
        stood = c != "infeasible"
        rate, stands = standing_model.rates_of(truth[None, :], [g])
        assert 0.2 < stood.mean() < 0.8  # the planted robot stands in some placements only
        # within 5 pp: a smooth surrogate of a sharp planted boundary (~2-4 pp measured)
        assert stands[0, 0] == pytest.approx(stood.mean(), abs=0.05), g
        assert rate[0, 0] == pytest.approx(np.mean(c[stood] == "success"), abs=0.05), g


def test_trials_that_did_not_stand_are_observed_and_dropping_them_biases_the_robot(standing_model):
    """A planted robot that falls off its start face in about two thirds of its placements
    (z_k - z_slope = -1.2; it falls off below -1). Calibrated from 10 trials of each gait
    with its infeasible ones observed, the posterior of z_k - z_slope holds the truth
    inside its central 90 %; with them dropped (as before) only the placements that stood
    are seen -- a stiffer robot, the truth in the posterior's far tail."""
    rng = np.random.default_rng(12)
    truth = _robot(-1.2)
    ids = np.array([1] * 10 + [2] * 10)
    c = np.concatenate([_soft_robots_roll_off(g, trial_values(truth, 10, MARGINALS, rng))
                        for g in (1, 2)]).astype(object)
    stood = c != "infeasible"
    assert 10 <= (~stood).sum() <= 16

    def cdf_at_truth(experiment: Experiment) -> float:
        post = calibrate(standing_model, experiment)
        d = (post.thetas[:, 0] - DESIGN[0]) / STD[0] \
            - (post.thetas[:, HYPERPARAMETERS.index("slope_mean")] - DESIGN[4]) / STD[4]
        return float(post.weights @ (d < -1.2))

    observed, dropped = cdf_at_truth(Experiment(ids, c)), cdf_at_truth(Experiment(ids[stood], c[stood]))
    assert 0.05 < observed < 0.95 and dropped < 0.05, (observed, dropped)


def test_a_surrogate_needs_enough_bank_trials():
    with pytest.raises(CalibrationError, match="at least 20 bank trials"):
        Surrogate.fit(np.zeros((5, 5)), ["success"] * 5)


def _power_law_outcome(x: np.ndarray) -> np.ndarray:
    """Rolls when the prestress exceeds c sqrt(k m), else ends on TC-2: a power law of k,
    F0 and m -- a plane in their logs, which a quadratic in the raw values bends around."""
    return np.where(x[:, 1] > 0.45 * np.sqrt(x[:, 0] * x[:, 2]), "success", "other:TC-2")


def test_a_surrogate_sees_stiffness_prestress_and_mass_by_their_log_where_a_power_law_decides():
    rng = np.random.default_rng(7)
    x = Proposal.covering(MARGINALS).sample(1200, rng)
    chosen = Surrogate.fit(x, _power_law_outcome(x))
    raw = Surrogate.fit(x, _power_law_outcome(x), coordinate_sets=((),))
    assert chosen.log_columns == (0, 1, 2)
    assert chosen.held_out_log_loss < 0.7 * raw.held_out_log_loss, (
        chosen.held_out_log_loss, raw.held_out_log_loss)
    fresh = Proposal.covering(MARGINALS).sample(2000, rng)
    truth = _power_law_outcome(fresh) == "success"
    k = chosen.labels.index("success")
    assert np.mean((chosen.probabilities(fresh)[:, k] > 0.5) == truth) > 0.97


def test_the_surrogates_replicates_spread_where_the_bank_is_thin_and_keep_the_fits_choices():
    rng = np.random.default_rng(9)
    thetas = Prior(MARGINALS).sample(200, rng)
    spread = {}
    for per_gait in (100, 1500):
        bank = Bank.synthetic(Proposal.covering(MARGINALS), [1], per_gait, planted, rng)
        model = Model(bank, Prior(MARGINALS), CalibrationSettings(samples=64, replicates=6))
        reps = model.replicates()
        assert len(reps) == 6
        full = model.surrogate(1).classes
        assert all(r.surrogate(1).classes.log_columns == full.log_columns
                   and r.surrogate(1).classes.penalty == full.penalty for r in reps)
        rates = np.array([r.rates_of(thetas, [1])[0][:, 0] for r in reps])
        spread[per_gait] = float(rates.std(axis=0).mean())
    assert spread[100] > 2 * spread[1500], spread


def test_a_surrogate_gives_a_robot_and_its_trials_the_probabilities_of_their_parameters():
    rng = np.random.default_rng(8)
    x = Proposal.covering(MARGINALS).sample(600, rng)
    sur = Surrogate.fit(x, _power_law_outcome(x))
    outer, inner = x[:4, :3], x[4:16, 3:].reshape(4, 3, 2)
    whole = np.concatenate([np.repeat(outer[:, None], 3, axis=1), inner], axis=-1)
    np.testing.assert_allclose(sur.probabilities_split(outer, inner), sur.probabilities(whole),
                               atol=1e-12)


# ---- reading trials: an experiment never reads the sampled parameters -------------------------
def _logged(gait, outcome, final, parameters, trial_id="g01-s000", start=None):
    from tensegrity_eval.campaigns.plans import LoggedTrial

    record = TrialRecord("c", trial_id, gait.gait_id, start or gait.start_face,
                         gait.expected_face, final, parameters, 0, outcome)
    return LoggedTrial(record, {"delta_mm": " ".join(repr(d * 1e3) for d in gait.delta)}, None)


@pytest.fixture(scope="module")
def library():
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    return GaitLibrary.load(default_library_path())


def test_an_experiment_reads_the_same_with_the_sampled_parameters_removed(library):
    from tensegrity_eval.calibration.observations import experiment_from_trials

    g = library.get(1)
    sampled = {"tendon_stiffness": 90.0, "initial_prestress": 5.0, "equivalent_node_mass": 0.03,
               "actuation_factor": 1.1, "slope": 0.08}
    trials = [_logged(g, "success", g.expected_face, sampled),
              _logged(g, "failure", g.start_face, sampled, "g01-s001"),
              _logged(g, "infeasible", "none", sampled, "g01-s002"),
              _logged(g, "aborted", "none", sampled, "g01-s003")]
    with_p, left = experiment_from_trials(trials, library)
    without, _ = experiment_from_trials([_logged(g, t.record.outcome, t.record.final_face, {},
                                                 t.record.trial_id) for t in trials], library)
    assert list(with_p.classes) == list(without.classes) == ["success", "stayed", "infeasible"]
    assert left == {"aborted": 1}


def test_a_trial_of_a_gait_the_library_does_not_have_or_from_another_face_is_refused(library):
    from tensegrity_eval.calibration.observations import experiment_from_trials
    from tensegrity_eval.trial.gait import Gait

    g = library.get(1)
    stranger = Gait(999, g.start_face, g.expected_face, g.delta)
    with pytest.raises(CalibrationError, match="gait 999 is not in the library"):
        experiment_from_trials([_logged(stranger, "success", g.expected_face, {})], library)
    other = Gait(1, g.start_face, g.expected_face, tuple(0.5 * d for d in g.delta))
    with pytest.raises(CalibrationError, match="ran another actuation"):
        experiment_from_trials([_logged(other, "success", g.expected_face, {})], library)
    with pytest.raises(CalibrationError, match="another start-face convention"):
        experiment_from_trials([_logged(g, "success", "TO-3", {}, start="TC-1")], library)


def test_a_bank_needs_the_sampled_parameters_of_a_twin_campaign(library):
    from tensegrity_eval.calibration.observations import bank_from_trials

    g = library.get(1)
    with pytest.raises(CalibrationError, match="records no tendon_stiffness"):
        bank_from_trials([_logged(g, "success", g.expected_face, {})], library)


# ---- the command: logs in, the robot and every gait's calibrated robustness out --------------
@pytest.mark.slow
def test_the_calibrate_command_writes_the_robot_and_a_config_that_runs(library, tmp_path, capsys):
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.cli import main

    planted_ids = {1: 1, 4: 2, 10: 3, 13: 4}  # library gait -> planted gait
    rng = np.random.default_rng(3)
    proposal = Proposal.covering(MARGINALS)
    write_trials(tmp_path / "bank", library, planted_ids,
                  {g: proposal.sample(250, rng) for g in planted_ids}, "bank")
    truth = np.array([110.0, 6.0, 0.036, 0.9, 0.08, np.radians(4.0), np.radians(1.0)])
    write_trials(tmp_path / "robot", library, planted_ids,
                  {g: trial_values(truth, 10, MARGINALS, rng) for g in (1, 4, 10)}, "robot")
    out = tmp_path / "out"
    assert main(["calibrate", str(tmp_path / "robot"), "--bank", str(tmp_path / "bank"),
                 "--out", str(out), "--draws", "2000", "--suggest", "10"]) == 0
    text = capsys.readouterr().out
    assert "## What to run next (10 more repeats of one gait)" in text
    assert "30 trials of 3 gait(s)" in text and "| 13 |" in text  # gait 13 predicted, not run
    for name in ("summary.md", "hyperparameters.csv", "robustness.csv", "calibrated.yaml",
                 "corner.png", "suggest.csv"):
        assert (out / name).stat().st_size > 0
    cfg = load_config("robustness", out / "calibrated.yaml")
    a = cfg.marginals["actuation_factor"]
    assert 0.5 < a.mean < 1.3 and a.std < MARGINALS["actuation_factor"].std  # it learnt
    # a gait the bank never ran is refused, the robot's trials named
    assert main(["calibrate", str(tmp_path / "robot"), "--bank", str(tmp_path / "bank"),
                 "--out", str(out), "--draws", "2000", "--library", "v1-nested"]) == 2
    assert main(["calibrate", str(tmp_path / "nowhere"), "--bank", str(tmp_path / "bank")]) == 2
    assert "no trials folder" in capsys.readouterr().err


def test_the_suggested_gait_is_an_informative_one_and_an_inert_gait_comes_last():
    """A gait that rolls whatever the robot is (planted score +5) tells nothing about the
    robot: running it cannot shrink the uncertainty of any gait's robustness."""
    from tensegrity_eval.calibration.inference import suggest

    def with_inert(g, x):
        return planted(g, x) if g != 7 else np.array(["success"] * len(x), dtype=object)

    rng = np.random.default_rng(11)
    bank = Bank.synthetic(Proposal.covering(MARGINALS), [1, 2, 3, 7], 800, with_inert, rng)
    m = Model(bank, Prior(MARGINALS), CalibrationSettings(draws=2000, samples=128))
    truth = np.array([104.0, 6.497, 0.0345, 1.0, 0.1, np.radians(5.0), np.radians(2.0)])
    post = calibrate(m, Experiment(np.array([1] * 5),
                                   planted(1, trial_values(truth, 5, MARGINALS, rng))))
    rows = suggest(m, post, repeats=10, simulations=30, robots=500)
    assert rows[-1]["gait_id"] == 7
    assert rows[-1]["expected_variance_after"] == pytest.approx(rows[-1]["variance_now"], rel=0.05)
    assert rows[0]["expected_variance_after"] < 0.8 * rows[0]["variance_now"]


def test_a_posterior_outside_its_bank_is_flagged_with_a_config_that_extends_it(tmp_path):
    """A bank over a quarter of the prior's spread, and a robot whose actuation falls
    short by 45 %: 60 repeats put its posterior where the bank has no trials, so the
    calibration says which gaits it extrapolates on, and the config it writes for their
    extension is a campaign config whose trials reach the robot."""
    import yaml

    from tensegrity_eval.calibration.support import OUTSIDE_LIMIT, extension_config, outside
    from tensegrity_eval.campaigns.loading import load_config

    rng = np.random.default_rng(8)
    narrow = Bank.synthetic(Proposal.covering(MARGINALS, widen=0.25), [1, 2, 3], 600, planted, rng)
    m = Model(narrow, Prior(MARGINALS), CalibrationSettings(draws=3000, samples=128))
    truth = np.array([104.0, 6.497, 0.0345, 0.55, 0.03, np.radians(5.0), np.radians(1.0)])
    post = calibrate(m, experiment(truth, 60, rng))
    rows = outside(m, post, [1, 2, 3])
    assert all(r.share > OUTSIDE_LIMIT for r in rows), rows
    # the short actuation is outside for most of them (as is the slope the narrow bank
    # cannot place: extrapolated, the posterior's slope wanders too)
    assert all(r.by_parameter["actuation_factor"] > 0.5 for r in rows), rows
    path = tmp_path / "extend.yaml"
    path.write_text(yaml.safe_dump(extension_config(post, [1, 2], "current")))
    cfg = load_config("robustness", path)
    a = cfg.marginals["actuation_factor"]
    assert [g.gait_id for g in cfg.gaits] == [1, 2]
    assert a.mean - 2 * a.std < 0.55 < a.mean + 2 * a.std  # its trials reach the robot
    # the same robot on a bank that covers the prior: nothing to extend
    wide = Model(Bank.synthetic(Proposal.covering(MARGINALS), [1, 2, 3], 600, planted, rng),
                 Prior(MARGINALS), CalibrationSettings(draws=3000, samples=128))
    near = Prior(MARGINALS).sample(1, np.random.default_rng(2))[0]
    assert all(r.share <= OUTSIDE_LIMIT
               for r in outside(wide, calibrate(wide, experiment(near, 10, rng)), [1, 2, 3]))
