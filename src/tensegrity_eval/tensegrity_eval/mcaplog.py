"""MCAP logs of trials: ROS 2 CDR messages with ros2msg schemas, rosbag2-compatible.

Every trial is one MCAP file holding all command, state, marker and diagnostics messages
of that trial (CDR, exactly as they crossed DDS, or serialized by rclpy for in-process
trials), one channel per topic under its fully qualified name with rosbag2's
``offered_qos_profiles`` metadata, and the trial record as an MCAP metadata record named
``trial`` (with the robot's ``namespace``). ``ros2 bag play`` and Foxglove
open such a file.

Crash safety: a trial is written to ``<name>.mcap.part`` and renamed to ``<name>.mcap``
(atomic on POSIX) only after the writer finished and the file was fsync'ed. A killed
campaign therefore leaves completed trials intact and unfinished ones as ``.part`` files,
which are never read as results and are removed when the campaign resumes.
"""
from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Iterator, Mapping

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tensegrity_msgs_py.records import trial_from_metadata, trial_to_metadata
from tensegrity_msgs_py.interfaces import QosSpec, TrialRecord

TRIAL_METADATA = "trial"
#: Trial metadata key: the namespace of the robot the trial ran on. Topics are logged
#: fully qualified (``/w0/actuator_state``, as rosbag2 does); logs written before that
#: have relative names (``actuator_state``) and no namespace.
NAMESPACE_KEY = "namespace"
#: Metadata key holding the SHA-256 of the rest of the trial record (see _digest).
DIGEST_KEY = "record_sha256"
PART_SUFFIX = ".mcap.part"
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}
_SEP = "=" * 80


class LogError(RuntimeError):
    """A trial log that cannot be written or read."""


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
def _typestore():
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
    same trial are byte-identical. Made by rclpy's C serialiser and normalised by
    rosbags' generated codec (decode, encode): 3 x faster than mcap-ros2-support's
    pure-Python encoder for a marker array, byte-identical to it (tested)."""
    from rclpy.serialization import serialize_message

    store = _typestore()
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


def qos_metadata(qos: QosSpec) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for one publisher with this QoS."""
    rel = {"reliable": 1, "best_effort": 2}[qos.reliability]
    dur = {"transient_local": 1, "volatile": 2}[qos.durability]
    return ("- history: 1\n"
            f"  depth: {qos.depth}\n"
            f"  reliability: {rel}\n"
            f"  durability: {dur}\n"
            "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  liveliness: 1\n"
            "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  avoid_ros_namespace_conventions: false\n")


class TrialLog:
    """Writes one trial's MCAP file. Use as a context manager; call :meth:`commit`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise LogError(f"trial log must end in .mcap: {self.path}")
        self.part = self.path.with_name(self.path.name[:-len(".mcap")] + PART_SUFFIX)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.part, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="tensegrity_eval")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.count = 0
        self._done = False

    def channel(self, topic: str, msg_type: str, qos: QosSpec) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if msg_type not in self._schemas:
            self._schemas[msg_type] = self._writer.register_schema(
                name=msg_type, encoding="ros2msg", data=ros2msg_schema(msg_type).encode())
        cid = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[msg_type],
            metadata={"offered_qos_profiles": qos_metadata(qos)})
        self._channels[topic] = cid
        return cid

    def write(self, topic: str, msg_type: str, qos: QosSpec, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        cid = self.channel(topic, msg_type, qos)
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        self._writer.add_message(channel_id=cid, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None
                                                  else publish_time_ns), sequence=seq)
        self.count += 1

    def commit(self, record: TrialRecord, extra: Mapping[str, str] | None = None) -> Path:
        """Write the trial record, finish, fsync and atomically publish the file."""
        meta = trial_to_metadata(record)
        meta.update(extra or {})
        meta[DIGEST_KEY] = _digest(meta)  # metadata records are not covered by chunk CRCs
        self._writer.add_metadata(TRIAL_METADATA, meta)
        self._writer.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        os.replace(self.part, self.path)
        self._done = True
        return self.path

    def abandon(self) -> None:
        """Drop an unfinished trial (its .part file is removed)."""
        if not self._done:
            try:
                self._fh.close()
            finally:
                self.part.unlink(missing_ok=True)
            self._done = True

    def __enter__(self) -> "TrialLog":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._done:
            self.abandon()


def _digest(meta: Mapping[str, str]) -> str:
    """SHA-256 over the sorted key/value pairs of a trial record (without the digest)."""
    import hashlib
    import json

    items = sorted((k, v) for k, v in meta.items() if k != DIGEST_KEY)
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()


def read_trial_metadata(path: str | Path) -> tuple[TrialRecord, dict[str, str]]:
    """The trial record stored in a trial MCAP file and the rest of its metadata. A record
    whose digest does not match (an edited or damaged record) raises LogError; logs
    written before the digest existed are read as they are."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for m in reader.iter_metadata():
            if m.name == TRIAL_METADATA:
                meta = dict(m.metadata)
                digest = meta.pop(DIGEST_KEY, None)
                if digest is not None and digest != _digest(meta):
                    raise LogError(f"{path}: the trial record does not match its digest "
                                   "(edited or damaged)")
                record = trial_from_metadata(meta)
                known = set(trial_to_metadata(record))
                return record, {k: v for k, v in meta.items() if k not in known}
    raise LogError(f"{path}: no '{TRIAL_METADATA}' metadata record")


def read_trial_record(path: str | Path) -> TrialRecord:
    """The trial record stored in a trial MCAP file."""
    return read_trial_metadata(path)[0]


def trial_files(directory: str | Path) -> list[Path]:
    """Completed trial logs directly in ``directory`` (sorted). Sub-folders (a copy in
    ``trials/sub/``, the quarantine ``trials/corrupt/``) and .part files are not trials
    of the campaign."""
    return sorted(p for p in Path(directory).glob("*.mcap") if p.is_file())


def validate_trial_file(path: str | Path) -> tuple[TrialRecord, dict[str, str]]:
    """Read a whole trial log as a check: every chunk's CRC, the summary (its message
    count must match the messages read) and the trial record, whose id must be the
    file's name. Returns the record and the extra metadata; raises LogError naming the
    file and what is wrong."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise LogError("no summary section (the file is truncated or was never finished)")
            n = sum(1 for _ in reader.iter_messages())
            if n != summary.statistics.message_count:
                raise LogError(f"{n} messages, but the summary says {summary.statistics.message_count}")
        record, extra = read_trial_metadata(path)
    except LogError as e:
        raise LogError(f"{path}: {str(e).replace(f'{path}: ', '')}") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror}") from None
    except Exception as e:  # noqa: BLE001 - the mcap reader raises many kinds on junk
        raise LogError(f"{path}: not a valid trial log ({type(e).__name__}: {e})") from None
    if record.trial_id != path.stem:
        raise LogError(f"{path}: holds trial {record.trial_id!r}, not {path.stem!r} (a renamed "
                       "copy?)")
    return record, extra


def quarantine(path: str | Path) -> Path:
    """Move a bad trial log to ``corrupt/`` beside it (never overwriting); returns the new path."""
    path = Path(path)
    dest_dir = path.parent / "corrupt"
    dest_dir.mkdir(exist_ok=True)
    dest = dest_dir / path.name
    k = 1
    while dest.exists():
        dest = dest_dir / f"{path.stem}.{k}{path.suffix}"
        k += 1
    os.replace(path, dest)
    return dest


def remove_partials(directory: str | Path) -> int:
    n = 0
    for p in Path(directory).glob("*" + PART_SUFFIX):
        p.unlink()
        n += 1
    return n


def relative_topic(topic: str, namespace: str | None) -> str | None:
    """``topic`` relative to the robot's ``namespace`` (``/w0/actuator_state`` ->
    ``actuator_state``), or None for a topic outside it. A relative name (a log written
    before names were fully qualified) is already relative. Global interface topics
    (``/diagnostics``, ``/clock``) are never the robot's, even in the root namespace."""
    from tensegrity_msgs_py.interfaces import INTERFACES, LEGACY_GLOBAL_TOPICS

    if not topic.startswith("/"):
        return topic
    if namespace is None or topic in {*LEGACY_GLOBAL_TOPICS,
                                      *(s.name for s in INTERFACES if s.name.startswith("/"))}:
        return None
    prefix = namespace.rstrip("/") + "/"
    return topic[len(prefix):] if topic.startswith(prefix) else None


def iter_messages(path: str | Path) -> Iterator[tuple[str, str, bytes, int, int]]:
    """(topic, schema name, CDR bytes, log time ns, publish time ns) of a trial file."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            yield (channel.topic, schema.name if schema else "", message.data, message.log_time,
                   message.publish_time)


def channel_types(path: str | Path) -> dict[str, str]:
    """Topic -> ROS type name of every channel in a trial file."""
    summary = _summary(path)
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def _summary(path: str | Path):
    """The file's summary section (a trial file always has one: TrialLog writes it)."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None:
        raise LogError(f"{path}: no summary section (not closed properly?)")
    return summary


def channel_qos(path: str | Path) -> dict[str, str]:
    summary = _summary(path)
    return {c.topic: c.metadata.get("offered_qos_profiles", "") for c in summary.channels.values()}
