"""``tensegrity-eval report DIR --findings``: the paper's findings F1-F3 tested on any
robustness campaign's MCAP logs, with the design the trials record named in findings.csv
and findings.md (before, a model-form campaign's verdicts needed a ``python -c`` line).

The logs are real MCAP files written by the campaign's own writer (``TrialLog``) with the
metadata a campaign records (``trial_extra``); their outcomes are set by a rule, so the
verdicts they must give are known."""
from __future__ import annotations

import contextlib
import csv
import io

import pytest

from tensegrity_eval.analysis import findings as F
from tensegrity_eval.campaigns.plans import TrialSpec, trial_extra
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.cli import main
from tensegrity_eval.logs.mcaplog import TrialLog
from tensegrity_eval.trial.gait import GaitLibrary, library_path
from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import TrialRecord

SAMPLES = 20  # TC->TO thresholds below stay within it


def fewer_is_better(gait, j: int) -> bool:
    """TC->TO: each added actuator loses 4 of the 20 samples, each -0.2 of scale 2 more;
    TO->TC succeeds on 16 samples whatever it uses (so F3 holds, F2 holds for TC->TO)."""
    if gait.gait_type == "TO-TC":
        return j < 16
    return j < 14 - 4 * (gait.n_actuators - 3) - round(10 * (1.0 - gait.scale))


def write_campaign(directory, library="current", rule=fewer_is_better, design=None,
                   gaits=None, analysis="robustness"):
    lib = GaitLibrary.load(library_path(library))
    design = {"physics": "pybullet", "actuation": "shared", "actuation_correlation": "1.0",
              "stroke_end": "clipped", **(design or {})}
    for g in lib.gaits if gaits is None else [lib.get(i) for i in gaits]:
        for j in range(SAMPLES):
            spec = TrialSpec(f"g{g.gait_id:02d}-s{j:03d}", g, P.design_values(), sample=j)
            ok = rule(g, j)
            rec = TrialRecord(campaign="robustness", trial_id=spec.trial_id, gait_id=g.gait_id,
                              start_face=g.start_face, expected_face=g.expected_face,
                              final_face=g.expected_face if ok else g.start_face,
                              parameters=spec.parameters, seed=20261212,
                              outcome="success" if ok else "failure", travel=0.1,
                              duration=1.0, sim_duration=10.0, code_version="test")
            with TrialLog(directory / "trials" / f"{spec.trial_id}.mcap") as log:
                log.commit(rec, {**trial_extra(spec, analysis), "engine": "local", **design})
    return directory


def rows(directory) -> list[dict]:
    return list(csv.DictReader((directory / "findings.csv").open()))


def pooled(directory, finding) -> dict:
    return next(r for r in rows(directory) if r["finding"] == finding
                and r["stratum"] == "pooled")


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """The study set's campaign, reported with --findings: (folder, exit code, stdout)."""
    directory = write_campaign(tmp_path_factory.mktemp("campaign"))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["report", str(directory), "--findings"])
    return directory, code, out.getvalue()


def test_report_findings_tests_f1_to_f3_on_the_campaigns_logs(reported):
    directory, code, out = reported
    assert code == 0
    assert pooled(directory, "F1")["verdict"] == "opposite"
    assert float(pooled(directory, "F1")["effect"]) < 0
    assert pooled(directory, "F2")["verdict"] == "reproduced"
    assert pooled(directory, "F3")["verdict"] == "reproduced"
    assert "F1: opposite, effect -" in out and "F3 (feasibility as outcome): reproduced" in out
    assert (directory / "report.md").exists()  # the report is still rebuilt beside them


def test_the_findings_name_the_design_the_trials_record(reported):
    directory, code, _out = reported
    assert code == 0
    assert {(r["engine"], r["library"], r["actuation"]) for r in rows(directory)} == {
        ("pybullet", "current", "shared")}
    md = (directory / "findings.md").read_text()
    assert "design: engine pybullet, library current, actuation shared, model-form factors " \
           "none (the twin's own model)" in md
    assert "## F1's mechanism: discordant samples" in md


def test_a_v1_nested_per_actuator_model_form_campaign_is_named_as_such(tmp_path):
    write_campaign(tmp_path, "v1-nested", gaits=[1, 4, 13], design={
        "actuation": "per_actuator", "actuation_correlation": "0.5",
        "model_form": "friction uniform(0.5, 1 1)"})
    d = F.campaign_design(load_outcomes(tmp_path / "trials"))
    assert d == F.CampaignDesign("pybullet", "v1-nested", "per_actuator rho 0.5",
                                 "friction uniform(0.5, 1 1)")


def test_gaits_of_no_shipped_library_are_custom(tmp_path):
    write_campaign(tmp_path, gaits=[1, 10])
    outcomes = load_outcomes(tmp_path / "trials")
    assert F.campaign_design(outcomes).library == "current"
    outcomes[0].extra["delta_mm"] = "1.0 0.0 0.0 0.0 0.0 0.0"  # one trial ran another gait
    assert F.campaign_design(outcomes).library == "custom"


def test_a_finding_the_gaits_cannot_test_says_so(tmp_path):
    tc_to = [g.gait_id for g in GaitLibrary.load(library_path("current")).gaits
             if g.gait_type == "TC-TO"]
    write_campaign(tmp_path, gaits=tc_to)
    assert main(["report", str(tmp_path), "--findings"]) == 0
    assert pooled(tmp_path, "F3")["verdict"] == F.NOT_TESTABLE
    assert pooled(tmp_path, "F3")["samples"] == "0"
    assert pooled(tmp_path, "F1")["verdict"] == "opposite"


def test_a_folder_with_two_designs_is_refused_with_the_reason(tmp_path, capsys):
    write_campaign(tmp_path, gaits=[1])
    write_campaign(tmp_path, gaits=[10], design={"physics": "mujoco"})
    assert main(["report", str(tmp_path), "--findings"]) == 2
    err = capsys.readouterr().err
    assert "the trials record 2 designs" in err and "its own folder" in err
    assert not (tmp_path / "findings.csv").exists()


@pytest.mark.parametrize("case", ["two designs", "no robustness trials",
                                  "two designs in one engine of --physics both"])
def test_a_refused_findings_run_writes_nothing(tmp_path, capsys, case):
    """Issue 34, item 4: a folder of two designs was refused only after report.md had
    been written there. The designs are checked first: the folder stays as it was (a
    bad log in it is not moved to corrupt/ either)."""
    if case == "two designs":
        folders = [tmp_path]
        write_campaign(tmp_path, gaits=[1])
        write_campaign(tmp_path, gaits=[10], design={"physics": "mujoco"})
    elif case == "no robustness trials":
        folders = [tmp_path]
        write_campaign(tmp_path, gaits=[1], analysis="sensitivity")
    else:  # pybullet/ is fine, mujoco/ mixes two: neither report is written
        folders = [tmp_path / "pybullet", tmp_path / "mujoco"]
        write_campaign(folders[0], gaits=[1])
        write_campaign(folders[1], gaits=[1], design={"physics": "mujoco"})
        write_campaign(folders[1], gaits=[10], design={"physics": "mujoco",
                                                       "actuation": "per_actuator"})
    for f in folders:
        (f / "trials" / "g99-s000.mcap").write_bytes(b"not an mcap")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert main(["report", str(tmp_path), "--findings"]) == 2
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    (line,) = capsys.readouterr().err.strip().splitlines()  # the reason, and only it
    assert line.startswith("tensegrity-eval report --findings: ")
    assert ("no robustness trials" if case == "no robustness trials"
            else "the trials record 2 designs") in line


def test_a_sensitivity_campaign_has_no_findings_to_test(tmp_path, capsys):
    write_campaign(tmp_path, gaits=[1], analysis="sensitivity")
    assert main(["report", str(tmp_path), "--findings"]) == 2
    assert "no robustness trials" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["report", "--help"]])
def test_the_report_help_names_the_findings_option(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0 and "--findings" in capsys.readouterr().out
