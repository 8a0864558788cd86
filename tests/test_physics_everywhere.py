"""Every command that runs the twin runs it on the engine it is given (issue 23, item 2):
the gait search, the transition model and the navigation study through the trial pool,
the study's campaign on one or both engines (``--physics both``: findings.csv says which
engine each verdict comes from, and a finding is reproduced only where both reproduce it)."""
from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path

import pytest

from tensegrity_eval.runtime import pool as runtime
from tensegrity_eval.search import settings as search_settings
from tensegrity_eval.trial import probe
from tensegrity_eval.analysis.study_config import (BOTH, StudyConfigError, campaign_dir,
                                                   load_study_config)

def _probe(physics: str) -> probe.Probe:
    """Gait 1's first actuator alone, probed at the design point from TC-6."""
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    g = GaitLibrary.load(default_library_path()).get(1)
    with runtime.Pool(1, physics=physics) as pool:
        return pool.map(probe.probe_trial, [(g.delta, g.start_face, g.expected_face, {})])[0]


def test_the_trial_pool_runs_its_tasks_on_the_engine_it_names():
    on_bullet, on_mujoco = _probe("pybullet"), _probe("mujoco")
    # both succeed, but the engines are different physics: the roll ends elsewhere
    assert on_bullet.outcome == on_mujoco.outcome == "success"
    assert abs(on_mujoco.dx - on_bullet.dx) > 1e-3
    # and the pool's engine is what a task sees: the same probe run directly on MuJoCo
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    g = GaitLibrary.load(default_library_path()).get(1)
    direct = runtime.in_context("mujoco", runtime.executor_settings(), probe.probe_trial,
                                (g.delta, g.start_face, g.expected_face, {}))
    assert direct == on_mujoco
    assert runtime.trial_context().physics == "pybullet"  # the process's default is restored


def test_a_trial_pool_on_an_unknown_engine_is_refused():
    with pytest.raises(runtime.RuntimeSetupError, match="physics must be one of pybullet, mujoco"):
        runtime.Pool(1, physics="bullet3")


def test_a_search_on_an_unknown_engine_fails_naming_the_setting():
    with pytest.raises(search_settings.SearchError, match="search setting 'physics'"):
        search_settings.SearchSettings(physics="ode").validated()


@pytest.mark.parametrize("value, engines", [("both", BOTH), ("mujoco", ("mujoco",)),
                                            (["mujoco", "pybullet"], ("mujoco", "pybullet"))])
def test_the_study_runs_on_the_engines_its_config_names(value, engines):
    cfg = load_study_config(None, {"physics": value})
    assert cfg.physics == engines
    # the first engine's campaign keeps the one-engine folder
    assert campaign_dir(cfg, engines[0]) == "robustness"
    if len(engines) > 1:
        assert campaign_dir(cfg, engines[1]) == f"robustness-{engines[1]}"


@pytest.mark.parametrize("value", ["ode", ["pybullet", "pybullet"], [], 3])
def test_a_study_on_an_unknown_engine_fails_naming_the_field(value):
    with pytest.raises(StudyConfigError, match="study config field 'physics'"):
        load_study_config(None, {"physics": value})


def test_navigate_refuses_an_engine_for_a_node_it_does_not_start(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "navigate", "--goal",
                        "1,0", "--namespace", "/robot", "--physics", "mujoco",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "a running node (--namespace) or the robot keeps its own" in r.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_a_study_on_both_engines_gives_each_engines_verdicts_and_the_joint_one(tmp_path):
    """2 gaits x 3 samples through the graph on each engine (about a minute)."""
    from tensegrity_eval.campaigns.campaign import load_outcomes

    cfg_file = tmp_path / "study.yaml"
    cfg_file.write_text("gaits: [1, 4, 10, 13]\nsamples: 3\nworkers: 1\n"
                        "magnitude: {std_factors: [0.4], samples: 3}\nsobol: {gaits: []}\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "study", "--config",
                        str(cfg_file), "--out", str(out), "--physics", "both",
                        "--no-progress"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for d, engine in (("robustness", "pybullet"), ("robustness-mujoco", "mujoco")):
        outs = load_outcomes(out / d / "trials")
        assert len(outs) == 12 and {o.extra["physics"] for o in outs} == {engine}
    rows = list(csv.DictReader(io.StringIO((out / "findings.csv").read_text())))
    by = {(x["engine"], x["finding"], x["stratum"]): x for x in rows}
    assert {x["engine"] for x in rows} == {"pybullet", "mujoco", "both"}
    for (engine, finding, stratum), x in by.items():
        if engine != "both":
            continue
        both = [by[(e, finding, stratum)]["verdict"] for e in BOTH]
        assert (x["verdict"] == "reproduced") == (both == ["reproduced", "reproduced"])
    md = (out / "findings.md").read_text()
    assert "### On both engines (pybullet and mujoco)" in md
    assert "--physics both" in md and f"--config {cfg_file}" in md.splitlines()[2]
    assert (out / "engines.md").read_text().startswith(
        "# The study campaign on two engines: pybullet and mujoco")
    # --campaign-only: the campaigns resume (nothing to run), the in-process parts do not run
    (out / "magnitude.csv").unlink()
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "study", "--config",
                        str(cfg_file), "--out", str(out), "--physics", "both", "--campaign-only",
                        "--no-progress"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (out / "magnitude.csv").exists()
    md2 = (out / "findings.md").read_text()
    assert "Not run by this command (`--campaign-only`)" in md2
    assert md2.split("### On both engines")[1].split("\n## ")[0] == \
        md.split("### On both engines")[1].split("\n## ")[0]


def test_make_study_runs_both_engines_by_default():
    text = (Path(__file__).parents[1] / "Makefile").read_text()
    assert "PHYSICS ?= both" in text and "--physics $(PHYSICS)" in text


@pytest.mark.slow
def test_a_campaign_on_both_engines_says_per_gait_where_its_robustness_holds(tmp_path):
    """2 gaits x 3 samples in-process on each engine; then `report` rebuilds it all."""
    from tensegrity_eval.campaigns.campaign import load_outcomes

    out = tmp_path / "both"
    cmd = [sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness", "--physics",
           "both", "--executor", "local", "--workers", "1", "--samples", "3", "--gaits", "1,10",
           "--out", str(out), "--no-progress"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for engine in BOTH:
        assert {o.extra["physics"] for o in load_outcomes(out / engine / "trials")} == {engine}
    md = (out / "engines.md").read_text()
    assert "robust (>= 80 %) on both" in md
    lines = [x for x in r.stdout.splitlines() if x.strip().startswith(("1 ", "10 "))]
    assert len(lines) == 2 and all(x.rstrip().endswith(("on both", "on pybullet only",
                                                        "on mujoco only", "on neither"))
                                   for x in lines)
    (out / "engines.md").unlink()
    r2 = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "report", str(out)],
                        capture_output=True, text=True, timeout=300)
    assert r2.returncode == 0, r2.stderr[-2000:]
    assert (out / "engines.md").read_text().split("\n", 3)[3] == md.split("\n", 3)[3]
    assert [x for x in r2.stdout.splitlines() if x.strip().startswith(("1 ", "10 "))] == lines


def test_a_campaign_on_both_engines_is_refused_for_the_robot():
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness",
                        "--physics", "both", "--backend", "hw", "--namespace", "/robot"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--physics both runs the twin on each engine" in r.stderr
