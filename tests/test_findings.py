"""F1-F3 statistics, the study config and the sample-count rule."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from tensegrity_eval.analysis import findings as finding_tests
from tensegrity_eval.analysis.study_config import StudyConfigError, load_study_config
from tensegrity_eval.analysis.sensitivity import samples_needed

TYPES = ("TC-TO", "TO-TC")


def synthetic(rate, samples=40, seed=0, infeasible=()):
    """Study trials where gait (type, n, scale) succeeds on a sample with probability
    rate(type, n, scale), from one uniform per sample (common random numbers)."""
    u = np.random.default_rng(seed).random(samples)
    out, gid = [], 1
    for t in TYPES:
        start = "TC-6" if t == "TC-TO" else "TO-5"
        for n in (3, 4, 5):
            for s in (1.0, 0.8, 0.6):
                for j in range(samples):
                    if (t, j) in infeasible:
                        outcome = "infeasible"
                    else:
                        outcome = "success" if u[j] < rate(t, n, s) else "failure"
                    final = "X" if outcome == "success" else start
                    out.append(finding_tests.Trial(gid, t, n, s, j, outcome, start, "X", final))
                gid += 1
    return out


def pooled(rows, finding):
    return next(r for r in rows if r["finding"] == finding and r["stratum"] == "pooled")


def test_a_twin_that_shows_all_three_findings_reproduces_them():
    rate = lambda t, n, s: 0.1 * n * s + (0.2 if t == "TO-TC" else 0.0)  # noqa: E731
    rows = finding_tests.findings(synthetic(rate))
    for f in ("F1", "F2", "F3"):
        r = pooled(rows, f)
        assert r["verdict"] == "reproduced", r
        assert r["ci_low"] > 0 and r["p_value"] < 0.05
    # F3 effect: exactly 0.2 more successes per sample in expectation
    assert pooled(rows, "F3")["effect"] == pytest.approx(0.2, abs=0.08)


def test_a_trend_against_the_paper_is_called_opposite():
    rate = lambda t, n, s: 0.9 - 0.15 * n + 0.5  # noqa: E731  (falls with n)
    r = pooled(finding_tests.findings(synthetic(rate)), "F1")
    assert r["verdict"] == "opposite" and r["effect"] < 0


def test_no_difference_is_not_reproduced():
    rows = finding_tests.findings(synthetic(lambda t, n, s: 0.5))
    for f in ("F1", "F2", "F3"):
        r = pooled(rows, f)
        assert r["verdict"] == "not reproduced"
        assert r["effect"] == 0.0  # identical outcomes on every sample


def test_infeasible_samples_leave_every_contrast_they_touch():
    trials = synthetic(lambda t, n, s: 0.5, samples=30,
                       infeasible={("TO-TC", j) for j in range(10)})
    rows = finding_tests.findings(trials)
    assert pooled(rows, "F3")["samples"] == 20
    f1 = {r["stratum"]: r["samples"] for r in rows if r["finding"] == "F1"}
    assert f1["TC-TO scale 1"] == 30 and f1["TO-TC scale 1"] == 20


def test_findings_csv_has_the_columns_the_issue_names():
    text = finding_tests.findings_csv(finding_tests.findings(synthetic(lambda t, n, s: 0.1 * n)))
    head = text.splitlines()[0].split(",")
    for col in ("finding", "statement", "verdict", "effect", "ci_low", "ci_high", "p_value", "test",
                "engine", "library", "actuation"):
        assert col in head
    # pooled + strata of each finding, and F3 with feasibility as an outcome
    assert len(text.splitlines()) == 1 + 3 + 6 + 6 + 9 + 1
    design = finding_tests.findings_csv(finding_tests.findings(synthetic(lambda t, n, s: 0.1 * n)), library="v1-nested",
                            actuation="per_actuator rho 0").splitlines()[1].split(",")
    assert design[:3] == ["pybullet", "v1-nested", "per_actuator rho 0"]


def test_f3_with_feasibility_as_outcome_counts_a_robot_that_cannot_start_as_a_failure():
    # TO->TC succeeds wherever it can start; it cannot start on 10 of 30 samples
    rate = lambda t, n, s: 1.0 if t == "TO-TC" else 0.5  # noqa: E731
    trials = synthetic(rate, samples=30, infeasible={("TO-TC", j) for j in range(10)})
    rows = {r["stratum"]: r for r in finding_tests.findings(trials) if r["finding"] == "F3"}
    counted, as_outcome = rows["pooled"], rows["pooled, feasibility as outcome"]
    assert counted["samples"] == 20 and as_outcome["samples"] == 30
    tc_to = {j: t.success for t in trials if t.gait_id == 1 for j in [t.sample]}
    want = np.mean([(j >= 10) - tc_to[j] for j in range(30)])
    assert as_outcome["effect"] == pytest.approx(want)
    assert counted["effect"] == pytest.approx(np.mean([1 - tc_to[j] for j in range(10, 30)]))


def test_f3_on_given_samples_uses_only_those():
    rate = lambda t, n, s: 0.2 + 0.2 * (t == "TO-TC")  # noqa: E731
    trials = synthetic(rate, samples=30)
    r = finding_tests.f3_on_samples(trials, range(5, 17), "a subset")
    assert r["stratum"] == "pooled, a subset" and r["samples"] == 12
    assert finding_tests.counted_samples(synthetic(rate, 30, infeasible={("TO-TC", 3)})) == set(range(30)) - {3}


def test_an_inert_added_actuator_has_no_discordant_sample():
    rate = lambda t, n, s: 0.3 if n < 5 else 0.6  # noqa: E731  (n = 4 is n = 3 plus nothing)
    rows = finding_tests.f1_discordance(synthetic(rate, samples=40))
    same = [r for r in rows if r["n"] == 3]
    assert all(r["only_more"] == r["only_fewer"] == 0 and r["p_mcnemar"] == 1.0 for r in same)
    more = [r for r in rows if r["n"] == 4]
    # common uniforms: every sample 4 rolls, 5 rolls too; 5 adds those with u in [0.3, 0.6)
    assert all(r["only_fewer"] == 0 and r["only_more"] > 0 for r in more)
    assert all(r["successes_n_plus"] - r["successes_n"] == r["only_more"] for r in more)
    assert "| all | | | | | " in finding_tests.discordance_markdown(rows)


def test_failure_modes_separate_staying_from_rolling_elsewhere():
    ts = [finding_tests.Trial(1, "TC-TO", 3, 1.0, 0, "success", "TC-6", "TO-11", "TO-11"),
          finding_tests.Trial(1, "TC-TO", 3, 1.0, 1, "failure", "TC-6", "TO-11", "TC-6"),
          finding_tests.Trial(1, "TC-TO", 3, 1.0, 2, "failure", "TC-6", "TO-11", "TO-4"),
          finding_tests.Trial(1, "TC-TO", 3, 1.0, 3, "infeasible", "TC-6", "TO-11", "none")]
    m = finding_tests.failure_modes(ts)[0]
    assert (m["success"], m["stayed"], m["other face"], m["infeasible"]) == (1, 1, 1, 1)


def test_a_rate_near_one_half_needs_about_a_hundred_samples_for_ten_points():
    assert 90 <= samples_needed(0.5, 0.10) <= 97
    assert samples_needed(0.95, 0.10) < samples_needed(0.5, 0.10)


def test_the_packaged_study_yaml_is_the_default():
    from pathlib import Path

    import tensegrity_eval

    path = Path(tensegrity_eval.__file__).parent.parent / "config" / "study.yaml"
    a, b = load_study_config(path), load_study_config(None)
    assert (a.gait_ids, a.samples, a.std_factors, a.sobol_n, a.sobol_gaits) == \
        (b.gait_ids, b.samples, b.std_factors, b.sobol_n, b.sobol_gaits)
    # one base gait per (type, n) the library has (no 5-actuator TO->TC: docs/gaits.md)
    assert len(a.base_gaits()) == len(a.library.provenance["base_gaits"]) == 5
    assert len(a.sobol_gaits) == 2


@pytest.mark.parametrize("executor,says,never,run", [
    ("graph", "end the same way through the ROS graph", "local executor", "graph"),
    ("local", "end the same way in the campaign's run on the local executor", "ROS graph against",
     "campaign"),
])
def test_the_cross_check_names_where_the_campaign_ran(executor, says, never, run):
    from types import SimpleNamespace

    from tensegrity_eval.analysis.study_report import graph_vs_inprocess
    from tensegrity_eval.campaigns.loading import load_config

    cfg = load_study_config(None, {"executor": executor})
    trials = [SimpleNamespace(gait_id=1, sample=j, outcome=o)
              for j, o in enumerate(("success", "failure"))]
    per_sample = {(0.4, 1): ["success", "success"]}
    text = graph_vs_inprocess(trials, per_sample, load_config("robustness").marginals, cfg)
    assert f"1 of 2 base-gait trials {says}" in text and never not in text
    assert f"gait 1 sample 1: {run} failure, in-process success" in text


def test_a_study_config_file_is_named_in_the_provenance(tmp_path):
    p = tmp_path / "study.yaml"
    p.write_text("sobol: {n: 128}\n")
    assert load_study_config(p).source == str(p) and load_study_config(None).source is None


@pytest.mark.parametrize("text,field", [
    ("gaits: [1, 99]\n", "gaits"),
    ("magnitude: {std_factors: [0.1, 0.0]}\n", "magnitude.std_factors"),
    ("magnitude: {std_factors: [-0.2]}\n", "magnitude.std_factors"),
    ("sobol: {n: 8, n_start: 8}\n", "sobol.n"),
    ("sobol: {n: 100}\n", "sobol.n"),
    ("sobol: {gaits: [77]}\n", "sobol.gaits"),
    ("sampels: 3\n", "sampels"),
])
def test_a_bad_study_config_fails_naming_the_field(tmp_path, text, field):
    p = tmp_path / "study.yaml"
    p.write_text(text)
    with pytest.raises(StudyConfigError, match=f"field '{field}'"):
        load_study_config(p)


@pytest.mark.slow
def test_the_study_command_refuses_a_bad_config_before_any_trial(tmp_path):
    p = tmp_path / "study.yaml"
    p.write_text("sobol: {n: 48}\n")
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "study", "--config", str(p),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert "sobol.n" in r.stderr and "power of 2" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_sobol_indices_find_the_parameter_that_decides_success():
    """SALib plumbing on a model whose answer is known: success iff the actuation factor
    exceeds 0.8 and travel grows with the slope -- the factor carries the success
    variance, the slope the travel variance."""
    from tensegrity_eval.analysis.sensitivity import sobol_indices

    cfg = load_study_config(None)
    cfg = type(cfg)(**{**cfg.__dict__, "sobol_n": 256, "sobol_n_start": 128})

    def model(params):
        return [(float(p["actuation_factor"] > 0.8), 0.05 + p["slope"], "success"
                 if p["actuation_factor"] > 0.8 else "failure") for p in params]

    r = sobol_indices(cfg, None, cfg.library.get(1), say=lambda m: None, model=model)
    names = list(__import__("tensegrity_msgs_py.parameters", fromlist=["UNCERTAIN"]).UNCERTAIN)
    s, t = r["indices"]["success"], r["indices"]["travel"]
    k, sl = names.index("actuation_factor"), names.index("slope")
    assert s["ST"][k] > 0.8 and max(v for i, v in enumerate(s["ST"]) if i != k) < 0.1
    assert t["S1"][sl] > 0.8
    assert r["trials"] == r["N"] * (len(names) + 2)
    assert r["N"] in (128, 256)


def test_a_study_set_without_an_actuator_count_tests_what_it_has():
    """No 5-actuator TO->TC gait (the necessity rule can leave one out): F1 for TO->TC is
    the 3-vs-4 trend, F2 and F3 skip the missing cells."""
    rate = lambda t, n, s: 0.1 * n * s  # noqa: E731
    trials = [t for t in synthetic(rate) if not (t.gait_type == "TO-TC" and t.n == 5)]
    rows = finding_tests.findings(trials)
    strata = {(r["finding"], r["stratum"]) for r in rows}
    assert ("F1", "TO-TC scale 1") in strata and ("F2", "TO-TC n=5") not in strata
    assert ("F3", "n=5 scale 1") not in strata and ("F3", "n=4 scale 1") in strata
    full = {r["stratum"]: r for r in finding_tests.findings(synthetic(rate)) if r["finding"] == "F1"}
    part = {r["stratum"]: r for r in rows if r["finding"] == "F1"}
    assert part["TC-TO scale 1"]["effect"] == full["TC-TO scale 1"]["effect"]
    assert all(math.isfinite(r["p_value"]) for r in rows)


@pytest.mark.parametrize("a, b, joint", [
    ("reproduced", "reproduced", "reproduced"), ("opposite", "opposite", "opposite"),
    ("not reproduced", "not reproduced", "not reproduced"),
    ("opposite", "not reproduced",
     "engine-dependent (pybullet: opposite, mujoco: not reproduced)")])
def test_two_engines_agreeing_on_a_verdict_give_it_jointly(a, b, joint):
    from tensegrity_eval.analysis.crossengine import joint_verdict

    assert joint_verdict(a, b, "pybullet", "mujoco") == joint
