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
