"""rclpy helpers that wire a node to the interfaces by name: the message type and the
QoS come from :data:`tensegrity_msgs_py.interfaces.INTERFACES`, nowhere else."""
from __future__ import annotations

import importlib
from typing import Any, Callable

from .interfaces import INTERFACES, InterfaceError, InterfaceSpec


def interface(name: str) -> InterfaceSpec:
    for spec in INTERFACES:
        if spec.name == name:
            return spec
    raise InterfaceError(f"no interface named {name!r}")


def message_class(type_name: str):
    """``"sensor_msgs/msg/JointState"`` -> the rclpy message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def create_publisher(node, name: str, **kwargs: Any):
    spec = interface(name)
    return node.create_publisher(message_class(spec.type), name, spec.qos.to_rclpy(), **kwargs)


def create_subscription(node, name: str, callback: Callable, **kwargs: Any):
    spec = interface(name)
    return node.create_subscription(message_class(spec.type), name, callback,
                                    spec.qos.to_rclpy(), **kwargs)
