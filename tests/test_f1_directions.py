"""The F1-per-direction table (tests/f1_directions.py) reads each direction's study as the
study wrote it: F1 per engine and jointly, each campaign's successes per actuator count,
the actuators' push across the direction's edge."""
from __future__ import annotations

import json

from tests.f1_directions import main

FINDINGS = ("engine,library,actuation,finding,stratum,statement,verdict,effect,ci_low,"
            "ci_high,p_value,samples,test\n"
            "pybullet,x.json,shared,F1,pooled,s,opposite,-0.100,-0.160,-0.040,0.0002,50,t\n"
            "mujoco,x.json,shared,F1,pooled,s,not reproduced,+0.020,-0.040,0.080,0.6,50,t\n"
            "both,x.json,shared,F1,pooled,s,not reproduced,nan,nan,nan,nan,50,t\n"
            "pybullet,x.json,shared,F1,TC-TO scale 1,s,opposite,-0.100,-0.160,-0.040,"
            "0.0002,50,t\n")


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
    lib = tmp_path / "TC-6_TO-4.json"
    gaits = [{"gait_id": g, "start_face": "TC-6", "expected_face": "TO-4", "scale": sc,
              "base_id": g, "delta_m": [0.05] * n + [0.0] * (6 - n)}
             for g, n, sc in ((1, 3, 1.0), (2, 3, 0.8), (4, 4, 1.0), (5, 4, 0.8),
                              (7, 5, 1.0), (8, 5, 0.8))]
    lib.write_text(json.dumps({"gaits": gaits, "provenance": {"direction": ["TC-6", "TO-4"]}}))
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
