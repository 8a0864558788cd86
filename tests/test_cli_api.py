"""The library functions the thin command modules call (the CLI's api layer): what a
command did inline is a function with the same result."""
from __future__ import annotations

import math

import pytest

from tensegrity_eval.analysis import convergence as cv
from tensegrity_eval.cli import main


def _points(dt: float, flips: int = 0) -> list[cv.TrialPoint]:
    return [cv.TrialPoint(dt, gid, s, "failure" if s < flips else "success",
                          "TC-6" if s < flips else "TO-11", 3, 0.1)
            for gid in (1, 10) for s in range(20)]


def test_convergence_report_summarises_an_earlier_run_again_keeping_where_its_trials_came_from(
        tmp_path, capsys):
    points = _points(0.004, flips=4) + _points(0.001)
    cv.write(points, tmp_path, "Produced by the earlier run.")
    assert main(["convergence", "--report", str(tmp_path)]) == 0
    md = (tmp_path / "convergence.md").read_text().splitlines()
    assert md[2].startswith("Trials: Produced by the earlier run. Summarised again by "
                            f"`tensegrity-eval convergence --report {tmp_path}` at commit ")
    assert cv.table(cv.summarise(points)) in capsys.readouterr().out
    assert cv.load_points(tmp_path / "convergence_trials.csv") == points


def test_convergence_report_of_a_directory_without_trials_is_bad_input(tmp_path, capsys):
    assert main(["convergence", "--report", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("tensegrity-eval convergence: ")


def test_summarising_again_without_an_earlier_report_says_an_earlier_run(tmp_path):
    cv.write(_points(0.004) + _points(0.001), tmp_path)
    (tmp_path / "convergence.md").unlink()
    path, summary = cv.summarise_again(tmp_path, "Again.")
    assert path.read_text().splitlines()[2] == "Trials: an earlier run Again."
    assert [s.dt for s in summary] == [0.004, 0.001]


@pytest.mark.parametrize("with_study", [True, False])
def test_a_search_result_saves_its_libraries_and_log(tmp_path, with_study):
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path
    from tensegrity_eval.search.library import SearchResult, log_csv

    study = GaitLibrary.load(default_library_path("gaits.json"))
    directional = GaitLibrary.load(default_library_path("directional_gaits.json"))
    log = [{"stage": "screen", "rung": "1", "start_face": "TC-6", "target_face": "TO-11",
            "n_actuators": 3, "candidate": "c0", "origin": "sobol", "samples": 3,
            "successes": 2, "rate": 0.666667, "margin": 0.01, "delta_mm": "56.000 0 0"}]
    files = SearchResult(study if with_study else None, directional, log).save(tmp_path / "o")
    names = ["gaits.json"] * with_study + ["directional_gaits.json", "search_log.csv"]
    assert [f.name for f in files] == names
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(names)
    assert (tmp_path / "o" / "search_log.csv").read_text() == log_csv(log)
    saved = GaitLibrary.load(tmp_path / "o" / "directional_gaits.json")
    assert [g.gait_id for g in saved.gaits] == [g.gait_id for g in directional.gaits]


def test_the_transition_models_samples_are_the_campaigns_on_the_models_slope():
    from tensegrity_msgs_py import parameters as P
    from tensegrity_eval.planning.measure import model_samples
    from tensegrity_eval.trial.probe import uncertainty_samples

    slope = math.radians(8.0)
    shift = slope - P.design_values()["slope"]
    got, base = model_samples(7, 5, slope), uncertainty_samples(7, 5)
    assert [s["slope"] for s in got] == [b["slope"] + shift for b in base]
    assert [{k: v for k, v in s.items() if k != "slope"} for s in got] == [
        {k: v for k, v in b.items() if k != "slope"} for b in base]
    assert shift != 0.0
