"""Is the process behind a robot node still alive?

A robot node that this process started is watched through its ``Popen``
(:class:`tensegrity_eval.runtime.graph.SimWorker`). One a user started (``--namespace``) is not
ours, but when it runs on this machine its process can still be found: Fast DDS puts the
host id (bytes 2-3) and the low 16 bits of the process id (bytes 4-5, little-endian) into
the GUID prefix of every endpoint, and rclpy gives the GUIDs of a topic's publishers
(``endpoint_gid``). :func:`watch_robot_process` finds the processes of this machine with
that pid (and a matching host id, taken from one of our own endpoints), so a kill -9 is
seen at the next look (the backend looks every 0.2 s) instead of after the
``stale_after`` timeout (10 s) or the DDS lease (20 s). A watch that cannot find the
process (another host, another middleware's GUID layout) says alive and leaves the
timeout to decide.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


def _state_of(pid: int) -> str | None:
    """The process state letter (``R``, ``S``, ``Z``...) or None when there is no such
    process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[0] if ")" in stat else None


def pids_with_low_bits(low16: int) -> list[int]:
    """Living (not zombie) processes whose pid's low 16 bits are ``low16``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) & 0xFFFF == low16:
            st = _state_of(int(d.name))
            if st is not None and st not in ("Z", "X"):
                out.append(int(d.name))
    return out


@dataclass
class ProcessWatch:
    """The process(es) behind a robot node; ``alive()`` and ``exit_text()`` as
    :class:`tensegrity_eval.runtime.graph.SimWorker` has them (a backend's ``worker``), but it
    cannot be restarted (:meth:`RosBackend.recover` is for workers this process started)."""

    target: str
    pids: list[int] = field(default_factory=list)  #: empty: nothing to watch (alive)

    def alive(self) -> bool:
        if not self.pids:
            return True
        return any(_state_of(p) not in (None, "Z", "X") for p in self.pids)

    def exit_text(self) -> str:
        return (f"process {', '.join(map(str, self.pids))} of {self.target} is gone "
                "(killed or exited)")


def _host_and_pid(gid: bytes) -> tuple[bytes, int] | None:
    if len(gid) < 6 or gid[:2] != b"\x01\x0f":  # eProsima's vendor id: Fast DDS layout
        return None
    return gid[2:4], int.from_bytes(gid[4:6], "little")


def watch_robot_process(node, state_topic: str, node_name: str, namespace: str,
                        own_topic: str) -> ProcessWatch:
    """Watch the local process of ``namespace/node_name``, the publisher of
    ``state_topic``; ``own_topic`` is a topic ``node`` itself publishes (for this host's
    id). An empty watch (always alive) when it cannot be found."""
    target = f"{namespace.rstrip('/')}/{node_name}"
    ns = namespace.rstrip("/") or "/"
    try:
        mine = [i for i in node.get_publishers_info_by_topic(own_topic)
                if i.node_name == node.get_name() and i.node_namespace == node.get_namespace()]
        theirs = [i for i in node.get_publishers_info_by_topic(state_topic)
                  if i.node_name == node_name and i.node_namespace == ns]
    except Exception:  # noqa: BLE001 - a graph query on a shutting-down context
        return ProcessWatch(target)
    own = _host_and_pid(bytes(mine[0].endpoint_gid)) if mine else None
    if own is None or not theirs:
        return ProcessWatch(target)
    pids: set[int] = set()
    for info in theirs:
        hp = _host_and_pid(bytes(info.endpoint_gid))
        if hp is None or hp[0] != own[0]:
            return ProcessWatch(target)  # another machine (or an unknown layout)
        pids.update(p for p in pids_with_low_bits(hp[1]) if p != os.getpid())
    return ProcessWatch(target, sorted(pids))
