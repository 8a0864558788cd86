"""Simulation-based calibration of the calibration (docs/calibration.md, Validation): on a
planted bank, robots drawn from the prior are recovered with uniform ranks and right
coverage, a wrong prior is caught, the numbers do not depend on the workers, and the
command writes the check's files and exits by its verdict."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tensegrity_eval.calibration.bank import Bank, Proposal
from tensegrity_eval.calibration.inference import CalibrationSettings, Model, truncnorm_ppf
from tensegrity_eval.calibration.model import HYPERPARAMETERS, Prior
from tensegrity_eval.calibration.surrogate import Surrogate
from tensegrity_eval.calibration.validation import SbcSettings, posterior_cdf, run_sbc
from tensegrity_eval.campaigns.sampling import default_marginals

from planted import GAITS, MARGINALS, planted, write_trials


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(20261224)
    bank = Bank.synthetic(Proposal.covering(MARGINALS), list(GAITS), 1000, planted, rng)
    return Model(bank, Prior(MARGINALS), CalibrationSettings(draws=3000, samples=128))


def test_the_truncated_normal_inverse_matches_scipys_in_both_tails():
    rng = np.random.default_rng(0)
    for lo, hi in ((0.0, 2.0), (0.0, np.radians(30.0))):
        mu = rng.uniform(lo, hi, size=(2000, 1))
        sd = np.exp(rng.uniform(-9.0, 1.0, size=(2000, 1)))  # from a pin to wider than the range
        u = rng.random((1, 64))
        ours = truncnorm_ppf(u, mu, sd, lo, hi)
        theirs = stats.truncnorm.ppf(u, (lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)
        assert np.max(np.abs(ours - theirs) / sd) < 1e-10
        assert np.all((ours >= lo) & (ours <= hi))


def test_the_split_surrogate_gives_the_probabilities_of_the_whole_parameter_vector(model):
    s: Surrogate = model.surrogate(1)
    rng = np.random.default_rng(4)
    fixed = Prior(MARGINALS).sample(6, rng)[:, :3]
    inner = rng.normal([1.0, 0.09], [0.3, 0.03], size=(6, 9, 2))
    whole = np.concatenate([np.broadcast_to(fixed[:, None, :], (6, 9, 3)), inner], axis=-1)
    assert np.allclose(s.probabilities_split(fixed, inner), s.probabilities(whole), atol=1e-12)


def test_the_posterior_cdf_at_a_point_is_the_weight_below_it_and_half_the_weight_on_it():
    from tensegrity_eval.calibration.inference import Posterior

    thetas = np.tile(np.array([[1.0], [2.0], [3.0]]), (1, 7))
    post = Posterior(thetas, np.array([0.2, 0.3, 0.5]), 2.6, CalibrationSettings(), thetas)
    assert posterior_cdf(post, np.full(7, 2.0)) == pytest.approx(np.full(7, 0.2 + 0.15))
    assert posterior_cdf(post, np.full(7, 9.0)) == pytest.approx(np.ones(7))


@pytest.mark.slow
def test_robots_drawn_from_the_prior_get_uniform_ranks_and_right_coverage(model):
    """60 robots, 3 gaits x 10 repeats each: every hyperparameter's rank histogram (5 bins,
    12 robots expected in each) passes a chi-square test at p > 0.001, and its 90 %
    interval holds the truth at least 75 % of the time (60 robots: sd 0.039)."""
    result = run_sbc(model, SbcSettings(robots=60, gaits=(1, 2, 3), bins=5, predictive=100),
                     workers=2)
    p, cov = result.chi_square_p(), result.coverage()
    print("p", dict(zip(HYPERPARAMETERS, p.round(3), strict=True)),
          "coverage", dict(zip(HYPERPARAMETERS, cov.round(2), strict=True)))
    assert np.all(p > 0.001), dict(zip(HYPERPARAMETERS, p, strict=True))
    assert np.all(cov >= 0.75), dict(zip(HYPERPARAMETERS, cov, strict=True))
    mae, mae_prior, _ = result.prediction_errors()
    assert mae < 0.8 * mae_prior  # the unseen gaits 4-6 are predicted better than by the prior


def test_robots_wider_than_the_prior_are_caught_by_the_ranks(model):
    """Robots from twice the prior's spread: their truths fall in the posterior's tails,
    so the rank histograms pile up at both ends and the intervals undercover."""
    wide = Prior(default_marginals(0.8))
    result = run_sbc(model, SbcSettings(robots=30, gaits=(1, 2, 3), bins=5, predictive=50),
                     truth_prior=wide)
    hist = result.histograms()
    k = HYPERPARAMETERS.index("actuation_mean")
    assert result.chi_square_p()[k] < 0.001
    assert hist[k, 0] + hist[k, -1] > 0.6 * 30  # the ends, not the middle
    assert result.coverage()[k] < 0.7


def test_the_workers_do_not_change_a_number(model):
    one = run_sbc(model, SbcSettings(robots=3, gaits=(1, 2), predictive=20), workers=1)
    two = run_sbc(model, SbcSettings(robots=3, gaits=(1, 2), predictive=20), workers=2)
    assert np.array_equal(one.pits(), two.pits())
    assert [r.predictions for r in one.robots] == [r.predictions for r in two.robots]


def test_the_default_design_is_the_gaits_whose_success_varies_most_over_the_prior(model):
    """Gait 7 rolls on every robot: it tells nothing, and is never chosen."""
    from tensegrity_eval.calibration.validation import informative_gaits

    def with_inert(g, x):
        return planted(g, x) if g != 7 else np.array(["success"] * len(x), dtype=object)

    bank = Bank.synthetic(Proposal.covering(MARGINALS), [1, 2, 7], 400, with_inert,
                          np.random.default_rng(5))
    m = Model(bank, Prior(MARGINALS), CalibrationSettings(draws=500, samples=64))
    assert informative_gaits(m, 2, robots=500) == (1, 2)


@pytest.mark.slow
def test_the_check_command_writes_its_files_and_exits_by_its_verdict(tmp_path, capsys):
    from tensegrity_eval.cli import main
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    library = GaitLibrary.load(default_library_path())
    planted_ids = {1: 1, 4: 2, 10: 3}
    rng = np.random.default_rng(3)
    proposal = Proposal.covering(MARGINALS)
    write_trials(tmp_path / "bank", library, planted_ids,
                  {g: proposal.sample(200, rng) for g in planted_ids}, "bank")
    out = tmp_path / "check"
    status = main(["calibrate-check", "--bank", str(tmp_path / "bank"), "--robots", "12",
                   "--draws", "1000", "--bins", "3", "--gaits", "1", "4", "--workers", "1",
                   "--out", str(out)])
    text = capsys.readouterr().out
    assert "12 robots drawn from the prior" in text and "| 10 |" not in text
    for name in ("summary.md", "robots.csv", "predictions.csv", "ranks.png"):
        assert (out / name).stat().st_size > 0
    rows = (out / "robots.csv").read_text().splitlines()
    assert len(rows) == 13 and "actuation_mean_pit" in rows[0]
    failed = "Every criterion holds." not in (out / "summary.md").read_text()
    assert status == (1 if failed else 0)
    assert main(["calibrate-check", "--bank", str(tmp_path / "bank"), "--gaits", "99",
                 "--out", str(out)]) == 2
    assert "no trial of gait(s) [99]" in capsys.readouterr().err
