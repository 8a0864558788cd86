"""Replay a trial log: republish its messages on their original topics and timing."""
from __future__ import annotations

import time
from pathlib import Path

from tensegrity_msgs_py.ros import message_class

from .mcaplog import (NAMESPACE_KEY, LogError, channel_types, iter_messages,
                      read_trial_metadata, relative_topic)


def _qos(topic: str):
    """The interface's QoS (a logged topic that is not one of ours: the state QoS)."""
    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py.ros import topic_qos

    try:
        return topic_qos(topic).to_rclpy()
    except I.InterfaceError:
        return I.STATE_QOS.to_rclpy()


def replay_topics(path: str | Path, namespace: str = "") -> dict[str, tuple[str, str]]:
    """Logged topic -> (topic to publish on, the interface name for its QoS).

    A log names its topics fully qualified under the robot's namespace (its metadata);
    ``namespace`` moves them into another one. An old log's relative names are put in
    ``namespace`` (or left relative: the replaying node's namespace). Global topics
    (``/diagnostics``) stay where they are."""
    try:
        recorded = read_trial_metadata(path)[1].get(NAMESPACE_KEY)
    except LogError:
        recorded = None  # not a trial log of ours: names as they are
    out = {}
    for topic in channel_types(path):
        rel = relative_topic(topic, recorded)
        if rel is None:
            out[topic] = (topic, topic)
        elif namespace:
            out[topic] = (f"{namespace.rstrip('/')}/{rel}", rel)
        else:
            out[topic] = (topic, rel)
    return out


def replay(node, path: str | Path, rate: float = 1.0, namespace: str = "",
           delay: float = 1.0) -> int:
    """Publish every message of ``path`` with its original spacing divided by ``rate``
    (``rate`` <= 0: as fast as possible), after ``delay`` seconds that let subscribers
    discover the publishers (as ``ros2 bag play --delay``). ``namespace`` replaces the
    recorded robot namespace (see :func:`replay_topics`). Returns the count published."""
    if not Path(path).exists():
        raise LogError(f"no such trial log: {path}")
    types = channel_types(path)
    pubs = {}
    for topic, (name, spec_name) in replay_topics(path, namespace).items():
        pubs[topic] = node.create_publisher(message_class(types[topic]), name, _qos(spec_name))
    time.sleep(max(0.0, delay))
    t_log0: int | None = None
    wall0 = 0.0
    n = 0
    for topic, type_name, data, log_ns, _ in iter_messages(path):
        if t_log0 is None:
            t_log0, wall0 = log_ns, time.monotonic()
        if rate > 0:
            delay = (log_ns - t_log0) * 1e-9 / rate - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        pubs[topic].publish(data)  # CDR bytes as logged
        n += 1
    return n
