"""DDS is confined to loopback and to a run-unique domain, for this process and its children."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_discovery_range_is_localhost():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_domain_id_is_set_and_valid():
    domain = int(os.environ["ROS_DOMAIN_ID"])
    assert 1 <= domain <= 101


def test_child_processes_inherit_the_loopback_setting():
    out = subprocess.run([sys.executable, "-c",
                          "import os; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], "
                          "os.environ['ROS_DOMAIN_ID'])"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["LOCALHOST", os.environ["ROS_DOMAIN_ID"]]


def test_rclpy_context_starts_under_the_loopback_setting(ros):
    node = ros.create_node("env_probe")
    try:
        # rcl reads the range at init; the node exists in our domain
        assert node.get_name() == "env_probe"
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    finally:
        node.destroy_node()


def test_makefile_and_ci_set_loopback_and_domain():
    for f in ("Makefile", ".ci/run"):
        text = (ROOT / f).read_text()
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE" in text and "LOCALHOST" in text, f
        assert "ROS_DOMAIN_ID" in text, f


def test_make_shell_gives_pip_users_the_venv_the_ament_index_and_loopback_dds(tmp_path):
    """`make shell`: bash with the venv activated, AMENT_PREFIX_PATH holding the venv (so
    ament_index finds the ros-jazzy wheels' share dirs) and LOCALHOST discovery."""
    import json
    import shutil

    import pytest

    venv = Path(sys.prefix)
    stamp = venv / ".installed"
    if shutil.which("make") is None or not (venv / "bin" / "activate").exists() \
            or not stamp.exists():
        pytest.skip("needs make and the venv `make venv` installs")
    probe = ("import json, os, sys; from ament_index_python.packages import "
             "get_package_share_directory as share; print(json.dumps([sys.prefix, "
             "os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], os.environ['ROS_DOMAIN_ID'], "
             "os.environ['AMENT_PREFIX_PATH'], share('rclpy')]))")
    # the range must come from `make shell` itself (nothing here starts DDS)
    env = {k: v for k, v in os.environ.items()
           if k not in ("AMENT_PREFIX_PATH", "VIRTUAL_ENV", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    env.update(HOME=str(tmp_path), ROS_DOMAIN_ID="77")
    # -o: the venv counts as installed (never reinstalled from this test)
    r = subprocess.run(["make", "-s", "-o", str(stamp), f"VENV={venv}", "shell"],
                       input=f'python -c "{probe}"\nexit\n', cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    prefix, discovery, domain, ament, rclpy_share = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(prefix) == venv
    assert discovery == "LOCALHOST" and domain == "77"
    assert ament.split(os.pathsep)[0] == str(venv)
    assert Path(rclpy_share) == venv / "share" / "rclpy"
