"""The README and docs tables are the code's tables (regenerate with `make docs`)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tensegrity_msgs_py.describe import FILES, TABLES, generated_blocks

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("path,names", [("README.md", {"interfaces", "parameters"}),
                                        ("docs/robot.md", {"faces"}),
                                        ("docs/simulation.md", {"sim_settings", "physics_engines"}),
                                        ("docs/hardware.md", {"hw_parameters"}),
                                        ("docs/campaign.md", {"analyses",
                                                              "campaign_settings",
                                                              "eval_parameters",
                                                              "campaign_executors"}),
                                        ("docs/navigation.md", {"navigator_parameters",
                                                                "objectives"})])
def test_generated_tables_match_the_code(path, names):
    blocks = generated_blocks((ROOT / path).read_text())
    assert set(blocks) == names
    for name, content in blocks.items():
        assert content == TABLES[name](), f"{path}: run `make docs` to refresh the {name} table"


@pytest.mark.parametrize("path", ["src/tensegrity_sim/config/sim.yaml",
                                  "src/tensegrity_eval/config/campaign.yaml"])
def test_the_shipped_config_files_are_generated_from_the_settings_tables(path):
    assert (ROOT / path).read_text() == FILES[Path(path).name](), f"run `make docs` ({path})"


def test_readme_gives_the_two_setup_commands_and_the_ros_path():
    text = (ROOT / "README.md").read_text()
    for needle in ("make run", "make test", "colcon build --symlink-install",
                   "source install/setup.bash", "ros2 run tensegrity_sim sim_node",
                   "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"):
        assert needle in text


def test_ci_calls_the_readme_test_command():
    assert "make test" in (ROOT / ".ci" / "run").read_text()
