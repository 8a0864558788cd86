"""Sampling of the uncertain parameters and success-rate statistics."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tensegrity_msgs_py.parameters import UNCERTAIN
from tensegrity_eval.campaigns.sampling import (PARAMETER_NAMES, SamplingError, correlated_samples,
                                      default_marginals, iman_conover, percentile_values)
from tensegrity_eval.analysis.stats import fisher_exact, wilson_interval


def test_defaults_follow_the_paper_mean_design_std_04_design():
    m = default_marginals()
    for name, p in UNCERTAIN.items():
        assert m[name].mean == p.value and m[name].std == pytest.approx(0.4 * p.value)


def test_every_sample_lies_in_the_physical_validity_range():
    for s in correlated_samples(200, seed=3):
        for name, v in s.values.items():
            UNCERTAIN[name].validate(v)


def test_latin_hypercube_puts_one_sample_in_each_stratum_of_each_parameter():
    n = 40
    samples = correlated_samples(n, seed=4)
    m = default_marginals()
    for name in ("equivalent_node_mass", "actuation_factor", "slope", "tendon_stiffness"):
        u = np.array([m[name].cdf(s.values[name]) for s in samples])
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))


def test_iman_conover_induces_the_target_rank_correlation():
    target = np.eye(5)
    target[2, 3] = target[3, 2] = 0.7
    target[0, 4] = target[4, 0] = -0.5
    x = stats.qmc.LatinHypercube(d=5, seed=1).random(300)
    y = iman_conover(x, target)
    rho = stats.spearmanr(y).statistic
    assert rho[2, 3] == pytest.approx(0.7, abs=0.05)
    assert rho[0, 4] == pytest.approx(-0.5, abs=0.05)
    assert abs(rho[1, 2]) < 0.1
    # it only reorders: each column keeps its values
    for j in range(5):
        assert np.array_equal(np.sort(x[:, j]), np.sort(y[:, j]))


def test_a_non_positive_definite_correlation_is_rejected():
    bad = np.eye(5)
    bad[0, 1] = bad[1, 0] = 1.5
    with pytest.raises(SamplingError, match="positive definite"):
        iman_conover(np.random.default_rng(0).random((20, 5)), bad)


def test_sampling_is_reproducible_from_the_seed():
    a = correlated_samples(10, seed=11)
    assert a == correlated_samples(10, seed=11)
    assert a != correlated_samples(10, seed=12)


@pytest.mark.slow
def test_every_sample_is_a_buildable_robot_with_nothing_clipped():
    """Prestress is drawn conditional on the stiffness: every tendon rest length is at
    least 40 mm, and no sample is clipped (the audit found 18 % at 12 mm)."""
    from tensegrity_eval.campaigns.sampling import MIN_TENDON_REST_LENGTH
    from tensegrity_msgs_py.robot import robot_description

    lref = robot_description().tendon_reference_length
    samples = correlated_samples(200, seed=5)
    rest = [lref - s.values["initial_prestress"] / s.values["tendon_stiffness"] for s in samples]
    assert min(rest) >= MIN_TENDON_REST_LENGTH - 1e-12
    assert not any(s.clipped for s in samples)
    # the bound binds at low stiffness (else this test could not fail) ...
    assert min(rest) < MIN_TENDON_REST_LENGTH + 2e-3
    # ... and the prestress keeps its stratification: one sample per stratum of its
    # conditional marginal
    from tensegrity_eval.campaigns.sampling import default_marginals, max_prestress
    m = default_marginals()["initial_prestress"]
    u = []
    for s in samples:
        hi = min(m.high, max_prestress(s.values["tendon_stiffness"]))
        b = m.base
        u.append((b.cdf(s.values["initial_prestress"]) - b.cdf(m.low)) / (b.cdf(hi) - b.cdf(m.low)))
    assert sorted(np.floor(np.array(u) * 200 + 1e-9).astype(int)) == list(range(200))


def test_a_lognormal_marginal_has_the_requested_mean_and_std_and_stays_positive():
    from tensegrity_eval.campaigns.sampling import Marginal

    m = Marginal("equivalent_node_mass", 0.0345, 0.0138, 0.0, 1.0, "lognormal")
    x = m.ppf((np.arange(20000) + 0.5) / 20000)
    assert x.min() > 0.0
    assert x.mean() == pytest.approx(0.0345, rel=0.01) and x.std() == pytest.approx(0.0138, rel=0.02)


def test_percentiles_are_ordered_and_the_median_is_near_design():
    pv = percentile_values()
    for name in PARAMETER_NAMES:
        assert pv[name][10] < pv[name][50] < pv[name][90]
        assert pv[name][50] == pytest.approx(UNCERTAIN[name].value, rel=0.02)


def test_wilson_interval_matches_the_textbook_values():
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.7864, abs=1e-4) and hi == pytest.approx(0.9565, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_fisher_exact_test_detects_a_clear_difference():
    assert fisher_exact(45, 50, 10, 50) < 1e-6
    assert fisher_exact(5, 10, 5, 10) == pytest.approx(1.0)
