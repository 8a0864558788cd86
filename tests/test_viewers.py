"""The shipped RViz config, Foxglove layout and viewer launch file name the frames and
topics the robot has (read as files: no rviz2, Foxglove or launch in the venv)."""
from __future__ import annotations

import ast
import json
from pathlib import Path

import yaml

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.frames import FIXED_FRAME, frame_tree

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "src/tensegrity_sim/config"
TOPICS = {"/" + s.name for s in I.INTERFACES if s.kind == "topic"
          and not s.name.startswith(("/", "~"))} | {"/tf"}


def _values(node, key):
    """Every value of ``key`` anywhere in a YAML/JSON tree."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k == key:
                yield v
            yield from _values(v, key)
    elif isinstance(node, list):
        for v in node:
            yield from _values(v, key)


def test_the_rviz_config_uses_the_fixed_frame_and_the_robots_topics_with_their_qos():
    cfg = yaml.safe_load((CONFIG / "tensegrity.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == FIXED_FRAME == "odom"
    displays = {d["Class"]: d for d in vm["Displays"]}
    markers = displays["rviz_default_plugins/MarkerArray"]["Topic"]
    assert markers["Value"] == "/" + I.MARKERS_TOPIC
    assert markers["Durability Policy"] == "Transient Local"  # markers are latched
    nodes = displays["rviz_default_plugins/PoseArray"]["Topic"]
    assert nodes["Value"] == "/" + I.ROBOT_NODES_TOPIC and nodes["Reliability Policy"] == "Reliable"
    assert "rviz_default_plugins/TF" in displays


def test_the_foxglove_layout_follows_the_fixed_frame_and_shows_only_existing_topics():
    layout = json.loads((CONFIG / "tensegrity.foxglove.json").read_text())
    panel = layout["configById"]["3D!tensegrity"]
    assert panel["followTf"] == FIXED_FRAME
    assert set(panel["topics"]) <= TOPICS
    frames = {k.split(":", 1)[1] for k in panel["transforms"]}
    assert frames <= set(frame_tree())
    for path in _values(layout["configById"], "value"):
        assert path.split(".")[0] in TOPICS
    ids = set(layout["configById"])
    leaves = {v for v in [*_values(layout["layout"], "first"), *_values(layout["layout"],
                                                                        "second")]
              if isinstance(v, str)}
    assert leaves == ids


def test_the_viewer_launch_starts_the_sim_and_rviz_with_the_shipped_config():
    src = (ROOT / "src/tensegrity_sim/launch/view.launch.py").read_text()
    tree = ast.parse(src)
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "id", "") == "Node"]
    pkgs = {next(ast.literal_eval(k.value) for k in n.keywords if k.arg == "package")
            for n in nodes}
    assert pkgs == {"tensegrity_sim", "rviz2"}
    assert "tensegrity.rviz" in src and "tensegrity.foxglove.json" in src
