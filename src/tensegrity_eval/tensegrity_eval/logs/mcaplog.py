"""MCAP logs of trials: ROS 2 CDR messages with ros2msg schemas, rosbag2-compatible.

Every trial is one MCAP file holding all command, state, marker and diagnostics messages
of that trial (CDR, exactly as they crossed DDS, or serialized by rclpy for in-process
trials), and the trial record as an MCAP metadata record named ``trial`` (with the
robot's ``namespace``). ``ros2 bag play`` and Foxglove open such a file as it is:

* topics under the robot's canonical names (``/actuator_state``, ``/robot_state``,
  ``/markers``, ``/actuator_command``; ``/diagnostics``): the run's namespace (a
  campaign worker's ``/tensegrity_<run>_w0``) is only in the metadata, so a bag player
  publishes where every tool subscribes (``tensegrity-eval replay --namespace`` moves them);
* with every ``robot_state`` also the typed state topics (``/robot_nodes``,
  ``/robot_centroid``, ``/robot_face``) and the robot's frames on ``/tf``
  (``tf2_msgs/msg/TFMessage``: odom -> base_link -> strut_A1..A6, :mod:`tensegrity_msgs_py.frames`),
  derived from it when the trial is committed, with its stamp;
* log and publish times a bag tool shows as dates: the trial's wall-clock start plus the
  message's sim-time offset (:data:`TIME_BASE`); the header stamps keep the sim time, and
  the ``rosbag2`` metadata record (what Jazzy's rosbag2 MCAP storage writes: the bag
  metadata YAML, version 9, ros_distro jazzy) has both origins in ``custom_data``;
* each channel with rosbag2's ``offered_qos_profiles`` and ``topic_type_hash``
  (RIHS01) metadata, ``ros2msg`` schemas.

Logs written before (topics fully qualified under the worker namespace, or relative;
sim-time log times; no typed topics) are read as before (:func:`relative_topic`).

Crash safety: a trial is written to ``<name>.mcap.part`` and renamed to ``<name>.mcap``
(atomic on POSIX) only after the writer finished and the file was fsync'ed. A killed
campaign therefore leaves completed trials intact and unfinished ones as ``.part`` files,
which are never read as results and are removed when the campaign resumes.
"""
from __future__ import annotations

import hashlib
import json
import os
import struct
import time
from contextlib import contextmanager, suppress
from functools import lru_cache
from pathlib import Path
from typing import Iterator, Mapping

import yaml
from mcap import stream_reader as _mcap_stream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError
from mcap.writer import CompressionType, Writer

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.frames import FrameError, robot_transforms
from tensegrity_msgs_py.interfaces import (CLOCK_TOPIC, INTERFACES, LEGACY_GLOBAL_TOPICS, QosSpec,
                                           TrialRecord)
from tensegrity_msgs_py.records import trial_from_metadata, trial_to_metadata
from tensegrity_msgs_py.ros import interface, topic_qos

from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.ros2msg import (cdr_bytes, qos_metadata, qos_profiles, typestore,
                                          ros2msg_schema, type_hash)


TRIAL_METADATA = "trial"


#: Trial metadata key: the namespace of the robot the trial ran on. Topics are logged
#: fully qualified (``/w0/actuator_state``, as rosbag2 does); logs written before that
#: have relative names (``actuator_state``) and no namespace.
NAMESPACE_KEY = "namespace"


#: Metadata key holding the SHA-256 of the rest of the trial record (see _digest).
DIGEST_KEY = "record_sha256"


PART_SUFFIX = ".mcap.part"


#: Name of the MCAP metadata record rosbag2 writes (key ``serialized_metadata``).
ROSBAG2_METADATA = "rosbag2"


#: What a log time is: ``wall_start_ns + (stamp - sim_start_ns)`` (both in custom_data).
TIME_BASE = "wall_start+sim_offset"


TF_TOPIC = "/tf"


TF_TYPE = "tf2_msgs/msg/TFMessage"


#: /tf as tf2's TransformBroadcaster offers it (reliable, volatile, keep last 100).
TF_QOS = QosSpec("reliable", "volatile", 100)


#: What mcap's reader raises on a damaged (truncated, corrupt) file: its own errors
#: (:class:`~mcap.exceptions.McapError`: a bad magic, a record longer than the rest of
#: the file, an end of file inside a record), a chunk whose CRC does not match
#: (``CRCValidationError``), or one zstd cannot decompress, and what its record parsing
#: runs into on junk: undecodable strings and lengths (ValueError, struct.error), an
#: index naming a channel that is not there (KeyError), a seek before the start of the
#: file (OSError EINVAL). Found by truncating and flipping bytes of trial logs.
DAMAGED_FILE_ERRORS: tuple[type[Exception], ...] = (
    McapError, CRCValidationError, ValueError, struct.error, KeyError, OSError,
    # the zstandard mcap decompresses chunks with (a dependency of mcap, not ours)
    *((_mcap_stream.zstandard.ZstdError,) if _mcap_stream.zstandard is not None else ()))


@contextmanager
def reading(path: str | Path) -> Iterator[None]:
    """Within the block, what mcap's reader raises on a damaged file is a LogError naming
    ``path`` and saying so (one line); a LogError passes as it is."""
    try:
        yield
    except LogError:
        raise
    except DAMAGED_FILE_ERRORS as e:
        raise LogError(damaged(path, e)) from None


def damaged(path: str | Path, e: BaseException) -> str:
    """The one-line text of a file mcap's reader failed on with ``e``."""
    why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    return f"{path}: not a readable MCAP file, truncated or corrupt ({why})"


@lru_cache(maxsize=1)
def _robot_names() -> frozenset[str]:
    """The robot's own topic names (relative interface names; not the sim's clock, which
    a log never gives a canonical /clock: a bag player publishes its own)."""
    return frozenset(s.name for s in INTERFACES if s.kind == "topic"
                     and not s.name.startswith(("/", "~")) and s.name != CLOCK_TOPIC)


def canonical_topic(topic: str) -> str:
    """A robot topic under its canonical name (``/w0/actuator_state`` ->
    ``/actuator_state``); any other topic as it is."""
    base = topic.rsplit("/", 1)[-1]
    return "/" + base if base in _robot_names() else topic


def _tf_bytes(state, stamp_ns: int) -> bytes | None:
    """``/tf`` of a robot state (None without node positions), CDR as on the wire."""
    if state.nodes is None:
        return None
    try:
        transforms = robot_transforms(state.nodes)
    except FrameError:
        return None
    store = typestore()
    T = store.types
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    items = [T["geometry_msgs/msg/TransformStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id=t.parent),
        child_frame_id=t.child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=t.translation[0], y=t.translation[1],
                                                       z=t.translation[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=t.rotation[0], y=t.rotation[1],
                                                       z=t.rotation[2], w=t.rotation[3])))
        for t in transforms]
    out = bytes(store.serialize_cdr(T[TF_TYPE](transforms=items), TF_TYPE,
                                    little_endian=True))
    return out + b"\0" * ((-len(out)) % 4)


class TrialLog:
    """Writes one trial's MCAP file. Use as a context manager; call :meth:`commit`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.wall_start_ns = time.time_ns()
        self.sim_start_ns: int | None = None  # the first message's stamp
        #: robot_state CDR, stamp, and the state it encodes where the writer was given it
        self._states: list[tuple[bytes, int, I.RobotState | None]] = []
        self._span: tuple[int, int] | None = None  # first and last log time [ns]
        self.part = part_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.part, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="tensegrity_eval")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, tuple[str, QosSpec]] = {}
        self._counts: dict[str, int] = {}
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
            metadata={"offered_qos_profiles": qos_metadata(qos),
                      "topic_type_hash": type_hash(msg_type)})
        self._channels[topic] = cid
        self._topics[topic] = (msg_type, qos)
        return cid

    def write(self, topic: str, msg_type: str, qos: QosSpec, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, state: I.RobotState | None = None) -> None:
        """Log one message of ``topic`` (a robot topic goes under its canonical name),
        stamped ``log_time_ns`` in sim time; the file's log time is the wall-clock
        start plus the offset from the first message's stamp (:data:`TIME_BASE`).

        ``state``: for a robot_state, the state ``data`` encodes, where the writer has it
        (an in-process trial): its typed forms and /tf are derived from it rather than
        from ``data`` decoded -- the same values (the message writes floats with
        ``repr``), without the decode."""
        topic = canonical_topic(topic)
        stamp = int(log_time_ns)
        if self.sim_start_ns is None:
            self.sim_start_ns = stamp
        if topic == "/robot_state":
            self._states.append((bytes(data), stamp, state))
        self._add(topic, msg_type, qos, data, stamp)

    def _wall(self, stamp_ns: int) -> int:
        return max(0, self.wall_start_ns + stamp_ns - (self.sim_start_ns or 0))

    def _add(self, topic: str, msg_type: str, qos: QosSpec, data: bytes, stamp_ns: int) -> None:
        cid = self.channel(topic, msg_type, qos)
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        t = self._wall(stamp_ns)
        self._span = (t, t) if self._span is None else (min(self._span[0], t),
                                                        max(self._span[1], t))
        self._writer.add_message(channel_id=cid, log_time=t, data=bytes(data),
                                 publish_time=t, sequence=seq)
        self._counts[topic] = self._counts.get(topic, 0) + 1
        self.count += 1

    def _derived(self) -> None:
        """With every robot_state: the typed state topics and /tf, its stamp."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        from tensegrity_msgs_py.conversions import robot_state_from_msg, robot_state_typed

        for data, stamp, given in self._states:
            try:
                state = (given if given is not None
                         else robot_state_from_msg(deserialize_message(data, DiagnosticArray)))
            except I.InterfaceError:
                continue  # not a robot state this code reads: nothing to derive
            for t, msg in robot_state_typed(state).items():
                kind = interface(t).type
                self._add("/" + t, kind, topic_qos(t), cdr_bytes(msg, kind), stamp)
            tf = _tf_bytes(state, stamp)
            if tf is not None:
                self._add(TF_TOPIC, TF_TYPE, TF_QOS, tf, stamp)
        self._states = []

    def _rosbag2_metadata(self, extra: Mapping[str, str]) -> dict[str, str]:
        """The ``rosbag2`` metadata record of Jazzy's MCAP storage: ``serialized_metadata``
        (the bag metadata, version 9)."""
        start, end = self._span if self._span is not None else (self.wall_start_ns,) * 2
        topics = [{"topic_metadata": {
            "name": name, "type": kind, "serialization_format": "cdr",
            "offered_qos_profiles": qos_profiles(qos),
            "type_description_hash": type_hash(kind)},
            "message_count": self._counts.get(name, 0)}
            for name, (kind, qos) in self._topics.items()]
        duration = end - start
        custom = {"time_base": TIME_BASE, "wall_start_ns": str(self.wall_start_ns),
                  "sim_start_ns": str(self.sim_start_ns or 0)}
        if NAMESPACE_KEY in extra:
            custom["robot_namespace"] = str(extra[NAMESPACE_KEY])
        meta = {"version": 9, "storage_identifier": "mcap",
                "duration": {"nanoseconds": int(duration)},
                "starting_time": {"nanoseconds_since_epoch": int(start)},
                "message_count": int(self.count), "topics_with_message_count": topics,
                "compression_format": "", "compression_mode": "",
                "relative_file_paths": [self.path.name],
                "files": [{"path": self.path.name,
                           "starting_time": {"nanoseconds_since_epoch": int(start)},
                           "duration": {"nanoseconds": int(duration)},
                           "message_count": int(self.count)}],
                "custom_data": custom, "ros_distro": "jazzy"}
        # libyaml's emitter where PyYAML has it, 5 x faster than the pure-Python one (a
        # trial's commit spent most of its time here): the same bytes for this metadata
        # (ASCII names and ids; the two fold long non-ASCII quoted strings differently)
        dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
        return {"serialized_metadata": yaml.dump(meta, Dumper=dumper, sort_keys=False)}

    def commit(self, record: TrialRecord, extra: Mapping[str, str] | None = None,
               dest: str | Path | None = None) -> Path:
        """Write the trial record, finish, fsync and atomically publish the file (at
        ``dest`` instead of the log's path if given: a tainted trial's log)."""
        meta = trial_to_metadata(record)
        meta.update(extra or {})
        meta[DIGEST_KEY] = _digest(meta)  # metadata records are not covered by chunk CRCs
        self._derived()
        # the trial record first: it is the one with a digest, so file damage near the
        # start (the metadata precede the chunks) is caught there
        self._writer.add_metadata(TRIAL_METADATA, meta)
        self._writer.add_metadata(ROSBAG2_METADATA, self._rosbag2_metadata(extra or {}))
        self._writer.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        target = self.path if dest is None else Path(dest)
        if dest is not None:
            target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(self.part, target)
        self._done = True
        return target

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


def part_path(path: str | Path) -> Path:
    """Where the log ``<name>.mcap`` is written before it is published: ``<name>.mcap.part``."""
    path = Path(path)
    if path.suffix != ".mcap":
        raise LogError(f"trial log must end in .mcap: {path}")
    return path.with_name(path.name[:-len(".mcap")] + PART_SUFFIX)


def publish_log_bytes(path: str | Path, data: bytes) -> Path:
    """Publish a finished log (its bytes, e.g. a worker's) at ``path`` as
    :meth:`TrialLog.commit` does: written to its .part file, fsync'ed, renamed. A write
    that fails (a full disk: OSError ENOSPC) or is stopped leaves no .part file behind,
    as :meth:`TrialLog.abandon` does; the error is raised."""
    path = Path(path)
    part = part_path(path)
    try:
        with open(part, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(part, path)
    except BaseException:
        with suppress(OSError):  # the write's error is the one to report
            part.unlink(missing_ok=True)
        raise
    return path


def _digest(meta: Mapping[str, str]) -> str:
    """SHA-256 over the sorted key/value pairs of a trial record (without the digest)."""
    items = sorted((k, v) for k, v in meta.items() if k != DIGEST_KEY)
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()


def read_trial_metadata(path: str | Path) -> tuple[TrialRecord, dict[str, str]]:
    """The trial record stored in a trial MCAP file and the rest of its metadata. A record
    whose digest does not match (an edited or damaged record) raises LogError; logs
    written before the digest existed are read as they are."""
    return trial_of_metadata(path, raw_trial_metadata(path))


def raw_trial_metadata(path: str | Path) -> dict[str, str]:
    """The trial metadata record of a trial MCAP file as stored (its digest included,
    unchecked)."""
    with open(path, "rb") as fh, reading(path):
        meta = next((dict(m.metadata) for m in make_reader(fh, validate_crcs=True)
                     .iter_metadata() if m.name == TRIAL_METADATA), None)
    if meta is None:
        raise LogError(f"{path}: no '{TRIAL_METADATA}' metadata record")
    return meta


def trial_of_metadata(path: str | Path, meta: Mapping[str, str]
                      ) -> tuple[TrialRecord, dict[str, str]]:
    """The record and the rest of a trial metadata record ``meta`` (as stored, see
    :func:`raw_trial_metadata`) of the log at ``path``; its digest checked."""
    meta = dict(meta)
    digest = meta.pop(DIGEST_KEY, None)
    if digest is not None and digest != _digest(meta):
        raise LogError(f"{path}: the trial record does not match its digest "
                       "(edited or damaged)")
    record = trial_from_metadata(meta)
    known = set(trial_to_metadata(record))
    return record, {k: v for k, v in meta.items() if k not in known}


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
    return validated_trial(path, validated_metadata(path))


def validated_metadata(path: str | Path) -> dict[str, str]:
    """:func:`validate_trial_file`'s check of the whole file; its trial metadata record
    as stored (:func:`raw_trial_metadata`), for :func:`validated_trial`."""
    path = Path(path)
    with _named(path):
        with open(path, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise LogError("no summary section (the file is truncated or was never finished)")
            n = sum(1 for _ in reader.iter_messages())
            if n != summary.statistics.message_count:
                raise LogError(f"{n} messages, but the summary says {summary.statistics.message_count}")
        return raw_trial_metadata(path)


def validated_trial(path: str | Path, meta: Mapping[str, str]
                    ) -> tuple[TrialRecord, dict[str, str]]:
    """The record and extra metadata of the log at ``path`` from its validated metadata
    record ``meta`` (:func:`validated_metadata`): the digest checked, the record's id
    the file's name. Raises LogError naming the file."""
    path = Path(path)
    with _named(path):
        record, extra = trial_of_metadata(path, meta)
    if record.trial_id != path.stem:
        raise LogError(f"{path}: holds trial {record.trial_id!r}, not {path.stem!r} (a renamed "
                       "copy?)")
    return record, extra


@contextmanager
def _named(path: Path) -> Iterator[None]:
    """Any error reading the trial log at ``path`` as one LogError naming it."""
    try:
        yield
    except LogError as e:
        raise LogError(f"{path}: {str(e).replace(f'{path}: ', '')}") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror}") from None
    except Exception as e:  # noqa: BLE001 - the mcap reader raises many kinds on junk
        raise LogError(f"{path}: not a valid trial log ({type(e).__name__}: {e})") from None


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
    ``actuator_state``; a canonical ``/actuator_state`` -> ``actuator_state`` whatever the
    namespace), or None for a topic outside it. A relative name (a log written
    before names were fully qualified) is already relative. Global interface topics
    (``/diagnostics``, ``/clock``) are never the robot's, even in the root namespace."""
    if not topic.startswith("/"):
        return topic
    if topic.count("/") == 1 and topic[1:] in _robot_names():
        return topic[1:]  # a canonical name (logs since names were canonical)
    if namespace is None or topic in {*LEGACY_GLOBAL_TOPICS,
                                      *(s.name for s in INTERFACES if s.name.startswith("/"))}:
        return None
    prefix = namespace.rstrip("/") + "/"
    return topic[len(prefix):] if topic.startswith(prefix) else None


def iter_messages(path: str | Path) -> Iterator[tuple[str, str, bytes, int, int]]:
    """(topic, schema name, CDR bytes, log time ns, publish time ns) of a trial file; a
    damaged file raises LogError (:func:`reading`) where the reader meets the damage."""
    with open(path, "rb") as fh:
        messages = make_reader(fh, validate_crcs=True).iter_messages(log_time_order=True)
        while True:
            with reading(path):
                item = next(messages, None)
            if item is None:
                return
            schema, channel, message = item
            yield (channel.topic, schema.name if schema else "", message.data, message.log_time,
                   message.publish_time)


def channel_types(path: str | Path) -> dict[str, str]:
    """Topic -> ROS type name of every channel in a trial file."""
    summary = _summary(path)
    with reading(path):
        return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def _summary(path: str | Path):
    """The file's summary section (a trial file always has one: TrialLog writes it)."""
    with open(path, "rb") as fh, reading(path):
        summary = make_reader(fh).get_summary()
    if summary is None:
        raise LogError(f"{path}: no summary section (not closed properly?)")
    return summary
