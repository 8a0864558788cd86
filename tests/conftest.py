"""Test-suite set-up. DDS stays on this machine, in a domain unique to this run.

This runs before any test module imports rclpy: every ROS participant the suite
creates (in-process or in a subprocess, which inherits the environment) discovers only
peers on loopback, in a ROS_DOMAIN_ID no other run on this machine uses.
"""
from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated switch; the range above rules
if "ROS_DOMAIN_ID" not in os.environ:  # `make test` / .ci/run already chose one
    os.environ["ROS_DOMAIN_ID"] = str(os.getpid() % 100 + 1)
os.environ.setdefault("PYTHONUNBUFFERED", "1")
# ... and Fast DDS bound to 127.0.0.1 (the shipped profile, unless one is set): see
# tensegrity_msgs_py.dds (importing the package applies it; said here for the suite)
from tensegrity_msgs_py.dds import confine_dds_to_loopback

confine_dds_to_loopback()

import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import pytest  # noqa: E402


#: The suite's markers (`make test-fast` deselects both: ``-m "not ros and not slow"``).
MARKERS = {
    "ros": "starts ROS 2 nodes / DDS participants (real rclpy over loopback)",
    "slow": "heavy: a whole campaign, a colcon build, mypy, a Dask cluster, the firmware "
            "under QEMU, a long hardware scenario, a subprocess that imports the whole "
            "stack, or many twin trials (seconds of CPU or more each)",
}


def pytest_configure(config):
    for name, what in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {what}")


@pytest.fixture(scope="module")
def ros():
    """An initialised rclpy context for the module; yields the rclpy module."""
    import rclpy

    rclpy.init()
    yield rclpy
    rclpy.shutdown()


def spin_until(node, predicate: Callable[[], bool], timeout: float = 10.0,
               executor=None) -> bool:
    """Spin ``node`` until ``predicate()`` is true or ``timeout`` wall seconds pass."""
    import rclpy

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if executor is not None:
            executor.spin_once(timeout_sec=0.02)
        else:
            rclpy.spin_once(node, timeout_sec=0.02)
        if predicate():
            return True
    return predicate()


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 160 KiB tmpfs mounted at ``tmp_path/small`` (a disk that fills up after a few
    trial logs); skipped where mounting needs a root this run does not have."""
    import subprocess

    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)])


@pytest.fixture()
def hw(ros, request):
    """The firmware emulator (with IMU) on a pty and an hw node on it in a namespace of
    its own; yields (a SimClient of the node, the emulator process, the node process).
    Indirect parametrisation adds emulator arguments."""
    from hwtools import start_emulator, start_hw_node
    from simclient import SimClient, stop_process

    args = getattr(request, "param", ())
    proc, path = start_emulator("--imu", *args)
    ns = f"/hw{os.getpid() % 1000}_{abs(hash(args)) % 1000}"
    node = start_hw_node(ns, path, "stale_timeout:=0.3")
    client = SimClient(ros, ns, name="hw_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 5, 30), stop_process(node)
        yield client, proc, node
    finally:
        client.close()
        stop_process(node)
        if proc.poll() is None:
            proc.terminate()
            proc.wait(5)


#: The small campaign the determinism and engine tests run: 2 gaits x 3 samples (a
#: failure, a success of each gait type and an infeasible sample).
SMALL_CAMPAIGN = {"samples": 3, "gaits": [1, 10]}


def run_robustness(out: Path, engine: str, overrides: dict) -> Path:
    """Run the robustness campaign with config ``overrides`` into ``out`` on ``engine``
    ("graph": sim nodes through the ROS graph; "local", "dask": in-process); returns
    ``out``."""
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.runtime.executors import run_executor
    from tensegrity_eval.runtime.graph import run_campaign

    config = load_config("robustness", overrides=overrides)
    if engine == "graph":
        run_campaign(config, out, progress=False)
    else:
        run_executor(config, out, engine, progress=False)
    return out


def run_small_campaign(out: Path, engine: str, workers: int, physics: str | None = None) -> Path:
    """Run :data:`SMALL_CAMPAIGN` into ``out`` on ``engine`` (:func:`run_robustness`) with
    ``workers`` and ``physics`` (None: the config's default); returns ``out``."""
    overrides = {**SMALL_CAMPAIGN, "workers": workers}
    if physics is not None:
        overrides["physics"] = physics
    return run_robustness(out, engine, overrides)


@pytest.fixture(scope="module")
def model():
    """The navigation tests' transition model: two gaits, TC-6 -> TO-11 (downhill) and
    TO-5 -> TC-1, with the responses the twin gives them at the design point (measured at
    slope direction 0 and used for all four directions: enough for a short run)."""
    import math

    from tensegrity_eval.trial.gait import Gait
    from tensegrity_eval.planning.model import GaitResponse, TransitionModel
    from tensegrity_eval.planning.measure import response_trial
    from tensegrity_msgs_py import parameters as P

    dirs = (0.0, math.pi / 2, math.pi, -math.pi / 2)
    # actuations that roll at the design point (found by the gait search)
    roll_tc = (0.056, 0.0, 0.0, -0.044, 0.0, -0.044)  # TC-6 -> TO-11, downhill
    roll_to = (0.0, 0.0259, -0.0395, 0.0517, 0.0, 0.0)  # TO-5 -> TC-1
    rs = []
    for gid, start, target, delta in ((101, "TC-6", "TO-11", roll_tc), (102, "TO-5", "TC-1", roll_to)):
        g = Gait(gid, start, target, delta)
        out, face, dx, dy, yaw = response_trial((g, 0.0, P.design_values()))
        assert out == "success" and face == target
        rs.append(GaitResponse(g, dirs, (0.9,) * 4, ((0.8, 1.0),) * 4, ((dx, dy),) * 4,
                               (yaw,) * 4, ({},) * 4, (1,) * 4))
    return TransitionModel(rs, P.design_values()["slope"])
