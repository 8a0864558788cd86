"""DDS is confined to loopback and to a run-unique domain, for this process and its children."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _suite_setup_from(env: dict[str, str]) -> dict[str, str | None]:
    """The DDS environment the suite's set-up (tests/conftest.py, imported in a fresh
    interpreter) leaves behind when it starts from ``env``, as its child processes see it."""
    probe = ("import json, os, subprocess, sys\n"
             "import conftest\n"
             "keys = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', 'ROS_STATIC_PEERS',\n"
             "        'ROS_LOCALHOST_ONLY', 'FASTRTPS_DEFAULT_PROFILES_FILE')\n"
             "child = 'import json, os; print(json.dumps({k: os.environ.get(k) for k in %r}))' % (keys,)\n"
             "print(subprocess.run([sys.executable, '-c', child], capture_output=True, text=True,\n"
             "                     check=True).stdout)\n")
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT / "tests", env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _hostile_env() -> dict[str, str]:
    """This environment with every setting that would send DDS off this machine."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_DOMAIN_ID", "FASTRTPS_DEFAULT_PROFILES_FILE",
                        "FASTDDS_DEFAULT_PROFILES_FILE")}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", ROS_STATIC_PEERS="192.0.2.1",
               ROS_LOCALHOST_ONLY="0")
    return env


def test_the_suite_confines_dds_to_loopback_whatever_environment_it_starts_in():
    got = _suite_setup_from(_hostile_env())
    assert got["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert got["ROS_STATIC_PEERS"] is None and got["ROS_LOCALHOST_ONLY"] is None
    assert 1 <= int(got["ROS_DOMAIN_ID"]) <= 100  # chosen per run
    assert Path(got["FASTRTPS_DEFAULT_PROFILES_FILE"]).name == "fastdds_loopback.xml"


def test_the_suite_keeps_a_domain_id_the_caller_chose():
    assert _suite_setup_from({**_hostile_env(), "ROS_DOMAIN_ID": "77"})["ROS_DOMAIN_ID"] == "77"


@pytest.mark.ros
def test_the_ros_fixture_context_runs_in_the_runs_domain(ros):
    assert ros.get_default_context().get_domain_id() == int(os.environ["ROS_DOMAIN_ID"])


def test_makefile_and_ci_set_loopback_and_domain():
    for f in ("Makefile", ".ci/run"):
        text = (ROOT / f).read_text()
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE" in text and "LOCALHOST" in text, f
        assert "ROS_DOMAIN_ID" in text, f


def test_make_shell_gives_pip_users_the_venv_the_ament_index_and_loopback_dds(tmp_path):
    """`make shell`: bash with the venv activated, AMENT_PREFIX_PATH holding the venv (so
    ament_index finds the ros-jazzy wheels' share dirs) and LOCALHOST discovery."""
    import shutil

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
