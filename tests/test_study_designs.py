"""The study under several actuation designs and gait libraries (issue 24 items 3, 5)."""
from __future__ import annotations

import csv
import io
import subprocess
import sys

import pytest

from tensegrity_eval.analysis.study_config import StudyConfigError, campaign_dir, load_study_config
from tensegrity_eval.trial.gait import LIBRARIES, GaitError, GaitLibrary, library_path


def test_a_study_runs_under_each_actuation_design_its_config_names():
    cfg = load_study_config(None, {"actuation": ["shared", "per_actuator"],
                                   "actuation_correlation": 0.3})
    assert cfg.designs == ("shared", "per_actuator")
    assert [cfg.design_label(d) for d in cfg.designs] == ["shared", "per_actuator rho 0.3"]
    # the primary design keeps the one-design folders; another design adds its name
    assert campaign_dir(cfg, "pybullet", "shared") == "robustness"
    assert campaign_dir(cfg, "pybullet", "per_actuator") == "robustness-per_actuator"
    assert load_study_config(None, {}).designs == ("shared",)


@pytest.mark.parametrize("field, value", [("actuation", "independent"),
                                          ("actuation", ["shared", "shared"]),
                                          ("actuation", []),
                                          ("actuation_correlation", 1.5)])
def test_a_study_with_an_unknown_design_fails_naming_the_field(field, value):
    with pytest.raises(StudyConfigError, match=f"study config field '{field}'"):
        load_study_config(None, {field: value})


def test_the_old_library_is_a_named_loadable_variant():
    old = GaitLibrary.load("v1-nested")
    # searched before the necessity rule: its base gaits record no necessity check
    assert not any("necessity" in m for m in old.provenance["base_gaits"])
    # its 4-actuator TC->TO gait is its 3-actuator one plus A3 at +56 mm (what issue 24 found)
    g1, g4 = old.get(1), old.get(4)
    assert [i for i, d in enumerate(g4.delta) if d != g1.delta[i]] == [2]
    assert g4.delta[2] == pytest.approx(0.056)
    assert library_path("v1-nested", directional=True).name == LIBRARIES["v1-nested"][1]
    cfg = load_study_config(None, {"library": "v1-nested"})
    assert cfg.library_name == "v1-nested" and cfg.library.get(4).delta == g4.delta
    assert load_study_config(None, {}).library_name == "current"


def test_an_unknown_library_name_says_which_names_exist():
    with pytest.raises(GaitError, match="current, v1-nested"):
        GaitLibrary.load("v0-missing")


@pytest.mark.ros
@pytest.mark.slow
def test_a_study_under_two_designs_gives_each_designs_verdicts(tmp_path):
    """4 gaits x 3 samples through the graph under shared and per_actuator (a minute)."""
    from tensegrity_eval.campaigns.campaign import load_outcomes

    cfg_file = tmp_path / "study.yaml"
    cfg_file.write_text("gaits: [1, 4, 10, 13]\nsamples: 3\nworkers: 1\nsobol: {gaits: []}\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "study", "--config",
                        str(cfg_file), "--out", str(out), "--actuation", "shared,per_actuator",
                        "--library", "v1-nested", "--campaign-only", "--no-progress"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    shared = load_outcomes(out / "robustness" / "trials")
    per = load_outcomes(out / "robustness-per_actuator" / "trials")
    assert len(shared) == len(per) == 12
    # the per-actuator campaign drew each actuator its own factor; the shared one did not
    assert all("actuation_factor_a1" in o.record.parameters for o in per)
    assert not any("actuation_factor_a1" in o.record.parameters for o in shared)
    rows = list(csv.DictReader(io.StringIO((out / "findings.csv").read_text())))
    assert {x["actuation"] for x in rows} == {"shared", "per_actuator rho 0"}
    assert {x["library"] for x in rows} == {"v1-nested"}
    strata = {x["stratum"] for x in rows if x["finding"] == "F3"}
    assert "pooled, feasibility as outcome" in strata
    md = (out / "findings.md").read_text()
    assert "## Every actuation design and engine (library v1-nested)" in md
    assert "### F1's discordant samples: per_actuator rho 0, pybullet" in md
    assert "--actuation shared,per_actuator" in md and "--library v1-nested" in md


def test_a_study_runs_its_campaigns_where_its_config_says():
    assert load_study_config(None, {}).executor == "graph"
    assert load_study_config(None, {"executor": "local"}).executor == "local"
    with pytest.raises(StudyConfigError, match="study config field 'executor'"):
        load_study_config(None, {"executor": "cluster"})


def test_the_old_engine_field_of_a_study_config_is_read_as_its_executor_and_says_so():
    with pytest.warns(UserWarning, match="'engine' is the old name of 'executor'"):
        assert load_study_config(None, {"engine": "local"}).executor == "local"
    with pytest.raises(StudyConfigError, match="the old name of executor: give one of them"):
        load_study_config(None, {"engine": "local", "executor": "dask"})
