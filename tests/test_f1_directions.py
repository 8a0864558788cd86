"""The F1-per-direction table (tests/f1_directions.py) reads each direction's study as the
study wrote it: F1 per engine and jointly, each campaign's successes per actuator count,
the actuators' push across the direction's edge."""
from __future__ import annotations

import json

import pytest

from tests.f1_directions import main

FINDINGS = ("engine,library,actuation,finding,stratum,statement,verdict,effect,ci_low,"
            "ci_high,p_value,samples,test\n"
            "pybullet,x.json,shared,F1,pooled,s,opposite,-0.100,-0.160,-0.040,0.0002,50,t\n"
            "mujoco,x.json,shared,F1,pooled,s,not reproduced,+0.020,-0.040,0.080,0.6,50,t\n"
            "both,x.json,shared,F1,pooled,s,not reproduced,nan,nan,nan,nan,50,t\n"
            "pybullet,x.json,shared,F1,TC-TO scale 1,s,opposite,-0.100,-0.160,-0.040,"
            "0.0002,50,t\n")


def _two_scale_library(root, start, target):
    """A direction set of ``start`` -> ``target``: 3, 4 and 5 actuators at scales 1 and 0.8
    (gait ids 1, 2; 4, 5; 7, 8)."""
    lib = root / f"{start}_{target}.json"
    gaits = [{"gait_id": g, "start_face": start, "expected_face": target, "scale": sc,
              "base_id": g, "delta_m": [0.05] * n + [0.0] * (6 - n)}
             for g, n, sc in ((1, 3, 1.0), (2, 3, 0.8), (4, 4, 1.0), (5, 4, 0.8),
                              (7, 5, 1.0), (8, 5, 0.8))]
    lib.write_text(json.dumps({"gaits": gaits, "provenance": {"direction": [start, target]}}))
    return lib


def _results(rows):
    return "gait_id,type,n_actuators,scale,successes,trials,success_rate,ci_low,ci_high\n" + \
        "".join(f"{g},TC-TO,{n},1.00,{s},50,0,0,0\n" for g, n, s in rows)


def test_the_table_has_one_row_per_engine_with_the_campaigns_successes_per_n(tmp_path, capsys):
    lib = tmp_path / "TC-6_TO-6.json"
    gaits = [{"gait_id": g, "start_face": "TC-6", "expected_face": "TO-6", "scale": 1.0,
              "base_id": g, "delta_m": [0.05] * n + [0.0] * (6 - n)}
             for g, n in ((1, 3), (4, 4), (7, 5))]
    lib.write_text(json.dumps({"gaits": gaits, "provenance": {
        "direction": ["TC-6", "TO-6"], "rule": {"name": "outcome"},
        "push_per_actuator": {"TC-6": {"TO-6": [-0.112, 0.009, -0.002, -0.439, -0.012,
                                                0.539]}}}}))
    study = tmp_path / "f1" / "search-a" / "TC-6_TO-6"  # the rule is the library's
    (study / "robustness").mkdir(parents=True)
    (study / "robustness-mujoco").mkdir()
    (study / "findings.csv").write_text(FINDINGS)
    (study / "robustness" / "results.csv").write_text(_results([(1, 3, 30), (4, 4, 25),
                                                                 (7, 5, 20)]))
    (study / "robustness-mujoco" / "results.csv").write_text(_results([(1, 3, 28), (4, 4, 29),
                                                                       (7, 5, 30)]))
    (study / "f1_run.json").write_text(json.dumps({"library": str(lib), "physics": "both",
                                                   "actuation": "shared"}))
    assert main(["--table", str(tmp_path / "f1")]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| outcome")]
    assert rows == [
        "| outcome | TC-6 -> TO-6 | -0.11 +0.01 -0.00 -0.44 -0.01 +0.54 | pybullet, shared | "
        "30/50 | 25/50 | 20/50 | -0.100 [-0.160, -0.040] | 0.0002 | opposite |",
        "| outcome | TC-6 -> TO-6 | -0.11 +0.01 -0.00 -0.44 -0.01 +0.54 | mujoco, shared | "
        "28/50 | 29/50 | 30/50 | +0.020 [-0.040, +0.080] | 0.6 | not reproduced |",
        "| outcome | TC-6 -> TO-6 | -0.11 +0.01 -0.00 -0.44 -0.01 +0.54 | both, shared | "
        "- | - | - | - | nan | not reproduced |"]


def test_a_run_of_several_scales_has_f1_pooled_and_per_scale_with_that_scales_gaits(
        tmp_path, capsys):
    lib = _two_scale_library(tmp_path, "TC-6", "TO-4")
    study = tmp_path / "f1" / "design-scales" / "TC-6_TO-4"
    (study / "robustness").mkdir(parents=True)
    (study / "findings.csv").write_text(
        FINDINGS.splitlines(keepends=True)[0]
        + "pybullet,x.json,shared,F1,pooled,s,reproduced,+0.050,0.010,0.090,0.01,50,t\n"
        "pybullet,x.json,shared,F1,TC-TO scale 1,s,reproduced,+0.060,0.010,0.090,0.02,50,t\n"
        "pybullet,x.json,shared,F1,TC-TO scale 0.8,s,not reproduced,+0.040,-0.01,0.090,0.2,50,t\n")
    (study / "robustness" / "results.csv").write_text(_results(
        [(1, 3, 20), (2, 3, 18), (4, 4, 25), (5, 4, 19), (7, 5, 30), (8, 5, 24)]))
    (study / "f1_run.json").write_text(json.dumps({"library": str(lib), "physics": "pybullet",
                                                   "actuation": "shared", "scales": [1, 0.8]}))
    assert main(["--table", str(tmp_path / "f1")]) == 0
    rows = [r.split(" | ")[3:7] for r in capsys.readouterr().out.splitlines()
            if r.startswith("| design")]
    assert rows == [["pybullet, shared, scales pooled", "-", "-", "-"],
                    ["pybullet, shared, scale 1", "20/50", "25/50", "30/50"],
                    ["pybullet, shared, scale 0.8", "18/50", "19/50", "24/50"]]


# ---- the verdict per direction (analysis.f1_directions) -----------------------------------
HEAD = FINDINGS.splitlines(keepends=True)[0]
MODES = ("## How the trials ended (failure modes)\n\n"
         "| gait | type | n | scale | success | stayed on start | other face | timeout | "
         "infeasible |\n|---|---|---|---|---|---|---|---|---|\n"
         "| 1 | TC-TO | 3 | 1 | 20 | 25 | 3 | 0 | 2 |\n"
         "| 4 | TC-TO | 4 | 1 | 30 | 18 | 0 | 0 | 2 |\n\n### On both engines\n")


def _planted(root, search, target, rule, verdicts, actuation="shared"):
    """A direction study of TC-6 -> ``target`` under ``rule`` whose joint F1 verdict at
    scale 1 is ``verdicts[0]`` and per engine ``verdicts[1:]``."""
    lib = root / f"{search}-{target}.json"
    gaits = [{"gait_id": g, "start_face": "TC-6", "expected_face": target, "scale": 1.0,
              "base_id": g, "delta_m": [0.05] * n + [0.0] * (6 - n)}
             for g, n in ((1, 3), (4, 4), (7, 5))]
    lib.write_text(json.dumps({"gaits": gaits, "provenance": {
        "direction": ["TC-6", target], "rule": {"name": rule}}}))
    study = root / "f1" / search / f"TC-6_{target}"
    (study / "robustness").mkdir(parents=True)
    (study / "robustness-mujoco").mkdir()
    joint, pb, mj = verdicts
    (study / "findings.csv").write_text(
        HEAD + f"pybullet,x,{actuation},F1,pooled,s,{pb},0.1,0.0,0.2,0.01,50,t\n"
        f"mujoco,x,{actuation},F1,pooled,s,{mj},0.2,0.1,0.3,0.002,50,t\n"
        f"both,x,{actuation},F1,pooled,s,\"{joint}\",nan,nan,nan,nan,50,t\n")
    (study / "findings.md").write_text(MODES)
    for d in ("robustness", "robustness-mujoco"):
        (study / d / "results.csv").write_text(_results([(1, 3, 20), (4, 4, 30), (7, 5, 35)]))
    (study / "f1_run.json").write_text(json.dumps({"library": str(lib), "physics": "both",
                                                   "actuation": actuation.split(" ")[0]}))
    return study


def test_a_direction_is_reproduced_only_where_every_arm_measured_reproduces_it(tmp_path):
    from tensegrity_eval.analysis.f1_directions import direction_verdicts, read_runs

    r = ("reproduced",) * 3
    _planted(tmp_path, "search-none", "TO-6", "none", r)
    _planted(tmp_path, "none-per_actuator", "TO-6", "none", r, "per_actuator rho 0")
    _planted(tmp_path, "search-none", "TO-4", "none", r)
    _planted(tmp_path, "search-design", "TO-4", "design", ("opposite",) * 3)
    _planted(tmp_path, "search-design", "TO-11", "design",
             ("engine-dependent (pybullet: reproduced, mujoco: not reproduced)",
              "reproduced", "not reproduced"))
    got = {v.direction: v for v in direction_verdicts(read_runs([tmp_path / "f1"]))}
    assert list(got) == ["TC-6 -> TO-4", "TC-6 -> TO-6", "TC-6 -> TO-11"]
    assert got["TC-6 -> TO-6"].verdict == "reproduced"
    assert got["TC-6 -> TO-6"].counts == {"reproduced": 2}
    assert got["TC-6 -> TO-4"].verdict == "depends on the arm"
    assert got["TC-6 -> TO-4"].counts == {"opposite": 1, "reproduced": 1}
    assert got["TC-6 -> TO-11"].verdict == "engine-dependent"
    # the rule that has no study of a direction is named, not read as agreement
    assert got["TC-6 -> TO-6"].rules_missing == ("design",)
    assert got["TC-6 -> TO-11"].rules_missing == ("none",)
    # the mechanism beside it: how the primary campaign's 3-actuator gait failed
    assert got["TC-6 -> TO-6"].arms[0].fails_n3 == (25, 3, 48)


def test_one_arm_measured_twice_with_two_verdicts_is_named_a_conflict(tmp_path):
    from tensegrity_eval.analysis.f1_directions import (direction_verdicts, read_runs,
                                                        verdict_markdown)

    _planted(tmp_path, "search-none", "TO-6", "none", ("reproduced",) * 3)
    _planted(tmp_path, "rerun-none", "TO-6", "none", ("not reproduced",) * 3)
    (v,) = direction_verdicts(read_runs([tmp_path / "f1"]))
    assert len(v.arms) == 1  # one arm, counted once
    assert v.conflicts == ("none, shared, scale 1: not reproduced vs reproduced",)
    assert "two runs of one arm disagree -- none, shared, scale 1" in verdict_markdown([v], ["x"])


def test_a_folder_without_direction_studies_fails_naming_it(tmp_path):
    from tensegrity_eval.analysis.f1_directions import F1DirectionsError, read_runs

    with pytest.raises(F1DirectionsError, match=f"{tmp_path}: no F1 direction study"):
        read_runs([tmp_path])


def test_a_study_config_naming_an_empty_f1_folder_fails_before_any_trial(tmp_path):
    from tensegrity_eval.analysis.study_config import StudyConfigError, load_study_config

    with pytest.raises(StudyConfigError, match="'f1_directions': .* holds no F1 direction"):
        load_study_config(None, {"f1_directions": str(tmp_path)})


def test_the_study_sets_its_f1_beside_f1_per_direction_naming_its_own_rolls(tmp_path):
    from tensegrity_eval.analysis.study import f1_section
    from tensegrity_eval.analysis.study_config import load_study_config

    _planted(tmp_path, "search-none", "TO-6", "none", ("reproduced",) * 3)
    cfg = load_study_config(None, {"f1_directions": str(tmp_path / "f1")})
    md = f1_section(cfg)
    assert md.startswith("## F1 per rolling direction\n")
    # the shipped library's TC->TO gaits all roll TC-6 -> TO-11
    assert "library `current`, whose TC->TO gaits roll TC-6 -> TO-11," in md
    assert "| TC-6 -> TO-6 | - | 1 | 1 | 0 | 0 | 0 | **reproduced** | - |" in md


def test_findings_md_states_f1_per_direction_right_after_the_pooled_verdicts():
    from tensegrity_eval.analysis.findings import findings_markdown

    row = {"finding": "F1", "statement": "s", "verdict": "opposite", "effect": -0.1,
           "ci_low": -0.2, "ci_high": -0.05, "p_value": 0.0002, "samples": 45}
    md = findings_markdown([{**row, "stratum": "pooled"}, {**row, "stratum": "TC-TO scale 1"}],
                           [], after_table="## F1 per rolling direction\n\nx\n")
    top, rest = md.split("## F1 per rolling direction\n\nx\n")
    assert "| F1 | s | **opposite** |" in top and "## Per stratum" not in top
    assert rest.lstrip().startswith("## Per stratum")


def test_the_study_command_refuses_an_f1_folder_it_cannot_read_before_any_trial(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "study", "--out",
                        str(tmp_path / "out"), "--f1-directions", str(tmp_path / "nowhere")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "'f1_directions'" in r.stderr and "nowhere holds no F1 direction study" in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_to_tc_direction_of_several_scales_is_read_per_scale(tmp_path):
    from tensegrity_eval.analysis.f1_directions import direction_verdicts, read_runs

    lib = _two_scale_library(tmp_path, "TO-5", "TC-2")
    study = tmp_path / "f1" / "none" / "TO-5_TC-2"
    (study / "robustness").mkdir(parents=True)
    (study / "findings.csv").write_text(
        HEAD + "pybullet,x,shared,F1,pooled,s,not reproduced,0.0,-0.1,0.1,1,50,t\n"
        "pybullet,x,shared,F1,TO-TC scale 1,s,not reproduced,0.0,-0.1,0.1,1,50,t\n"
        "pybullet,x,shared,F1,TO-TC scale 0.8,s,reproduced,0.1,0.0,0.2,0.01,50,t\n"
        "both,x,shared,F1,pooled,s,opposite,nan,nan,nan,0.01,50,t\n")
    (study / "robustness" / "results.csv").write_text(_results(
        [(1, 3, 40), (2, 3, 38), (4, 4, 40), (5, 4, 39), (7, 5, 40), (8, 5, 45)]))
    (study / "f1_run.json").write_text(json.dumps({"library": str(lib), "physics": "pybullet",
                                                   "actuation": "shared", "scales": [1, 0.8]}))
    rows = read_runs([tmp_path / "f1"])
    assert [(r.scale, r.verdict, r.successes[2]) for r in rows if r.engine != "both"] == [
        (None, "not reproduced", None), (1.0, "not reproduced", (40, 50)),
        (0.8, "reproduced", (45, 50))]
    # F1 pooled over the scales is stated beside the per-scale arms, not counted as one
    (v,) = direction_verdicts(rows)
    assert len(v.arms) == 2 and v.pooled == (("design", "shared", "opposite"),)
