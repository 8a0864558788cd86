"""rclpy helpers that wire a node to the interfaces by name: the message type and the
QoS come from :data:`tensegrity_msgs_py.interfaces.INTERFACES`, nowhere else."""
from __future__ import annotations

import importlib
from typing import Any, Callable

from .interfaces import (INTERFACES, ROBOT_STATE_TOPIC, ROBOT_STATE_TOPICS, InterfaceError,
                         InterfaceSpec, QosSpec)


def interface(name: str) -> InterfaceSpec:
    for spec in INTERFACES:
        if spec.name == name:
            return spec
    raise InterfaceError(f"no interface named {name!r}")


def topic_qos(name: str) -> QosSpec:
    """The QoS of topic ``name`` (services have none: InterfaceError)."""
    spec = interface(name)
    if spec.qos is None:
        raise InterfaceError(f"{name!r} is a {spec.kind}, not a topic: it has no QoS")
    return spec.qos


def message_class(type_name: str):
    """``"sensor_msgs/msg/JointState"`` -> the rclpy message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def quiet_publisher_events():
    """Publisher event callbacks without rclpy's defaults, for publishers on a per-step
    path. rclpy gives every publisher two default handlers (incompatible QoS, incompatible
    type) that only log a warning; each is a waitable that every executor spin adds to
    its wait set and polls, the largest share of a spin's cost in a node with a dozen
    publishers. The subscriber's side keeps its own handlers, so a mismatch is still
    reported, by the node that subscribes."""
    from rclpy.event_handler import PublisherEventCallbacks

    return PublisherEventCallbacks(use_default_callbacks=False)


def create_publisher(node, name: str, **kwargs: Any):
    spec = interface(name)
    return node.create_publisher(message_class(spec.type), name, topic_qos(name).to_rclpy(),
                                 **kwargs)


def create_subscription(node, name: str, callback: Callable, **kwargs: Any):
    spec = interface(name)
    return node.create_subscription(message_class(spec.type), name, callback,
                                    topic_qos(name).to_rclpy(), **kwargs)


class RobotStatePublisher:
    """Publishes a :class:`~tensegrity_msgs_py.interfaces.RobotState` on ``robot_state``
    (the lossless DiagnosticArray) and, with the same stamp, on the typed topics
    ``robot_nodes`` / ``robot_centroid`` / ``robot_face`` (see interfaces)."""

    def __init__(self, node):
        self._pubs = {t: create_publisher(node, t) for t in ROBOT_STATE_TOPICS}

    def publish(self, state) -> None:
        from .conversions import robot_state_to_msg, robot_state_typed

        self._pubs[ROBOT_STATE_TOPIC].publish(robot_state_to_msg(state))
        for topic, msg in robot_state_typed(state).items():
            self._pubs[topic].publish(msg)
