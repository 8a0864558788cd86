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
from typing import Callable  # noqa: E402

import pytest  # noqa: E402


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
