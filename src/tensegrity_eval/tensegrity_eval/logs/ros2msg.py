"""ROS 2 message definitions and CDR for the trial logs: the ros2msg schema of a message
type (its .msg text and its dependencies', from the installed share directories), its
RIHS01 type hash, a message's CDR bytes (encoded by rosbags from the rclpy message, the
same bytes as rclpy's serializer), and rosbag2's QoS metadata of a channel.
"""
from __future__ import annotations

import copy
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

from tensegrity_msgs_py.interfaces import QosSpec

from tensegrity_eval.logs.errors import LogError


#: Message definitions no installed package ships (tf2_msgs has no pip wheel); the
#: text is upstream's (tf2_msgs/msg/TFMessage.msg).
_BUILTIN_MSGS = {("tf2_msgs", "TFMessage"): "geometry_msgs/TransformStamped[] transforms\n"}


_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}


_SEP = "=" * 80


def _share_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    dirs.append(Path(sys.prefix) / "share")
    return dirs


@lru_cache(maxsize=None)
def _msg_text(pkg: str, name: str) -> str:
    for d in _share_dirs():
        f = d / pkg / "msg" / f"{name}.msg"
        if f.exists():
            return f.read_text()
    if (pkg, name) in _BUILTIN_MSGS:
        return _BUILTIN_MSGS[(pkg, name)]
    raise LogError(f"message definition {pkg}/msg/{name}.msg not found")


def _deps(pkg: str, text: str) -> list[tuple[str, str]]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:  # blank, or a constant definition
            continue
        ftype = line.split()[0]
        base = re.sub(r"\[.*\]$", "", ftype)
        base = re.sub(r"<=\d+$", "", base)
        if base in _PRIMITIVES:
            continue
        if "/" in base:
            p, n = base.split("/", 1)
            n = n.split("/")[-1]
        else:
            p, n = pkg, base
        out.append((p, n))
    return out


@lru_cache(maxsize=None)
def ros2msg_schema(msg_type: str) -> str:
    """Full ros2msg definition of ``pkg/msg/Name`` with its dependencies appended, in the
    concatenated form rosbag2 writes (``====`` separators, ``MSG: pkg/Name`` headers)."""
    pkg, _, name = msg_type.split("/")
    main = _msg_text(pkg, name)
    seen: list[tuple[str, str]] = []
    stack = _deps(pkg, main)
    while stack:
        dep = stack.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        stack.extend(_deps(dep[0], _msg_text(*dep)))
    parts = [main.rstrip("\n")]
    for p, n in seen:
        parts.append(f"{_SEP}\nMSG: {p}/{n}\n{_msg_text(p, n).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@lru_cache(maxsize=1)
def typestore():
    # rosbags' ROS 2 Jazzy types: a CDR codec generated per message type, pinned in
    # constraints.txt; also the independent reader the tests check logs with
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def cdr_bytes(msg, msg_type: str) -> bytes:
    """The CDR of an rclpy message as it travels between nodes: little-endian CDR with
    its encapsulation header, the payload padded with zeros to a multiple of 4 bytes
    (as Fast DDS sends it). Deterministic: alignment padding is zero (DDS, and rclpy's
    ``serialize_message``, leave it uninitialised, so a received message may differ
    there and only there), so strict readers (rosbags) accept it and two logs of the
    same trial are byte-identical. Encoded by rosbags' generated codec from the
    message's fields (:func:`_to_rosbags`): byte-identical to rclpy's C serialiser
    normalised by a decode and encode, and to mcap-ros2-support's pure-Python encoder
    (both tested), at about half the first's cost (measured per message: markers 1410
    -> 785 us, robot_state 368 -> 154 us; a trial logs three states per look)."""
    out = bytes(typestore().serialize_cdr(_to_rosbags(msg_type)(msg), msg_type,
                                           little_endian=True))
    return out + b"\0" * ((-len(out)) % 4)


def rclpy_cdr_bytes(msg, msg_type: str) -> bytes:
    """:func:`cdr_bytes` the long way: rclpy's C serialiser (what a node sends),
    normalised by rosbags' generated decoder and encoder (zero padding). The reference
    :func:`cdr_bytes` is tested against."""
    from rclpy.serialization import serialize_message

    store = typestore()
    raw = memoryview(serialize_message(msg))
    if bytes(raw[:2]) != b"\x00\x01":  # CDR_LE, what rmw_fastrtps writes on this host
        raise LogError(f"{msg_type}: rclpy serialised it as encapsulation {bytes(raw[:2]).hex()}")
    # the generated decoder itself: rclpy may append bytes after the payload (seen for
    # JointState), which TypeStore.deserialize_cdr refuses; the payload ends where the
    # decoder stops
    msgdef = store.get_msgdef(msg_type)
    message, _ = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, store)
    out = bytes(store.serialize_cdr(message, msg_type, little_endian=True))
    return out + b"\0" * ((-len(out)) % 4)


#: rosbags' numeric base types as numpy dtypes (its encoder writes sequences of them
#: from numpy arrays)
_DTYPES = {"bool": "bool", "byte": "uint8", "char": "uint8", "int8": "int8", "uint8": "uint8",
           "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8",
           "uint64": "<u8", "float32": "<f4", "float64": "<f8"}


def _octet(v) -> int:
    return v if isinstance(v, int) else ord(v)


def _byte(v) -> int:
    """An rclpy ``byte`` (a bytes of one) as rosbags' scalar byte, which it writes as a
    signed octet: the same bits."""
    x = _octet(v[0] if isinstance(v, (bytes, bytearray)) else v)
    return x - 256 if x > 127 else x


#: the member rosbags gives a message without fields (rclpy's object has none)
_EMPTY_MEMBER = "structure_needs_at_least_one_member"


def _numeric(v, dtype):
    """An rclpy numeric array (numpy, array.array, a list; bytes or a list of bytes of
    one for byte[]) as a numpy array of ``dtype``."""
    if isinstance(v, (bytes, bytearray)):
        return np.frombuffer(bytes(v), dtype=np.uint8).astype(dtype)
    if isinstance(v, list) and v and not isinstance(v[0], (int, float, bool)):
        return np.array([_octet(x) for x in v], dtype=dtype)
    return np.asarray(v, dtype=dtype)


@lru_cache(maxsize=None)
def _to_rosbags(msg_type: str):
    """A function from an rclpy message of ``msg_type`` to rosbags' message of the same
    values (its generated class): nested messages in turn, numeric arrays as numpy
    arrays of the field's type, strings and scalars as they are."""
    from rosbags.interfaces import Nodetype

    store = typestore()
    msgdef = store.get_msgdef(msg_type)
    plan = []
    for name, (kind, detail) in msgdef.fields:
        if kind == Nodetype.NAME:
            plan.append((name, _to_rosbags(detail), None))
        elif kind == Nodetype.BASE:
            # rclpy's byte is a bytes of one, its char a str of one; rosbags' an int
            plan.append((name, _byte if detail[0] == "byte"
                         else _octet if detail[0] == "char" else None, None))
        else:  # an array or a sequence of ...
            (ekind, edetail), _count = detail
            if ekind == Nodetype.NAME:
                plan.append((name, None, _to_rosbags(edetail)))
            elif edetail[0] in ("string", "wstring"):
                plan.append((name, list, None))
            else:
                dtype = np.dtype(_DTYPES[edetail[0]])
                plan.append((name, lambda v, dtype=dtype: _numeric(v, dtype), None))
    cls = msgdef.cls

    def convert(msg):
        values = {}
        for name, f, each in plan:
            v = getattr(msg, name) if name != _EMPTY_MEMBER else 0
            values[name] = v if f is None and each is None else (
                f(v) if each is None else [each(x) for x in v])
        return cls(**values)

    return convert


def qos_metadata(qos: QosSpec) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for one publisher with this QoS, in the
    format Jazzy's rosbag2 writes (bag metadata version 9: policies by name)."""
    return ("- history: keep_last\n"
            f"  depth: {qos.depth}\n"
            f"  reliability: {qos.reliability}\n"
            f"  durability: {qos.durability}\n"
            "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
            "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
            "  liveliness: automatic\n"
            "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
            "  avoid_ros_namespace_conventions: false\n")


@lru_cache(maxsize=None)
def _parsed_qos(qos: QosSpec) -> list:
    return yaml.safe_load(qos_metadata(qos))


def qos_profiles(qos: QosSpec) -> list:
    """:func:`qos_metadata` parsed (once per QoS), as a fresh object each time: YAML
    writes an alias, not the profile, where one object appears twice in a document."""
    return copy.deepcopy(_parsed_qos(qos))


def type_hash(msg_type: str) -> str:
    """The RIHS01 type description hash of ``msg_type`` (rosbag2's ``topic_type_hash``)."""
    return typestore().hash_rihs01(msg_type)
