"""Replay a trial log: republish its messages on their original topics and timing."""
from __future__ import annotations

import time
from pathlib import Path

from tensegrity_msgs_py.ros import message_class

from .mcaplog import LogError, channel_types, iter_messages

def _qos(topic: str):
    """The interface's QoS (a logged topic that is not one of ours: the state QoS)."""
    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py.ros import interface

    try:
        return interface(topic).qos.to_rclpy()
    except I.InterfaceError:
        return I.STATE_QOS.to_rclpy()


def replay(node, path: str | Path, rate: float = 1.0, namespace: str = "",
           delay: float = 1.0) -> int:
    """Publish every message of ``path`` with its original spacing divided by ``rate``
    (``rate`` <= 0: as fast as possible), after ``delay`` seconds that let subscribers
    discover the publishers (as ``ros2 bag play --delay``). Returns the count published."""
    if not Path(path).exists():
        raise LogError(f"no such trial log: {path}")

    def resolved(topic: str) -> str:
        return topic if topic.startswith("/") or not namespace else f"{namespace.rstrip('/')}/{topic}"

    pubs = {}
    for topic, type_name in channel_types(path).items():
        pubs[resolved(topic)] = node.create_publisher(message_class(type_name), resolved(topic),
                                                      _qos(topic))
    time.sleep(max(0.0, delay))
    t_log0 = wall0 = None
    n = 0
    for topic, type_name, data, log_ns, _ in iter_messages(path):
        name = resolved(topic)
        if t_log0 is None:
            t_log0, wall0 = log_ns, time.monotonic()
        if rate > 0:
            delay = (log_ns - t_log0) * 1e-9 / rate - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        pubs[name].publish(data)  # CDR bytes as logged
        n += 1
    return n
