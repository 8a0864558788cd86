"""Replay a trial log: republish its messages on their original topics and timing."""
from __future__ import annotations

import time
from pathlib import Path

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.ros import message_class, topic_qos

from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.mcaplog import (NAMESPACE_KEY, channel_types, iter_messages,
                                          read_trial_metadata, relative_topic)


def _qos(topic: str):
    """The interface's QoS (a logged topic that is not one of ours: the state QoS)."""
    try:
        return topic_qos(topic).to_rclpy()
    except I.InterfaceError:
        return I.STATE_QOS.to_rclpy()


def replay_topics(path: str | Path, namespace: str = "") -> dict[str, tuple[str, str]]:
    """Logged topic -> (topic to publish on, the interface name for its QoS).

    A log names the robot's topics canonically (``/actuator_state``): they are replayed
    there, or in ``namespace``. Older logs named them fully qualified under the robot's
    namespace (their metadata), replayed there or in ``namespace``; the oldest had
    relative names, put in ``namespace`` (or left relative: the replaying node's
    namespace). Global topics (``/diagnostics``, ``/tf``) stay where they are."""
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


class NoSubscriberError(LogError):
    """A topic the replay was told to wait for got no subscriber in time."""


def _wait_for_subscribers(pubs: dict, topics: tuple[str, ...], timeout: float) -> None:
    """Block until each of ``topics`` (logged names) has a matched subscription, as
    ``ros2 topic pub --wait-matching-subscriptions``: with volatile QoS a message sent
    before the match is lost, and discovery time depends on the machine's load."""
    unknown = [t for t in topics if t not in pubs]
    if unknown:
        raise LogError(f"cannot wait for {', '.join(unknown)}: not a replayed topic of this "
                       f"log (replayed: {', '.join(sorted(pubs))})")
    deadline = time.monotonic() + timeout
    while True:
        waiting = [t for t in topics if pubs[t].get_subscription_count() < 1]
        if not waiting:
            return
        if time.monotonic() >= deadline:
            raise NoSubscriberError(f"no subscriber matched {', '.join(waiting)} within "
                                    f"{timeout:g} s; nothing was published")
        time.sleep(0.05)


def replay(node, path: str | Path, rate: float = 1.0, namespace: str = "",
           delay: float = 1.0, wait_for: tuple[str, ...] = (),
           wait_timeout: float = 30.0) -> int:
    """Publish every message of ``path`` with its original spacing divided by ``rate``
    (``rate`` <= 0: as fast as possible), after ``delay`` seconds that let subscribers
    discover the publishers (as ``ros2 bag play --delay``). ``wait_for`` names logged
    topics (``/actuator_state``) that must each have a matched subscriber first, for up
    to ``wait_timeout`` seconds (else NoSubscriberError, nothing published); ``delay``
    then runs after the match. ``namespace`` replaces the recorded robot namespace (see
    :func:`replay_topics`). Returns the count published. A damaged (truncated, corrupt)
    file raises LogError naming it: before the first message, or, for damage further on,
    saying how many messages were published."""
    if not Path(path).exists():
        raise LogError(f"no such trial log: {path}")
    types = channel_types(path)
    pubs = {}
    for topic, (name, spec_name) in replay_topics(path, namespace).items():
        try:
            cls = message_class(types[topic])
        except (ImportError, AttributeError):
            # e.g. /tf: tf2_msgs has no pip wheel, so rclpy cannot publish it here (a
            # bag player on a full ROS install, or Foxglove, shows it from the file)
            node.get_logger().warning(f"not replayed: {topic} ({types[topic]} is not "
                                      "installed)")
            continue
        pubs[topic] = node.create_publisher(cls, name, _qos(spec_name))
    _wait_for_subscribers(pubs, tuple(wait_for), wait_timeout)
    time.sleep(max(0.0, delay))
    t_log0: int | None = None
    wall0 = 0.0
    n = 0
    messages = iter_messages(path)
    while True:
        try:
            item = next(messages, None)
        except LogError as e:  # damage past the messages published so far
            raise LogError(f"{e}; {n} message(s) were published before it") from None
        if item is None:
            break
        topic, _type_name, data, log_ns, _ = item
        if t_log0 is None:
            t_log0, wall0 = log_ns, time.monotonic()
        if rate > 0:
            delay = (log_ns - t_log0) * 1e-9 / rate - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        if topic not in pubs:
            continue
        pubs[topic].publish(data)  # CDR bytes as logged
        n += 1
    return n
