"""DDS confined to loopback where the project's settings say so.

``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` limits whom Fast DDS *discovers*; it does not
limit where it *listens*: measured on Jazzy (Fast DDS 2.14), a node's UDP sockets are
bound on 0.0.0.0 (the domain's RTPS ports) and on the machine's external address, and
accept unicast from the network. The shipped profile
``share/tensegrity_msgs_py/config/fastdds_loopback.xml`` replaces the builtin transports
by UDPv4 whitelisted to 127.0.0.1 plus shared memory; :func:`confine_dds_to_loopback`
points Fast DDS at it (``FASTRTPS_DEFAULT_PROFILES_FILE``) when

* the discovery range is LOCALHOST (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, or the
  deprecated ``ROS_LOCALHOST_ONLY=1`` with no range set),
* the middleware is Fast DDS (``RMW_IMPLEMENTATION`` unset or ``rmw_fastrtps_cpp`` /
  ``rmw_fastrtps_dynamic_cpp``), and
* the user set no profile file of their own (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
  ``FASTDDS_DEFAULT_PROFILES_FILE``): theirs is never replaced.

It must run before the process's first DDS participant (rclpy creates it with the first
node); ``tensegrity_msgs_py`` calls it on import, so every entry point of the project
(and every process they start, which inherits the environment) has it. Multi-host use:
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (or your own profile file) and nothing here
applies.

What stays outside the profile's reach: under LOCALHOST, ``rmw_fastrtps_cpp`` itself
appends a UDPv4 transport without a whitelist to the participant (after the profile is
read; no XML setting removes it). Its receive sockets cannot bind (the whitelisted
transport holds the ports) and it opens two *send-only* sockets (an ephemeral port on
0.0.0.0 and one on the external address) that Fast DDS never reads from; all sockets
that receive DDS traffic are on 127.0.0.1 (:func:`udp_sockets_of`, tested).
"""
from __future__ import annotations

import os
import socket
import struct
from pathlib import Path
from typing import MutableMapping

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
FAST_DDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
PROFILE_NAME = "fastdds_loopback.xml"


def loopback_profile() -> Path:
    """The shipped profile: the package's share dir (colcon, pip) or the source tree."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config" / PROFILE_NAME]  # source tree / editable install
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory("tensegrity_msgs_py"))
                          / "config" / PROFILE_NAME)
    except Exception:  # noqa: BLE001 - not on an ament index (plain pip): the source path
        pass
    for c in candidates:
        if c.is_file():
            return c
    return candidates[-1]


def wants_loopback(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Do these settings ask for DDS on this machine only (see the module text)?"""
    rng = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper()
    if rng:
        return rng == "LOCALHOST"
    return environ.get("ROS_LOCALHOST_ONLY", "").strip() == "1"


def confine_dds_to_loopback(environ: MutableMapping[str, str] = os.environ) -> Path | None:
    """Point Fast DDS at the loopback profile when the settings ask for LOCALHOST and the
    user has no profile file; returns the profile applied (None: nothing changed)."""
    if not wants_loopback(environ):
        return None
    if environ.get("RMW_IMPLEMENTATION", "").strip() not in FAST_DDS_RMWS:
        return None
    if any(environ.get(v) for v in PROFILE_VARS):
        return None
    path = loopback_profile()
    if not path.is_file():
        return None
    environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    return path


def udp_sockets_of(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every UDP socket (IPv4 and IPv6) process ``pid`` holds,
    from /proc (what ``ss -uanp`` shows for it)."""
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, family in (("/proc/net/udp", socket.AF_INET), ("/proc/net/udp6", socket.AF_INET6)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[9] not in inodes:
                continue
            hexip, hexport = f[1].split(":")
            raw = bytes.fromhex(hexip)
            if family == socket.AF_INET:
                addr = socket.inet_ntop(family, struct.pack("<I", int(hexip, 16)))
            else:
                addr = socket.inet_ntop(family, b"".join(raw[i:i + 4][::-1]
                                                         for i in range(0, 16, 4)))
            out.append((addr, int(hexport, 16)))
    return sorted(out)
