"""Model-form factors a campaign samples like a parameter (issue 24, item 4): friction,
rolling resistance (the spinning resistance tied to it), contact stiffness and the mass
model, drawn per sample from a stream of their own, sent to the twin with every trial,
recorded in every trial log, refused by the hardware backend; a campaign that draws
none plans today's trials value for value.
"""
from __future__ import annotations

import hashlib
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tensegrity_eval.campaigns.config import MODEL_FORM_DEFAULTS, CampaignConfigError, CampaignError
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.plans import trial_values
from tensegrity_eval.campaigns.sampling import MODEL_FORM_FACTORS, PARAMETER_NAMES
from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files
from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_sim.config import SimConfig
from tensegrity_sim.twin import make_twin

ALL = {name: "default" for name in MODEL_FORM_FACTORS}


def _plan_hash(overrides: dict) -> str:
    specs = plan(load_config("robustness", overrides=overrides))
    text = repr([(s.trial_id, sorted(s.parameters.items())) for s in specs])
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize("overrides", [{"gaits": [1, 4]}, {"gaits": [1, 4], "model_form": {}}])
def test_a_campaign_without_model_form_factors_plans_todays_samples(overrides):
    # the plan of the code before the option existed (tests/test_actuation.py, c4c0600)
    assert _plan_hash(overrides) == "53c193024a8a75d7557eaef7a4e4d931eb07b94a71da5bffc3699f7bd7d07779"
    assert all(not s.model_form for s in plan(load_config("robustness", overrides=overrides)))


def test_model_form_draws_add_to_the_five_parameters_and_leave_them_as_they_were():
    base = plan(load_config("robustness", overrides={"gaits": [1], "samples": 40}))
    mf = plan(load_config("robustness", overrides={"gaits": [1], "samples": 40,
                                                   "model_form": ALL}))
    for b, m in zip(base, mf, strict=True):
        assert {k: m.parameters[k] for k in PARAMETER_NAMES} == b.parameters
        assert set(m.parameters) == set(PARAMETER_NAMES) | {
            "friction", "rolling_friction", "spinning_friction", "contact_stiffness"}
        # the spinning resistance is tied to the rolling resistance: one contact patch
        assert m.parameters["spinning_friction"] == m.parameters["rolling_friction"]
        assert m.model_form["mass_model"] in ("lumped", "distributed")
        assert {k: v for k, v in m.model_form.items() if k != "mass_model"} == {
            k: m.parameters[k] for k in ("friction", "rolling_friction", "spinning_friction",
                                         "contact_stiffness")}


def test_each_factor_fills_its_range_as_a_latin_hypercube_stratum_by_stratum():
    n = 40
    specs = plan(load_config("robustness", overrides={"gaits": [1], "samples": n,
                                                      "model_form": ALL}))
    f = np.array([s.parameters["friction"] for s in specs])
    r = np.array([s.parameters["rolling_friction"] for s in specs])
    k = np.array([s.parameters["contact_stiffness"] for s in specs])
    # one draw in each of the n equal strata of the unit coordinate
    for u in ((f - 0.5) / 0.5, np.log(r / 0.2e-3) / np.log(3e-3 / 0.2e-3),
              np.log(k / 1e3) / np.log(4e5 / 1e3)):
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))
    levels = [s.model_form["mass_model"] for s in specs]
    assert levels.count("lumped") == levels.count("distributed") == n // 2
    # independent of each other and of the five parameters' stream
    assert abs(np.corrcoef(f, np.log(r))[0, 1]) < 0.4


def test_a_configured_marginal_and_levels_are_drawn_from():
    specs = plan(load_config("robustness", overrides={
        "gaits": [1], "samples": 8, "model_form": {
            "friction": {"distribution": "uniform", "low": 0.3, "high": 0.4},
            "mass_model": {"levels": ["distributed"]}}}))
    assert all(0.3 <= s.parameters["friction"] <= 0.4 for s in specs)
    assert {s.model_form["mass_model"] for s in specs} == {"distributed"}
    assert "rolling_friction" not in specs[0].parameters


def test_every_trial_sends_the_twin_its_draws_and_the_twins_defaults_for_the_rest():
    cfg = load_config("robustness", overrides={"gaits": [1], "samples": 2,
                                               "model_form": {"friction": "default",
                                                              "mass_model": "default"}})
    spec = plan(cfg)[0]
    values = trial_values(spec, cfg)
    assert values["friction"] == spec.parameters["friction"]
    assert values["mass_model"] == spec.model_form["mass_model"]
    assert values["rolling_friction"] == SimConfig().rolling_friction
    assert values["contact_stiffness"] == 0.0
    with make_twin(SimConfig(rolling_friction=0.002)) as ph:  # a twin with another setting
        TwinBackend(ph).configure(values)
        got = ph.config
        assert (got.friction, got.mass_model, got.rolling_friction) == (
            spec.parameters["friction"], spec.model_form["mass_model"], 0.001)
    # a campaign without factors still resets them on the twin (no draw is kept)
    plain = load_config("robustness", overrides={"gaits": [1], "samples": 2})
    assert {k: trial_values(plan(plain)[0], plain)[k] for k in MODEL_FORM_DEFAULTS} == \
        MODEL_FORM_DEFAULTS


@pytest.mark.parametrize("overrides, match", [
    ({"backend": "hw", "model_form": {"friction": "default"}},
     "'model_form': the hardware backend is the robot"),
    ({"model_form": {"gravity": "default"}}, "unknown factor 'gravity'"),
    ({"model_form": ["friction"]}, "model_form"),
    ({"model_form": {"friction": {"low": 0.5, "high": 6.0}}}, "model_form.friction"),
    ({"model_form": {"friction": {"low": 0.9, "high": 0.5}}}, "model_form.friction.*low < high"),
    ({"model_form": {"friction": {"distribution": "normal"}}},
     "model_form.friction.distribution"),
    ({"model_form": {"mass_model": {"levels": ["lumped", "spread"]}}}, "model_form.mass_model"),
    ({"model_form": {"contact_stiffness": {"low": 10.0, "high": 1e4}}},
     "model_form.contact_stiffness.*at least 100"),
    ({"physics": "mujoco", "model_form": {"contact_stiffness": "default"}},
     "model_form.contact_stiffness.*not implemented on the mujoco engine"),
    ({"model_form": {"engine": "default"}}, "'model_form': a campaign runs on one engine"),
])
def test_a_bad_model_form_design_is_refused_naming_the_field(overrides, match):
    with pytest.raises(CampaignConfigError, match=match):
        load_config("robustness", overrides=overrides)


def test_the_sensitivity_analysis_refuses_model_form_factors():
    with pytest.raises(CampaignConfigError, match="sensitivity analysis does not draw"):
        load_config("sensitivity", overrides={"model_form": {"friction": "default"}})


def test_mujoco_takes_every_factor_but_a_soft_contact_stiffness():
    cfg = load_config("robustness", overrides={"physics": "mujoco", "model_form": {
        "mass_model": "default", "friction": "default", "rolling_friction": "default",
        "contact_stiffness": {"levels": [0.0]}}})
    assert list(cfg.model_form) == ["friction", "rolling_friction", "contact_stiffness",
                                    "mass_model"]


# ---- a campaign: the draws reach the twin and are logged; a resume keeps to them -------------

OVERRIDES = {"samples": 3, "gaits": [4], "workers": 1}
FORMS = {"friction": "default", "rolling_friction": "default", "mass_model": "default"}


def _run(out: Path, **overrides) -> Path:
    from tensegrity_eval.runtime.executors import run_executor

    run_executor(load_config("robustness", overrides={**OVERRIDES, **overrides}), out, "local",
               progress=False)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("model_form")
    return {"plain": _run(base / "plain"), "forms": _run(base / "forms", model_form=FORMS)}


@pytest.mark.slow
def test_every_trial_log_records_its_model_form_draws_like_a_parameter(runs):
    cfg = load_config("robustness", overrides={**OVERRIDES, "model_form": FORMS})
    specs = {s.trial_id: s for s in plan(cfg)}
    files = trial_files(runs["forms"] / "trials")
    assert len(files) == 3
    for p in files:
        record, extra = read_trial_metadata(p)
        spec = specs[record.trial_id]
        assert record.parameters == spec.parameters  # friction, rolling, spinning: param.*
        assert extra["model_form.mass_model"] == spec.model_form["mass_model"]
        assert float(extra["model_form.friction"]) == spec.parameters["friction"]
        assert extra["model_form"] == cfg.model_form_design()
        assert "friction uniform(0.5, 1" in extra["model_form"]
    report = (runs["forms"] / "report.md").read_text()
    assert f"Model-form factors drawn per sample: {cfg.model_form_design()}." in report
    assert "Model-form factors" not in (runs["plain"] / "report.md").read_text()
    for p in trial_files(runs["plain"] / "trials"):
        record, extra = read_trial_metadata(p)
        assert set(record.parameters) == set(PARAMETER_NAMES) and "model_form" not in extra


@pytest.mark.slow
def test_model_form_draws_change_the_trials_of_the_twin(runs):
    def travels(out):
        return {o.record.trial_id: o.record.travel for o in load_outcomes(out / "trials")
                if o.record.counted and math.isfinite(o.record.travel)}
    plain, forms = travels(runs["plain"]), travels(runs["forms"])
    common = sorted(set(plain) & set(forms))
    assert common
    assert all(plain[t] != forms[t] for t in common), (plain, forms)


@pytest.mark.slow
def test_a_resume_with_another_model_form_design_is_refused(runs, tmp_path):
    forms, plain = tmp_path / "forms", tmp_path / "plain"
    shutil.copytree(runs["forms"], forms)
    shutil.copytree(runs["plain"], plain)
    with pytest.raises(CampaignError, match="was run with model-form factors 'friction uniform"
                       ".*, not 'friction uniform\\(0.5, 1 1\\)': use another --out"):
        _run(forms, model_form={"friction": "default"})
    with pytest.raises(CampaignError, match="was run with model-form factors 'none', not "
                       "'friction uniform"):
        _run(plain, model_form=FORMS)
    for out in (forms, plain):
        assert len(trial_files(out / "trials")) == 3  # nothing was lost


# ---- the model-form sensitivity analysis (analysis/study.py) ---------------------------------

@pytest.fixture(scope="module")
def tiny_tornado():
    from tensegrity_eval.analysis.sensitivity import model_form_tornado
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool
    from tensegrity_eval.trial.probe import uncertainty_samples
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)
    samples = uncertainty_samples(20221, 2)
    with Pool(1, executor=gait_executor_settings()) as pool:
        return samples, model_form_tornado(pool, gait, samples, ["friction", "mass_model"],
                                           ["slope"])


@pytest.mark.slow
def test_the_model_form_tornado_runs_each_input_at_both_ends_on_every_sample(tiny_tornado):
    from tensegrity_eval.campaigns.sampling import default_marginals, percentile_values

    from tensegrity_eval.analysis.sensitivity import model_form_trials

    samples, t = tiny_tornado
    assert t["samples"] == 2 and t["trials"] == 2 * (1 + 3 * 2)
    assert model_form_trials(2, ["friction", "mass_model"], ["slope"]) == t["trials"]
    rows = {r["name"]: r for r in t["rows"]}
    assert (rows["friction"]["low"], rows["friction"]["high"]) == (0.5, 1.0)
    assert (rows["mass_model"]["low"], rows["mass_model"]["high"]) == ("lumped", "distributed")
    pv = percentile_values(default_marginals(), [10, 90])["slope"]
    assert (rows["slope"]["low"], rows["slope"]["high"]) == (pv[10], pv[90])
    assert [r["swing"] for r in t["rows"]] == sorted((r["swing"] for r in t["rows"]), reverse=True)
    for r in t["rows"]:
        assert r["swing"] == abs(r["rate_high"] - r["rate_low"])
        assert r["rate_low"] == sum(o == "success" for o in r["outcomes_low"]) / 2


@pytest.mark.slow
def test_the_model_form_tornados_levels_reach_the_twin(tiny_tornado):
    _, t = tiny_tornado
    rows = {r["name"]: r for r in t["rows"]}
    base = t["baseline"]
    standing = [k for k, o in enumerate(base["outcomes"]) if o != "infeasible"]
    assert standing  # a sample stands on the start face
    # the lumped mass model is the twin's own: its end is the baseline bit for bit
    assert rows["mass_model"]["travel_low"] == base["travel"]
    assert rows["mass_model"]["outcomes_low"] == base["outcomes"]
    # the distributed strut, friction 0.5 and 1.0 move the robot otherwise
    for name, end in (("mass_model", "high"), ("friction", "low"), ("friction", "high")):
        assert all(rows[name][f"travel_{end}"][k] != base["travel"][k] for k in standing), name


def test_the_model_form_sobol_indices_find_the_inputs_a_known_model_depends_on():
    from dataclasses import replace

    from tensegrity_eval.analysis.study_config import load_study_config
    from tensegrity_eval.analysis.study_report import model_form_markdown
    from tensegrity_eval.analysis.sensitivity import model_form_sobol
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)
    seen: list[dict] = []

    def model(params):  # success on high friction, travel from the rolling resistance
        seen.extend(params)
        return [(float(p["friction"] > 0.75), 1e3 * p["rolling_friction"], "success")
                for p in params]
    cfg = replace(load_study_config(), sobol_n=128, sobol_n_start=128)
    r = model_form_sobol(cfg, None, gait, say=lambda s: None, model=model)
    names = r["names"]
    assert names == [*PARAMETER_NAMES, *MODEL_FORM_FACTORS]
    assert r["trials"] == 128 * (len(names) + 2)
    st = dict(zip(names, r["indices"]["success"]["ST"], strict=True))
    assert st["friction"] > 0.9
    assert all(abs(v) < 0.1 for n, v in st.items() if n != "friction")
    st_travel = dict(zip(names, r["indices"]["travel"]["ST"], strict=True))
    assert st_travel["rolling_friction"] > 0.9
    # the draws are the factors' marginals, the spinning resistance tied, levels as levels
    assert all(0.5 <= p["friction"] <= 1.0 and p["spinning_friction"] == p["rolling_friction"]
               and p["mass_model"] in ("lumped", "distributed")
               and 1e3 <= p["contact_stiffness"] <= 4e5 for p in seen)
    tornado = {"gait_id": 4, "type": "TC-TO", "samples": 1, "trials": 3,
               "baseline": {"rate": 1.0}, "rows": [
                   {"name": "friction", "kind": "model_form", "low": 0.5, "high": 1.0,
                    "rate_low": 0.0, "rate_high": 1.0, "swing": 1.0}]}
    md = model_form_markdown(tornado, r)
    assert "| friction | model-form | 0.5 | 1 | 0.00 | 1.00 | 1.00 | " in md
    assert f"{st['friction']:.2f} +- " in md


def test_an_engine_drawn_by_the_sobol_design_takes_the_contact_stiffness_on_pybullet_only():
    from tensegrity_eval.analysis.sensitivity import model_form_inputs

    names, to_params = model_form_inputs(["contact_stiffness", "engine"])
    assert names == [*PARAMETER_NAMES, "contact_stiffness", "engine"]
    X = np.random.default_rng(7).random((64, len(names)))
    params = to_params(X)
    engines = [p["physics"] for p in params]
    assert engines == ["pybullet" if x < 0.5 else "mujoco" for x in X[:, -1]]
    assert {"pybullet", "mujoco"} == set(engines)
    for p, x in zip(params, X[:, -2], strict=True):
        if p["physics"] == "pybullet":
            assert p["contact_stiffness"] == MODEL_FORM_FACTORS["contact_stiffness"].ppf(x)
        else:  # MuJoCo's own soft contact: the PyBullet option is not sent
            assert "contact_stiffness" not in p


@pytest.mark.slow
def test_the_engine_factor_runs_each_trial_on_the_engine_it_names():
    from tensegrity_eval.analysis.sensitivity import model_form_tornado
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool
    from tensegrity_eval.trial.probe import probe_trial, uncertainty_samples
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)
    samples = uncertainty_samples(20221, 2)
    with Pool(1, executor=gait_executor_settings()) as pool:  # the pool's engine: pybullet
        t = model_form_tornado(pool, gait, samples, ["engine"], [])
    with Pool(1, physics="mujoco", executor=gait_executor_settings()) as pool:
        on_mujoco = pool.map(probe_trial, [(gait.delta, gait.start_face, gait.expected_face,
                                            dict(s)) for s in samples])
    (row,) = t["rows"]
    assert (row["low"], row["high"]) == ("pybullet", "mujoco")
    # the low end is the pool's own engine, the high end MuJoCo's twin, bit for bit
    assert row["travel_low"] == t["baseline"]["travel"]
    assert row["travel_high"] == [math.hypot(p.dx, p.dy) if math.isfinite(p.dx) else 0.0
                                  for p in on_mujoco]
    assert row["outcomes_high"] == [p.outcome for p in on_mujoco]
    assert row["travel_high"] != row["travel_low"]


def test_the_group_indices_say_whether_the_robot_the_model_or_the_engine_decides():
    from dataclasses import replace

    from tensegrity_eval.analysis.sensitivity import (GROUP_ENGINE, GROUP_MODEL, GROUP_ROBOT,
                                                      model_form_group_sobol)
    from tensegrity_eval.analysis.study_report import group_markdown
    from tensegrity_eval.analysis.study_config import load_study_config
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)

    def model(params):  # success on one engine; travel from the stiffness
        return [(float(p["physics"] == "mujoco"), p["tendon_stiffness"] / 100.0, "success")
                for p in params]
    cfg = replace(load_study_config(), sobol_n=128, sobol_n_start=128)
    r = model_form_group_sobol(cfg, None, gait, ["friction", "mass_model", "engine"],
                               say=lambda s: None, model=model)
    assert r["names"] == [GROUP_ROBOT, GROUP_MODEL, GROUP_ENGINE]
    assert r["trials"] == 128 * (3 + 2)  # the grouped design: N x (groups + 2)
    st = dict(zip(r["names"], r["indices"]["success"]["ST"], strict=True))
    assert st[GROUP_ENGINE] > 0.9 and abs(st[GROUP_ROBOT]) < 0.1 and abs(st[GROUP_MODEL]) < 0.1
    st_travel = dict(zip(r["names"], r["indices"]["travel"]["ST"], strict=True))
    assert st_travel[GROUP_ROBOT] > 0.9 and abs(st_travel[GROUP_ENGINE]) < 0.1
    md = group_markdown(r)
    assert f"| {GROUP_ENGINE} | " in md and f"{st[GROUP_ENGINE]:.2f} +- " in md


def test_the_model_form_command_counts_the_trials_its_sobol_designs_run():
    from dataclasses import replace

    from tensegrity_eval.analysis.study_config import load_study_config
    from tensegrity_eval.analysis.sensitivity import (model_form_group_sobol, model_form_sobol,
                                                      model_form_trials)
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)
    cfg = replace(load_study_config(), sobol_n=16, sobol_n_start=16)

    def model(params):
        return [(float(p["friction"] > 0.75), p["tendon_stiffness"], "success") for p in params]
    for factors in (["friction"], ["friction", "engine"], None):
        sob = model_form_sobol(cfg, None, gait, factors, say=lambda s: None, model=model)
        grp = model_form_group_sobol(cfg, None, gait, factors, say=lambda s: None, model=model)
        tornado = model_form_trials(1, factors)
        assert model_form_trials(1, factors, sobol=16) - tornado == sob["trials"]
        assert model_form_trials(1, factors, groups=16) - tornado == grp["trials"]


def test_the_model_form_command_refuses_bad_arguments_before_any_trial(tmp_path, capsys):
    from tensegrity_eval.cli import main

    for argv, msg in ((["--factors", "gravity"], "--factors"), (["--sobol", "20"], "--sobol"),
                      (["--groups", "8"], "--groups 8"),
                      (["--gait", "999"], "--gait 999")):
        args = ["model-form", "--gait", "4", "--out", str(tmp_path / "o"), *argv]
        assert main(args) == 2
        assert msg in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.ros
@pytest.mark.slow
def test_model_form_trials_through_the_graph_are_those_of_the_in_process_twin(runs, tmp_path):
    from tensegrity_eval.runtime.graph import run_campaign

    graph = tmp_path / "graph"
    run_campaign(load_config("robustness", overrides={**OVERRIDES, "model_form": FORMS}), graph,
                 progress=False)
    assert (graph / "results.csv").read_bytes() == (runs["forms"] / "results.csv").read_bytes()
    def travels(out):  # repr: bit for bit, an infeasible sample's NaN included
        return {o.record.trial_id: (o.record.outcome, repr(o.record.travel))
                for o in load_outcomes(out / "trials")}
    assert travels(graph) == travels(runs["forms"])


# ---- a factor's marginal from a campaign config (model-form --config) ---------------------------

NARROW = {"rolling_friction": {"distribution": "loguniform", "low": 0.0005, "high": 0.003}}


def test_a_configured_marginal_is_the_one_the_sobol_design_draws():
    from tensegrity_eval.analysis.sensitivity import model_form_inputs

    forms = load_config("robustness", overrides={"model_form": NARROW}).model_form
    names, to_params = model_form_inputs(["friction", "rolling_friction"], forms)
    X = np.random.default_rng(3).random((256, len(names)))
    params = to_params(X)
    rf = [p["rolling_friction"] for p in params]
    assert min(rf) >= 0.0005 and max(rf) <= 0.003 and min(rf) < 0.0006 and max(rf) > 0.0029
    assert rf == [forms["rolling_friction"].ppf(x) for x in X[:, -1]]
    assert [p["friction"] for p in params] == [MODEL_FORM_FACTORS["friction"].ppf(x)
                                               for x in X[:, -2]]  # unnamed: its default


def test_a_marginal_for_a_factor_the_analysis_does_not_sample_is_refused():
    from tensegrity_eval.analysis.study_config import StudyConfigError
    from tensegrity_eval.analysis.sensitivity import model_form_inputs

    forms = load_config("robustness", overrides={"model_form": NARROW}).model_form
    with pytest.raises(StudyConfigError, match="rolling_friction, which the analysis does "
                                               "not sample"):
        model_form_inputs(["friction"], forms)


@pytest.mark.slow
def test_the_tornado_runs_a_configured_factor_at_its_configured_ends_on_the_twin():
    from tensegrity_eval.analysis.sensitivity import model_form_tornado
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool
    from tensegrity_eval.trial.probe import probe_trial, uncertainty_samples
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    gait = next(g for g in GaitLibrary.load(default_library_path()).gaits if g.gait_id == 4)
    (sample,) = uncertainty_samples(20221, 1)
    forms = load_config("robustness", overrides={"model_form": NARROW}).model_form
    task = (gait.delta, gait.start_face, gait.expected_face)
    with Pool(1, executor=gait_executor_settings()) as pool:
        t = model_form_tornado(pool, gait, [sample], ["rolling_friction"], [], forms)
        at = {v: pool.map(probe_trial, [(*task, {**sample, "rolling_friction": v,
                                                  "spinning_friction": v})])[0]
              for v in (0.0002, 0.0005, 0.003)}
    (row,) = t["rows"]
    assert (row["low"], row["high"]) == (0.0005, 0.003)
    travel = {v: math.hypot(p.dx, p.dy) for v, p in at.items()}
    assert row["travel_low"] == [travel[0.0005]] and row["travel_high"] == [travel[0.003]]
    assert travel[0.0005] != travel[0.0002]  # not the default marginal's low end


def test_the_model_form_command_refuses_a_config_for_factors_it_does_not_sample(tmp_path,
                                                                                capsys):
    from tensegrity_eval.cli import main

    cfg = tmp_path / "c.yaml"
    cfg.write_text("model_form: {rolling_friction: {distribution: loguniform, low: 0.0005, "
                   "high: 0.003}}\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("model_form: {rolling_friction: {low: -1}}\n")
    for argv, msg in (([str(cfg), "--factors", "friction"], "which the analysis does not "
                                                            "sample"),
                      ([str(bad)], "model_form.rolling_friction")):
        assert main(["model-form", "--gait", "4", "--out", str(tmp_path / "o"),
                     "--config", *argv]) == 2
        assert msg in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
