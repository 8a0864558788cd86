"""Actuation uncertainty as the hardware has it (issue 24, item 1): one factor shared by
all actuators (today's, the default) or each actuator its own, drawn with the same
marginal and a configurable correlation; stroke ends exact (clipped) or uncertain.

The twin's actuators do what their factors say on both engines; a shared campaign plans
exactly today's samples; the per-actuator draws have the shared factor's marginal and
the configured correlation; the design reaches the twin on every engine, is recorded in
every trial log, and a resume with another design is refused.
"""
from __future__ import annotations

import hashlib
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from conftest import run_robustness

from tensegrity_eval.campaigns.config import CampaignConfigError, CampaignError
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files
from tensegrity_eval.campaigns.sampling import ACTUATOR_FACTOR_NAMES, per_actuator_factors
from tensegrity_sim.registry import ENGINE_NAMES
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.twin import make_twin

#: Six different factors (A1..A6) for the twin tests.
FACTORS = (0.5, 1.5, 1.0, 0.8, 1.2, 0.3)
#: How close a settled actuator comes to its target [m]. PyBullet's prismatic joint
#: reaches it; MuJoCo's slide follows its reference ~0.02 mm behind, and its soft joint
#: limit stops ~0.15 mm short of a stroke end.
LENGTH_TOLERANCE = {"pybullet": 0.1e-3, "mujoco": 0.3e-3}


@pytest.fixture(params=ENGINE_NAMES)
def physics(request) -> str:
    return request.param


def _per_actuator(**kw) -> dict:
    return {"actuation": "per_actuator", **dict(zip(ACTUATOR_FACTOR_NAMES, FACTORS, strict=True)), **kw}


def _commanded(physics: str, targets: dict[str, float], duration: float, **values):
    """The twin's six actuator lengths [m] after ``targets`` and ``duration`` s, flat."""
    with make_twin(SimConfig(physics=physics, slope=0.0, **values)) as sim:
        assert sim.settle(10.0)
        sim.set_targets(targets)
        sim.run(duration)
        return sim.actuator_lengths()


# ---- the twin ------------------------------------------------------------------------------

def test_each_actuator_reaches_the_length_its_own_factor_says_on_each_engine(physics):
    # 220 mm commanded: 200 + f_i x 20 mm, inside the stroke for every factor
    L = _commanded(physics, {f"A{i}": 0.220 for i in range(1, 7)}, 4.0, **_per_actuator())
    expected = 0.200 + np.array(FACTORS) * 0.020
    assert np.max(np.abs(L - expected)) < LENGTH_TOLERANCE[physics], (L, expected)
    assert np.ptp(L) > 0.020  # 206 .. 230 mm: the factors differ, so do the lengths


@pytest.mark.parametrize("stroke_end, expected_mm", [("clipped", 256.0), ("uncertain", 270.0)])
def test_an_over_actuated_stroke_end_is_the_end_stop_when_clipped_and_moves_when_uncertain(
        physics, stroke_end, expected_mm):
    # A1 at factor 1.25 commanded to the 256 mm stroke end: 200 + 1.25 x 56 = 270 mm
    values = {**_per_actuator(stroke_end=stroke_end), "actuation_factor_a1": 1.25}
    L = _commanded(physics, {"A1": 0.256}, 7.0, **values)
    assert L[0] == pytest.approx(expected_mm * 1e-3, abs=LENGTH_TOLERANCE[physics])
    assert np.max(np.abs(L[1:] - L[1:].mean())) < 2e-3  # the others were not commanded


def test_an_under_actuated_stroke_end_falls_short_with_either_stroke_end_model():
    lengths = {}
    for end in ("clipped", "uncertain"):
        with make_twin(SimConfig(**_per_actuator(stroke_end=end))) as sim:
            lengths[end] = sim.set_targets({"A6": 0.156})[5]  # factor 0.3: 200 - 0.3 x 44
    assert lengths == {"clipped": pytest.approx(0.1868), "uncertain": pytest.approx(0.1868)}


def test_shared_actuation_gives_every_actuator_actuation_factor_whatever_the_per_actuator_fields():
    values = {**_per_actuator(), "actuation": "shared", "actuation_factor": 0.5}
    with make_twin(SimConfig(**values)) as sim:
        t = sim.set_targets({f"A{i}": 0.240 for i in range(1, 7)})
    assert t == pytest.approx(np.full(6, 0.220))


@pytest.mark.parametrize("values, match", [
    ({"actuation": "each"}, "actuation = 'each': use one of shared, per_actuator"),
    ({"actuation_factor_a3": 3.5}, r"actuation_factor_a3 = 3.5 is outside the valid range \[0, 3\]"),
    ({"actuation_factor_a1": -0.1}, "actuation_factor_a1 = -0.1 is outside"),
    ({"stroke_end": "soft"}, "stroke_end = 'soft': use one of clipped, uncertain"),
])
def test_the_twin_refuses_an_unknown_actuation_design_or_an_out_of_range_factor(values, match):
    with pytest.raises(SimConfigError, match=match):
        SimConfig().with_values(values)


# ---- the campaign's samples ------------------------------------------------------------------

def _plan_hash(overrides: dict) -> str:
    specs = plan(load_config("robustness", overrides=overrides))
    text = repr([(s.trial_id, sorted(s.parameters.items())) for s in specs])
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize("overrides, digest", [
    # the plans of the code before the option existed (commit c4c0600), value for value
    ({"gaits": [1, 4]}, "53c193024a8a75d7557eaef7a4e4d931eb07b94a71da5bffc3699f7bd7d07779"),
    ({"gaits": [1], "sampler": "random"},
     "301395471744bf2599b1b2c194f6c977392bcb59ffb3a7ceba024df7eb8378ee"),
    ({"gaits": [1, 4], "actuation": "shared", "stroke_end": "clipped"},
     "53c193024a8a75d7557eaef7a4e4d931eb07b94a71da5bffc3699f7bd7d07779"),
])
def test_shared_actuation_plans_exactly_todays_samples(overrides, digest):
    assert _plan_hash(overrides) == digest


def _factors(config) -> np.ndarray:
    return np.array([[s.parameters[n] for n in ACTUATOR_FACTOR_NAMES] for s in plan(config)])


def test_per_actuator_keeps_the_five_parameters_and_adds_six_factors_drawn_from_the_seed():
    shared = plan(load_config("robustness", overrides={"gaits": [1], "samples": 20}))
    cfg = load_config("robustness", overrides={"gaits": [1], "samples": 20,
                                                "actuation": "per_actuator"})
    per = plan(cfg)
    for a, b in zip(shared, per, strict=True):
        assert {k: b.parameters[k] for k in a.parameters} == a.parameters
        assert set(b.parameters) - set(a.parameters) == set(ACTUATOR_FACTOR_NAMES)
    assert np.array_equal(_factors(cfg), _factors(cfg))  # reproducible
    other = load_config("robustness", overrides={"gaits": [1], "samples": 20, "seed": 7,
                                                  "actuation": "per_actuator"})
    assert not np.allclose(_factors(other), _factors(cfg))  # another seed, other draws


def test_every_actuators_factor_has_the_shared_factors_marginal():
    cfg = load_config("robustness", overrides={"gaits": [1], "samples": 2000,
                                                "actuation": "per_actuator"})
    f = _factors(cfg)
    m = cfg.marginals["actuation_factor"]
    for i in range(6):
        # the Latin hypercube stratifies each actuator's draws: far closer than Monte Carlo
        assert stats.kstest(f[:, i], m.cdf).statistic < 0.005
    assert f.min() > 0.0 and f.max() <= 3.0


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_actuation_correlation_is_the_correlation_of_the_actuators_draws(rho):
    cfg = load_config("robustness", overrides={"gaits": [1], "samples": 2000,
                                                "actuation": "per_actuator",
                                                "actuation_correlation": rho})
    f = _factors(cfg)
    m = cfg.marginals["actuation_factor"]
    scores = stats.norm.ppf(m.cdf(f))  # the normal scores the correlation is defined on
    off = ~np.eye(6, dtype=bool)
    assert np.corrcoef(scores, rowvar=False)[off] == pytest.approx(np.full(30, rho), abs=0.06)
    rank = stats.spearmanr(f).statistic[off].mean()
    assert rank == pytest.approx(6 / math.pi * math.asin(rho / 2), abs=0.02)


def test_correlation_one_gives_every_actuator_the_shared_factor_bit_for_bit():
    cfg = load_config("robustness", overrides={"gaits": [1], "samples": 50,
                                                "actuation": "per_actuator",
                                                "actuation_correlation": 1.0})
    for s in plan(cfg):
        assert {s.parameters[n] for n in ACTUATOR_FACTOR_NAMES} == {s.parameters["actuation_factor"]}


def test_a_correlation_outside_0_1_is_refused_by_the_sampler():
    from tensegrity_eval.campaigns.sampling import SamplingError, default_marginals

    with pytest.raises(SamplingError, match=r"actuation correlation must be in \[0, 1\], got 1.2"):
        per_actuator_factors(np.array([0.5]), 1, default_marginals()["actuation_factor"], 1.2)


# ---- the campaign config ---------------------------------------------------------------------

@pytest.mark.parametrize("analysis, overrides, match", [
    ("robustness", {"actuation": "independent"},
     "'actuation'.*'independent': use one of shared, per_actuator"),
    ("robustness", {"actuation": "per_actuator", "actuation_correlation": 1.5},
     r"'actuation_correlation'.*1.5 is outside the valid range \[0, 1\]"),
    ("robustness", {"actuation": "per_actuator", "actuation_correlation": -0.2},
     r"'actuation_correlation'.*-0.2 is outside the valid range \[0, 1\]"),
    ("robustness", {"actuation_correlation": 0.5},
     "'actuation_correlation': 0.5 needs actuation per_actuator"),
    ("robustness", {"stroke_end": "free"}, "'stroke_end'.*use one of clipped, uncertain"),
    ("sensitivity", {"actuation": "per_actuator"},
     "per_actuator applies to the robustness analysis"),
    ("robustness", {"backend": "hw", "actuation": "per_actuator"},
     "the hardware backend has its own actuators"),
    ("robustness", {"backend": "hw", "stroke_end": "uncertain"},
     "'stroke_end'.*the hardware backend has its own actuators"),
])
def test_a_bad_actuation_design_in_the_config_is_refused_naming_the_field(analysis, overrides,
                                                                          match):
    with pytest.raises(CampaignConfigError, match=match):
        load_config(analysis, overrides=overrides)


def test_the_actuation_design_is_given_in_the_campaign_yaml(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("actuation: per_actuator\nactuation_correlation: 0.25\nstroke_end: uncertain\n")
    c = load_config("robustness", p)
    assert (c.actuation, c.actuation_correlation, c.stroke_end) == ("per_actuator", 0.25,
                                                                     "uncertain")


# ---- campaigns: the design reaches the twin, is logged, and a resume keeps to it -------------

OVERRIDES = {"samples": 3, "gaits": [4], "workers": 1}
PER_ACTUATOR = {"actuation": "per_actuator", "actuation_correlation": 0.3}


def _run(out: Path, engine: str = "local", **overrides) -> Path:
    return run_robustness(out, engine, {**OVERRIDES, **overrides})


def _travels(out: Path) -> dict[str, float]:
    return {o.record.trial_id: o.record.travel for o in load_outcomes(out / "trials")
            if o.record.counted}


@pytest.fixture(scope="module")
def local_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("actuation")
    return {"shared": _run(base / "shared"), "per_actuator": _run(base / "per", **PER_ACTUATOR)}


@pytest.mark.slow
def test_every_trial_log_records_the_actuation_design_and_each_actuators_factor(local_runs):
    designs = {"shared": ("shared", "1.0"), "per_actuator": ("per_actuator", "0.3")}
    for key, out in local_runs.items():
        files = trial_files(out / "trials")
        assert len(files) == 3
        for p in files:
            record, extra = read_trial_metadata(p)
            assert (extra["actuation"], extra["actuation_correlation"]) == designs[key]
            assert extra["stroke_end"] == "clipped"
            has = set(ACTUATOR_FACTOR_NAMES) <= set(record.parameters)
            assert has == (key == "per_actuator")


@pytest.mark.slow
def test_per_actuator_factors_change_the_trials_of_the_in_process_twin(local_runs):
    shared, per = (_travels(local_runs[k]) for k in ("shared", "per_actuator"))
    common = sorted(set(shared) & set(per))
    assert common  # some sample stands in both
    assert all(shared[t] != per[t] for t in common), (shared, per)


@pytest.mark.slow
@pytest.mark.parametrize("overrides, match", [
    ({}, r"was run with actuation per_actuator \(correlation 0.3\), stroke clipped, not "
         r"shared, stroke clipped: use another --out"),
    ({**PER_ACTUATOR, "actuation_correlation": 0.6},
     r"per_actuator \(correlation 0.3\), stroke clipped, not per_actuator \(correlation 0.6\)"),
    ({**PER_ACTUATOR, "stroke_end": "uncertain"},
     "stroke clipped, not per_actuator \\(correlation 0.3\\), stroke uncertain"),
])
def test_a_resume_with_another_actuation_design_is_refused(local_runs, tmp_path, overrides,
                                                           match):
    out = tmp_path / "resume"
    shutil.copytree(local_runs["per_actuator"], out)
    with pytest.raises(CampaignError, match=match):
        _run(out, **overrides)
    assert len(trial_files(out / "trials")) == 3  # nothing was lost


@pytest.mark.slow
def test_a_resume_with_the_same_design_runs_nothing_again(local_runs, tmp_path):
    out = tmp_path / "resume"
    shutil.copytree(local_runs["per_actuator"], out)
    before = {p.name: p.read_bytes() for p in trial_files(out / "trials")}
    _run(out, **PER_ACTUATOR)
    assert {p.name: p.read_bytes() for p in trial_files(out / "trials")} == before


@pytest.mark.ros
@pytest.mark.slow
def test_per_actuator_trials_through_the_graph_are_those_of_the_in_process_twin(local_runs,
                                                                                 tmp_path):
    graph = _run(tmp_path / "graph", "graph", **PER_ACTUATOR)
    assert (graph / "results.csv").read_bytes() == (
        local_runs["per_actuator"] / "results.csv").read_bytes()
    assert _travels(graph) == _travels(local_runs["per_actuator"])  # bit for bit
    assert _travels(graph) != _travels(local_runs["shared"])


@pytest.mark.slow
def test_the_report_names_a_per_actuator_design_and_the_factors_realised(local_runs):
    per = (local_runs["per_actuator"] / "report.md").read_text()
    assert "Actuation error: per_actuator (correlation 0.3), stroke ends clipped" in per
    assert "Per-actuator factors over 3 samples: mean " in per
    assert "Actuation error" not in (local_runs["shared"] / "report.md").read_text()
