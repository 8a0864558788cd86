"""The colcon workspace builds and `ros2 run` would find every executable."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw", "tensegrity_eval")
EXECUTABLES = {"tensegrity_sim": ["sim_node"], "tensegrity_eval": ["tensegrity-eval", "eval_node"],
               "tensegrity_msgs_py": ["tensegrity-describe"],
               "tensegrity_hw": ["hw_node", "stm32_emulator"]}


@pytest.fixture(scope="module")
def built_workspace(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("ws")
    shutil.copytree(ROOT / "ros2_ws" / "src", tmp / "ros2_ws" / "src", symlinks=True)
    shutil.copytree(ROOT / "src", tmp / "src", ignore=shutil.ignore_patterns("*.egg-info",
                                                                             "__pycache__"))
    colcon = Path(sys.executable).parent / "colcon"
    out = subprocess.run([str(colcon), "build", "--symlink-install"], cwd=tmp / "ros2_ws",
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    return tmp / "ros2_ws"


def test_workspace_src_links_to_the_packages():
    for p in PACKAGES:
        link = ROOT / "ros2_ws" / "src" / p
        assert link.is_symlink() and link.resolve() == (ROOT / "src" / p).resolve()


def test_every_package_is_ament_python_format_3_with_a_maintainer_email():
    import xml.etree.ElementTree as ET

    for p in PACKAGES:
        root = ET.parse(ROOT / "src" / p / "package.xml").getroot()
        assert root.get("format") == "3"
        assert "@" in root.find("maintainer").get("email")
        assert root.find("export/build_type").text == "ament_python"
        assert (ROOT / "src" / p / "resource" / p).exists()
        cfg = (ROOT / "src" / p / "setup.cfg").read_text()
        assert f"script_dir=$base/lib/{p}" in cfg and f"install_scripts=$base/lib/{p}" in cfg


def test_colcon_installs_each_executable_where_ros2_run_looks(built_workspace):
    for pkg, exes in EXECUTABLES.items():
        for exe in exes:
            path = built_workspace / "install" / pkg / "lib" / pkg / exe
            assert path.exists() and os.access(path, os.X_OK), path


def test_launch_and_config_are_installed_under_share(built_workspace):
    for pkg, launch, config in (("tensegrity_sim", "sim.launch.py", "sim.yaml"),
                                ("tensegrity_eval", "campaign.launch.py", "gaits.json")):
        share = built_workspace / "install" / pkg / "share" / pkg
        assert (share / "launch" / launch).exists()
        assert (share / "config" / config).exists()
        assert (share / "package.xml").exists()


def test_ament_index_resolves_every_package_after_sourcing_setup(built_workspace):
    script = built_workspace / "probe.py"
    script.write_text("from ament_index_python.packages import get_package_prefix as p\n"
                      f"for n in {PACKAGES!r}: print(n, p(n))\n")
    out = subprocess.run(["bash", "-c", f". install/setup.sh && {sys.executable} {script}"],
                         cwd=built_workspace, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    prefixes = dict(line.split() for line in out.stdout.splitlines())
    for n in PACKAGES:
        assert Path(prefixes[n]) == built_workspace / "install" / n


def test_the_installed_sim_node_starts_from_the_workspace(built_workspace):
    exe = built_workspace / "install" / "tensegrity_sim" / "lib" / "tensegrity_sim" / "sim_node"
    out = subprocess.run(["bash", "-c", f". install/setup.sh && {exe} --ros-args -p "
                          "tendon_stiffness:=-1.0"], cwd=built_workspace, capture_output=True,
                         text=True, timeout=120)
    # a broken parameter makes it exit at once, with the reason
    assert out.returncode == 2
    assert "tendon_stiffness" in out.stderr and "outside the valid range" in out.stderr
