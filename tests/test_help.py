"""``--help`` on every executable the packages install prints its usage and starts
nothing: no rclpy context (so no node, no DDS participant), no file, no directory.

Each console script is run as ``ros2 run`` runs it (the script in ``lib/<package>/``,
found from the installed entry points), in an empty current directory, with ``ROS_HOME``
pointing at a directory that does not exist yet: ``rclpy.init`` creates its log
directory there, so a run that initialised rclpy leaves it behind (the control below
shows it does).
"""
from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import distribution
from pathlib import Path

import pytest

PACKAGES = ("tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw", "tensegrity_eval")
LIB = Path(sys.prefix) / "lib"


def _scripts() -> list[tuple[str, str]]:
    out = []
    for pkg in PACKAGES:
        for ep in distribution(pkg).entry_points:
            if ep.group == "console_scripts":
                out.append((pkg, ep.name))
    return sorted(out)


SCRIPTS = _scripts()


def _run(cmd: list[str], cwd: Path) -> tuple[subprocess.CompletedProcess, Path]:
    ros_home = cwd.parent / f"ros_home_{cwd.name}"
    env = dict(os.environ, ROS_HOME=str(ros_home))
    env.pop("ROS_LOG_DIR", None)
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    return r, ros_home


def test_every_package_installs_the_executables_the_docs_name():
    names = {name for _, name in SCRIPTS}
    assert {"sim_node", "hw_node", "stm32_emulator", "eval_node", "navigator",
            "tensegrity-eval", "tensegrity-describe"} <= names


@pytest.mark.parametrize("pkg,name", SCRIPTS, ids=[n for _, n in SCRIPTS])
@pytest.mark.slow
def test_help_prints_usage_and_starts_no_node_and_writes_nothing(pkg, name, tmp_path):
    script = LIB / pkg / name
    if not script.exists():  # pip install without the setup.cfg script_dir (not ours)
        pytest.skip(f"{script} not installed")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    r, ros_home = _run([str(script), "--help"], cwd)
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout.lower()
    assert "Traceback" not in r.stderr
    assert list(cwd.iterdir()) == [], "--help wrote into the current directory"
    assert not ros_home.exists(), "--help initialised rclpy (it created ROS_HOME/log)"


def test_the_no_node_check_sees_a_process_that_initialises_rclpy(tmp_path):
    """The control: the ROS_HOME check above can fail."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    r, ros_home = _run([sys.executable, "-c", "import rclpy; rclpy.init(); rclpy.shutdown()"],
                       cwd)
    assert r.returncode == 0, r.stderr
    assert ros_home.exists()


@pytest.mark.slow
def test_eval_node_help_lists_every_parameter_with_its_default():
    from tensegrity_eval.nodes.eval_node import EVAL_PARAMETERS

    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.nodes.eval_node", "--help"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for p in EVAL_PARAMETERS:
        assert f"  {p.name} = {p.default!r}" in r.stdout
    assert "one of robustness, sensitivity" in r.stdout
