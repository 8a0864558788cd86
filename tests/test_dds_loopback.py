"""DDS on loopback for real (issue 21, item 9): with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
Fast DDS bound its UDP sockets on 0.0.0.0 and the external address. The shipped profile
(tensegrity_msgs_py/config/fastdds_loopback.xml, applied by tensegrity_msgs_py.dds) binds
every socket that receives DDS traffic to 127.0.0.1; two nodes still talk. Measured from
/proc (what ``ss -uanp`` shows) on real node processes."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tensegrity_msgs_py.dds import (confine_dds_to_loopback, loopback_profile, udp_sockets_of,
                                    wants_loopback)

LOOPBACK = "127.0.0.1"

TALKER = textwrap.dedent("""
    import sys, time
    import tensegrity_msgs_py  # applies the loopback profile (as every entry point does)
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("loopback_talker")
    pub = node.create_publisher(String, "loopback_check", 10)
    print("up", flush=True)
    for i in range(600):
        pub.publish(String(data=f"hello {i}"))
        rclpy.spin_once(node, timeout_sec=0.05)
""")

LISTENER = textwrap.dedent("""
    import tensegrity_msgs_py
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("loopback_listener")
    got = []
    node.create_subscription(String, "loopback_check", lambda m: got.append(m.data), 10)
    import time
    end = time.monotonic() + 25
    while len(got) < 5 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(len(got), got[-1] if got else "", flush=True)
""")


def _rtps_ports(domain: int) -> range:
    """The RTPS well-known ports of a domain (PB 7400 + DG 250 x domain, 250 of them)."""
    return range(7400 + 250 * domain, 7400 + 250 * (domain + 1))


def _ephemeral_low() -> int:
    return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])


def _start_talker(env: dict) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", TALKER], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    assert p.stdout is not None
    for line in p.stdout:  # Fast DDS may log to stdout first
        if line.strip() == "up":
            break
    else:
        raise AssertionError("the talker did not start")
    time.sleep(1.0)  # its transports are open once the participant exists; let it settle
    return p


def _stop(p: subprocess.Popen) -> None:
    p.kill()
    p.wait(10)


def test_the_profile_is_applied_only_where_the_settings_ask_for_localhost(tmp_path):
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert confine_dds_to_loopback(env) == loopback_profile()
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(loopback_profile())
    assert "<address>127.0.0.1</address>" in loopback_profile().read_text()
    mine = tmp_path / "mine.xml"
    for other in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},  # multi-host: off
                  {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "FASTDDS_DEFAULT_PROFILES_FILE": str(mine)},  # the user's own profile
                  {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "FASTRTPS_DEFAULT_PROFILES_FILE": str(mine)},
                  {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):  # not Fast DDS
        before = dict(other)
        assert confine_dds_to_loopback(other) is None
        assert other == before
    assert wants_loopback({"ROS_LOCALHOST_ONLY": "1"})
    assert not wants_loopback({"ROS_LOCALHOST_ONLY": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})


def test_the_suite_and_every_process_it_starts_run_with_the_profile():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    applied = Path(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"])  # the Makefile's or ours
    assert applied.read_bytes() == loopback_profile().read_bytes()


@pytest.mark.ros
def test_without_the_profile_fast_dds_listens_on_every_interface(tmp_path):
    """The fault, reproduced: a user profile without transports (Fast DDS defaults) under
    LOCALHOST binds the domain's RTPS ports on 0.0.0.0."""
    empty = tmp_path / "defaults.xml"
    empty.write_text('<?xml version="1.0"?>\n<dds xmlns="http://www.eprosima.com/XMLSchemas/'
                     'fastRTPS_Profiles"><profiles><participant profile_name="unused">'
                     '<rtps/></participant></profiles></dds>\n')
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(empty)}
    p = _start_talker(env)
    try:
        socks = udp_sockets_of(p.pid)
    finally:
        _stop(p)
    rtps = _rtps_ports(int(os.environ["ROS_DOMAIN_ID"]))
    assert any(a == "0.0.0.0" and port in rtps for a, port in socks), socks


@pytest.mark.ros
def test_a_node_receives_dds_traffic_only_on_loopback_and_two_nodes_still_talk():
    env = dict(os.environ)
    talker = _start_talker(env)
    try:
        socks = udp_sockets_of(talker.pid)
        listener = subprocess.run([sys.executable, "-c", LISTENER], env=env, timeout=60,
                                  capture_output=True, text=True)
        after = udp_sockets_of(talker.pid)
    finally:
        _stop(talker)
    rtps = _rtps_ports(int(os.environ["ROS_DOMAIN_ID"]))
    # every socket on the domain's RTPS ports (the ones discovery and data arrive on)
    listening = [(a, port) for a, port in socks + after if port in rtps]
    assert listening and all(a == LOOPBACK for a, _ in listening), socks
    # off loopback only the two send-only sockets rmw_fastrtps_cpp adds under LOCALHOST
    # (an ephemeral port on 0.0.0.0 and on the external address; docs/reliability.md)
    off = sorted({s for s in socks + after if s[0] != LOOPBACK})
    assert all(port >= _ephemeral_low() for _, port in off), off
    assert len({a for a, _ in off}) <= len(off) <= 1 + len(_external_addresses()), off
    count, last = listener.stdout.split(maxsplit=1)
    assert int(count) >= 5 and last.startswith("hello"), listener.stdout + listener.stderr


def _external_addresses() -> list[str]:
    out = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True).stdout
    return [ln.split()[3].split("/")[0] for ln in out.splitlines()
            if ln.split()[3].split("/")[0] != LOOPBACK]
