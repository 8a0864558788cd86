"""The launch files, read as source (no ``launch`` / ``launch_ros`` wheel in the venv: they
need a full ROS 2 install to run)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted(ROOT.glob("src/*/launch/*.launch.py"))
CAMPAIGN = ROOT / "src/tensegrity_eval/launch/campaign.launch.py"


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def _kw(call: ast.Call, name: str):
    return next((k.value for k in call.keywords if k.arg == name), None)


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_each_launch_file_compiles_and_defines_generate_launch_description(path):
    tree = ast.parse(path.read_text(), str(path))
    compile(tree, str(path), "exec")
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)


def test_every_eval_node_parameter_is_a_launch_argument_with_the_node_default():
    from tensegrity_eval.nodes.eval_node import EVAL_PARAMETERS

    tree = ast.parse(CAMPAIGN.read_text())
    declared = {}
    for c in _calls(tree, "DeclareLaunchArgument"):
        declared[ast.literal_eval(c.args[0])] = ast.literal_eval(_kw(c, "default_value"))
    for p in EVAL_PARAMETERS:
        assert p.name in declared, f"no DeclareLaunchArgument for eval_node's {p.name!r}"
        default = p.default if isinstance(p.default, (str, list)) else str(p.default)
        if isinstance(default, list):
            assert ast.literal_eval(declared[p.name]) == default, p.name
        else:
            assert declared[p.name] == default, p.name
    # and each is handed to the node, typed
    types = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and n.targets[0].id == "TYPES")
    assert {ast.literal_eval(k) for k in types.keys} == {p.name for p in EVAL_PARAMETERS}


def test_the_campaign_launch_shuts_down_when_eval_node_exits_and_names_no_campaign():
    src = CAMPAIGN.read_text()
    tree = ast.parse(src)
    (handler,) = _calls(tree, "OnProcessExit")
    assert isinstance(_kw(handler, "target_action"), ast.Name)
    assert _kw(handler, "target_action").id == "eval_node"
    assert _calls(_kw(handler, "on_exit"), "Shutdown"), "on_exit does not shut the launch down"
    # the campaign's name comes from the analysis or the given config, never from a file
    # the launch hands over (the packaged campaign.yaml names itself 'robustness')
    assert "campaign.yaml" not in src and "out/robustness" not in src


@pytest.mark.parametrize("text,value", [("1,10", [1, 10]), ("[1, 10]", [1, 10]),
                                        (" 4 ", [4]), ("[0]", [0]), ("", [0])])
def test_the_campaign_launch_takes_gait_ids_comma_separated_or_as_a_yaml_list(text, value):
    from typing import List

    from tensegrity_eval.nodes.eval_node import parse_launch_argument

    assert parse_launch_argument("gaits", text, List[int]) == value


@pytest.mark.parametrize("text,value", [("/w0,/w1", ["/w0", "/w1"]),
                                        ("['/w0', '/w1']", ["/w0", "/w1"]), ("['']", [""])])
def test_the_campaign_launch_takes_namespaces_comma_separated_or_as_a_yaml_list(text, value):
    from typing import List

    from tensegrity_eval.nodes.eval_node import parse_launch_argument

    assert parse_launch_argument("namespaces", text, List[str]) == value


@pytest.mark.parametrize("name,text,kind,msg", [
    ("gaits", "1,x", "List[int]", "gaits:='1,x' is not a list of integers (write 1,10 or "
                                  "'[1, 10]')"),
    ("gaits", "[1, 2.5]", "List[int]", "gaits:='[1, 2.5]' is not a list of integers"),
    ("gaits", "[1, 10", "List[int]", "gaits:='[1, 10' is not a list"),
    ("workers", "two", "int", "workers:='two' is not an integer")])
def test_a_bad_launch_argument_is_refused_naming_it_and_the_forms_it_takes(name, text, kind,
                                                                            msg):
    from typing import List  # noqa: F401 - eval'd below

    from tensegrity_eval.nodes.eval_node import LaunchArgumentError, parse_launch_argument

    with pytest.raises(LaunchArgumentError) as e:
        parse_launch_argument(name, text, eval(kind))
    assert str(e.value).startswith(msg)


def test_the_campaign_launch_converts_every_argument_with_the_eval_nodes_parser():
    tree = ast.parse(CAMPAIGN.read_text())
    (opaque,) = _calls(tree, "OpaqueFunction")
    fn = _kw(opaque, "function").id
    body = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == fn)
    assert _calls(body, "parse_launch_argument")
    assert not _calls(tree, "ParameterValue")  # its YAML conversion refused 1,10
