"""Replay a trial log: republish its messages on their original topics and timing."""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from .mcaplog import LogError, channel_types, iter_messages

def _msg_class(type_name: str):
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _qos(topic: str):
    from tensegrity_msgs_py import interfaces as I

    spec = next((s for s in I.INTERFACES if s.name == topic and s.qos is not None), None)
    return (spec.qos if spec is not None else I.STATE_QOS).to_rclpy()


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
        pubs[resolved(topic)] = node.create_publisher(_msg_class(type_name), resolved(topic),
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
