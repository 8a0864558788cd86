"""One place for each kind of thing the commands choose between: a campaign kind
(``analyses.ANALYSES``), a planner objective (``planner.OBJECTIVES``) or a campaign
executor (``executors.EXECUTORS``) registered there is offered by the CLI, the nodes'
parameters, the campaign launch file and the docs tables, none of them edited; and the
CLI is one module per command (``cli.COMMANDS``)."""
from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import pytest

from tensegrity_eval.campaigns import analyses, config as campaign_config, loading, plans
from tensegrity_eval.runtime import executors
from tensegrity_eval.planning import model as transition_model, planner
from tensegrity_eval.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "src/tensegrity_eval/launch/campaign.launch.py"


@pytest.fixture
def dummy_analysis(monkeypatch):
    """A third campaign kind: the sensitivity plan's design runs only."""
    def plan_dummy(config):
        return [s for s in plans.plan_sensitivity(config) if s.trial_id.endswith("-design")]

    entry = replace(analyses.ANALYSES["sensitivity"], name="dummy", plan=plan_dummy,
                    description="design runs only",
                    report=lambda outcomes, out, files: ["## Dummy", f"{len(outcomes)} trials"])
    monkeypatch.setitem(analyses.ANALYSES, "dummy", entry)
    return entry


def test_an_unregistered_analysis_is_refused_by_the_cli():
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["campaign", "dummy"])
    assert e.value.code == 2


def test_a_registered_analysis_is_a_campaign_choice_of_the_cli(dummy_analysis):
    assert build_parser().parse_args(["campaign", "dummy"]).analysis == "dummy"


def test_a_registered_analysis_is_a_choice_of_eval_nodes_analysis_parameter(dummy_analysis):
    from tensegrity_eval.nodes.eval_node import EVAL_PARAMETERS, eval_parameters

    (analysis,) = [p for p in eval_parameters() if p.name == "analysis"]
    assert analysis.choices == ("robustness", "sensitivity", "dummy")
    assert analysis.descriptor().additional_constraints == "one of robustness, sensitivity, dummy"
    assert [p.choices for p in EVAL_PARAMETERS if p.name == "analysis"] == [analysis.choices]


def test_the_campaign_launch_offers_the_registered_analyses(dummy_analysis):
    """The launch file names no analysis but its default: its choices and description
    are expressions of ANALYSES (evaluated here; launch itself is not installed)."""
    tree = ast.parse(LAUNCH.read_text())
    doc = tree.body[0].value
    texts = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
             and isinstance(n.value, str) and n is not doc]
    assert not [t for t in texts if "sensitivity" in t]
    (arg,) = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
              and getattr(n.func, "id", None) == "DeclareLaunchArgument"
              and ast.literal_eval(n.args[0]) == "analysis"]
    kw = {k.arg: k.value for k in arg.keywords}
    env = {"ANALYSES": analyses.ANALYSES}
    assert eval(compile(ast.Expression(kw["choices"]), "launch", "eval"), env) == [
        "robustness", "sensitivity", "dummy"]
    assert eval(compile(ast.Expression(kw["description"]), "launch", "eval"), env) == (
        "robustness | sensitivity | dummy")


def test_a_registered_analysis_is_in_the_docs_table(dummy_analysis):
    assert "| `dummy` | design runs only | no |" in analyses.analyses_markdown()


def test_a_registered_analysis_plans_its_trials_through_its_entry(dummy_analysis):
    config = loading.load_config("dummy", overrides={"gaits": [1, 10]})
    specs = analyses.plan(config)
    assert [s.trial_id for s in specs] == ["g01-design", "g10-design"]
    assert plans.trial_extra(specs[0], config.analysis)["analysis"] == "dummy"


def test_a_registered_analysis_that_cannot_run_on_the_robot_is_refused_there(dummy_analysis):
    with pytest.raises(campaign_config.CampaignConfigError,
                       match="the dummy analysis needs the twin"):
        loading.load_config("dummy", overrides={"backend": "hw"})


def test_a_registered_analysis_writes_its_part_of_the_report(dummy_analysis, tmp_path):
    from tensegrity_eval.campaigns.analyses import write_report

    write_report([], tmp_path)
    assert "\n## Dummy\n0 trials\n" in (tmp_path / "report.md").read_text()


@pytest.fixture
def dummy_objective(monkeypatch):
    """A fourth objective: the robust objective's costs under another name."""
    entry = replace(planner.OBJECTIVES["robust"], name="dummy", description="a test objective")
    monkeypatch.setitem(planner.OBJECTIVES, "dummy", entry)
    return entry


def test_a_registered_objective_is_a_navigate_objective_of_the_cli(dummy_objective):
    args = build_parser().parse_args(["navigate", "--goal", "1,0", "--objective", "dummy"])
    assert args.objective == "dummy"


def test_an_unregistered_objective_is_refused_by_the_cli():
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["navigate", "--goal", "1,0", "--objective", "dummy"])
    assert e.value.code == 2


def test_a_registered_objective_is_a_choice_of_the_navigator_nodes_objective(dummy_objective):
    from tensegrity_eval.nodes.navigator_node import navigator_parameters

    assert navigator_parameters()["objective"].choices == ("robust", "fewest", "recovery",
                                                           "dummy", "policy")
    assert ", a test objective, or fewest expected gaits" in navigator_parameters()["objective"].doc
    assert "| `dummy` | a test objective |" in planner.objectives_markdown()


def _model_and_start():
    from tensegrity_eval.nodes.navigator_node import default_model_path

    return (transition_model.TransitionModel.load(default_model_path()),
            planner.State("TC-6", 0.0, (0.0, 0.0)))


def _gaits(p) -> list[int]:
    return [s.transition.gait.gait_id for s in p.steps]


def test_a_registered_objective_plans_with_its_own_costs(dummy_objective):
    """The dummy prices gaits as robust does: it finds the robust plan, which is not the
    fewest-gaits plan to the same goal (so the costs, not the name, decide)."""
    model, start = _model_and_start()
    dummy = planner.plan(model, start, (1.0, 0.0), "dummy")
    assert dummy.objective == "dummy"
    assert _gaits(dummy) == _gaits(planner.plan(model, start, (1.0, 0.0), "robust"))
    assert _gaits(dummy) != _gaits(planner.plan(model, start, (1.0, 0.0), "fewest"))


def test_the_plan_command_prints_a_plan_for_every_registered_objective(dummy_objective, capsys):
    # no wall-clock budget: the outcome must not depend on machine load (states bound it)
    assert main(["plan", "--goal", "1,0", "--budget", "inf"]) == 0
    heads = [line.split(" plan:")[0] for line in capsys.readouterr().out.splitlines()
             if " plan: " in line]
    assert heads == ["robust", "fewest", "recovery", "dummy"]


def test_a_registered_executor_is_a_campaign_executor_of_the_cli(monkeypatch):
    monkeypatch.setitem(executors.EXECUTORS, "dummy",
                        executors.ExecutorSpec("dummy", "a test executor", in_process=True))
    ap = build_parser()
    assert ap.parse_args(["campaign", "robustness", "--executor", "dummy"]).executor == "dummy"
    assert ap.parse_args(["gaits", "search", "--executor", "dummy"]).executor == "dummy"
    assert "| `dummy` | a test executor | no |" in executors.executors_markdown()


def test_the_graph_executor_is_no_executor_of_the_in_process_gait_search():
    with pytest.raises(SystemExit):
        build_parser().parse_args(["gaits", "search", "--executor", "graph"])


def test_the_old_engine_flag_is_taken_as_the_executor_and_says_so(capsys):
    for words in (["campaign", "robustness"], ["gaits", "search"], ["study"]):
        args = build_parser().parse_args([*words, "--engine", "local"])
        assert args.executor == "local"
        err = capsys.readouterr().err
        assert "--engine is the old name of --executor" in err and "--physics" in err


def _leaves(parser, path=()):
    """(command words, the function it runs) of every leaf command."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _leaves(sub, (*path, name))
            return
    yield path, parser.get_default("func")


def test_every_command_runs_a_function_of_its_own_module_in_commands():
    leaves = dict(_leaves(build_parser()))
    assert len(leaves) == 20  # model-form: issue 24; navigate-compare; calibrate; calibrate-check;
    # gaits merge: issue 39
    modules = {m.__name__ for m in COMMANDS}
    for words, func in leaves.items():
        assert func.__module__ in modules, words
        assert func.__module__.rsplit(".", 1)[1] == words[0].replace("-", "_"), words


@pytest.mark.slow
def test_a_registered_analysis_runs_as_a_campaign_end_to_end(dummy_analysis, tmp_path, capsys):
    """The campaign command, the local executor and the report take the dummy kind as it
    is registered: its plan (one design run), its table, its part of report.md."""
    out = tmp_path / "dummy"
    assert main(["campaign", "dummy", "--executor", "local", "--gaits", "10", "--workers", "1",
                 "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in (out / "trials").glob("*.mcap")) == ["g10-design.mcap"]
    assert "\n## Dummy\n1 trials\n" in (out / "report.md").read_text()
    assert "1 trials in" in capsys.readouterr().out


@pytest.mark.parametrize("module, argv, resumes", [
    ("campaign", ["campaign", "robustness"], True),
    ("study", ["study"], True),
    ("replay", ["replay", "g01-s000.mcap"], False),
    ("report", ["report", "out"], False),
])
def test_a_stopped_command_promises_a_resume_only_where_one_resumes(monkeypatch, capsys, module,
                                                                    argv, resumes):
    """A command stopped by a signal said "run the same command again to resume" whatever it
    was (a replay, a report): only a campaign and a study keep finished trials to resume."""
    import importlib
    import signal

    def stopped(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(f"tensegrity_eval.cli.{module}"), "run", stopped)
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        code = main(argv)
    finally:
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])
    err = capsys.readouterr().err
    assert code == 130, err
    assert ("run the same command again to resume" in err) == resumes, err
    assert ("it does not resume: the same command starts it again" in err) == (not resumes), err
