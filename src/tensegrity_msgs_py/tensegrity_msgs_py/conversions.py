"""Lossless conversions between the interface dataclasses and common_interfaces messages.

Floats travel as float64 fields where the message has them; where a record is carried
as diagnostic key/value strings, floats are written with ``repr`` (shortest string that
round-trips exactly), so every conversion here is lossless.

Parsing never lets a malformed message crash the caller: it raises
:class:`~.interfaces.InterfaceError` with a reason a user can act on.
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (Point, PointStamped, Pose, PoseArray, Quaternion,
                               TransformStamped, Vector3)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from .interfaces import (EPOCH_COUNTS, FRAME_ID, GROUND_FRAME_ID, ROBOT_CENTROID_TOPIC, ROBOT_FACE_TOPIC,
                         ROBOT_NODES_TOPIC, ActuatorCommand, ActuatorState, InterfaceError, RobotState,
                         TrialRecord)
# the trial record's flat string map has its home in .records (no ROS import); here for
# the DiagnosticStatus form and for callers that import it from this module
from .records import format_float, parse_float, trial_from_metadata, trial_to_metadata
from .robot import ACTUATOR_NAMES, NODE_NAMES, robot_description

ROBOT_STATE_NAME = "robot_state"
#: The robot state's key for :attr:`RobotState.watchdog_stops` (absent: no such count);
#: the other counts of EPOCH_COUNTS are keyed by their field names too.
WATCHDOG_STOPS = "watchdog_stops"
#: The robot state's key for :attr:`RobotState.firmware` (absent: none announced).
FIRMWARE = "firmware"
#: ... and for :attr:`RobotState.robot_session` (absent: none).
ROBOT_SESSION = "robot_session"
TRIAL_RECORD_NAME = "trial_record"


# ---- time ----------------------------------------------------------------------------
def time_from_ns(ns: int) -> Time:
    ns = int(ns)
    if ns < 0:
        raise InterfaceError(f"negative time stamp {ns} ns")
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ns_from_time(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def clock_msg(ns: int) -> Clock:
    return Clock(clock=time_from_ns(ns))


# ---- actuator command / state ----------------------------------------------------------
def command_to_msg(cmd: ActuatorCommand) -> JointState:
    names = list(cmd.targets)
    msg = JointState()
    msg.header.stamp = time_from_ns(cmd.stamp_ns)
    msg.name = names
    msg.position = [float(cmd.targets[n]) for n in names]
    # velocity[] is all-or-nothing on the wire; missing speeds are the 14 mm/s default
    msg.velocity = [float(cmd.speed(n)) for n in names] if cmd.speeds else []
    return msg


def command_from_msg(msg: JointState) -> ActuatorCommand:
    """Validate a JointState command; raises InterfaceError (see ActuatorCommand.create)."""
    if len(msg.effort):
        raise InterfaceError("actuator commands carry no effort; leave effort[] empty")
    return ActuatorCommand.create(list(msg.name), list(msg.position), list(msg.velocity),
                                  ns_from_time(msg.header.stamp))


def actuator_state_to_msg(state: ActuatorState) -> JointState:
    msg = JointState()
    msg.header.stamp = time_from_ns(state.stamp_ns)
    msg.name = list(ACTUATOR_NAMES)
    msg.position = [float(x) for x in state.lengths]
    msg.velocity = [float(x) for x in state.rates]
    msg.effort = [float(x) for x in state.forces]
    return msg


def actuator_state_from_msg(msg: JointState) -> ActuatorState:
    names = list(msg.name)
    if sorted(names) != sorted(ACTUATOR_NAMES) or len(set(names)) != len(names):
        raise InterfaceError(f"actuator state must name A1..A6 exactly once each, got {names}")
    for what, arr in (("position", msg.position), ("velocity", msg.velocity),
                      ("effort", msg.effort)):
        if len(arr) != len(names):
            raise InterfaceError(f"array size mismatch: {len(names)} names but {len(arr)} {what}")
    order = [names.index(n) for n in ACTUATOR_NAMES]
    lengths = tuple(float(msg.position[i]) for i in order)
    for n, L in zip(ACTUATOR_NAMES, lengths, strict=True):
        if not math.isfinite(L):
            raise InterfaceError(f"actuator state length for {n} is {L!r}")
    return ActuatorState(lengths=lengths,
                         rates=tuple(float(msg.velocity[i]) for i in order),
                         forces=tuple(float(msg.effort[i]) for i in order),
                         stamp_ns=ns_from_time(msg.header.stamp))


# ---- key/value helpers -----------------------------------------------------------------
_f = format_float
_parse_float = parse_float


def _vec(v: Sequence[float]) -> str:
    return " ".join(_f(x) for x in v)


def _parse_vec(key: str, s: str) -> tuple[float, float, float]:
    parts = s.split()
    if len(parts) != 3:
        raise InterfaceError(f"value of {key!r} needs 3 numbers, got {s!r}")
    x, y, z = (_parse_float(key, p) for p in parts)
    return (x, y, z)


def _parse_bool(key: str, s: str) -> bool:
    if s not in ("true", "false"):
        raise InterfaceError(f"value of {key!r} must be 'true' or 'false', got {s!r}")
    return s == "true"


def _parse_count(key: str, s: str) -> int:
    if not (s.isascii() and s.isdigit()):
        raise InterfaceError(f"value of {key!r} must be a count (0, 1, ...), got {s!r}")
    return int(s)


def key_values(values: Mapping[str, str]) -> list[KeyValue]:
    return [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]


def diagnostic_status(name: str, level: bytes | int, message: str, hardware_id: str = "",
                      values: Mapping[str, str] | None = None) -> DiagnosticStatus:
    """A DiagnosticStatus; ``level`` is DiagnosticStatus.OK/WARN/ERROR/STALE (bytes) or 0..3."""
    if isinstance(level, int):
        level = bytes([level])
    return DiagnosticStatus(level=level, name=name, message=message,
                            hardware_id=hardware_id, values=key_values(values or {}))


def diagnostic_array(ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = time_from_ns(ns)
    arr.header.frame_id = FRAME_ID
    arr.status = list(statuses)
    return arr


def _status_dict(status: DiagnosticStatus) -> dict[str, str]:
    out: dict[str, str] = {}
    for kv in status.values:
        if kv.key in out:
            raise InterfaceError(f"duplicate key {kv.key!r} in {status.name}")
        out[kv.key] = kv.value
    return out


# ---- robot state ---------------------------------------------------------------------
def robot_state_to_msg(state: RobotState) -> DiagnosticArray:
    values = {"face": state.face, "settled": "true" if state.settled else "false"}
    if state.centroid is not None:
        values["centroid"] = _vec(state.centroid)
    if state.travel is not None:
        values["travel"] = _f(state.travel)
    if state.nodes is not None:
        for name, p in zip(NODE_NAMES, state.nodes, strict=True):
            values[name] = _vec(p)
    for key, count in state.epochs().items():
        values[key] = str(count)
    if state.firmware is not None:
        values[FIRMWARE] = state.firmware
    if state.robot_session is not None:
        values[ROBOT_SESSION] = state.robot_session
    st = diagnostic_status(ROBOT_STATE_NAME, DiagnosticStatus.OK, state.face,
                           hardware_id=state.source, values=values)
    return diagnostic_array(state.stamp_ns, [st])


def robot_state_from_msg(msg: DiagnosticArray) -> RobotState:
    sts = [s for s in msg.status if s.name == ROBOT_STATE_NAME]
    if len(sts) != 1:
        raise InterfaceError(f"robot state message must hold one status named "
                             f"{ROBOT_STATE_NAME!r}, found {len(sts)}")
    d = _status_dict(sts[0])
    for key in ("face", "settled"):
        if key not in d:
            raise InterfaceError(f"robot state lacks {key!r}")
    present = [n for n in NODE_NAMES if n in d]
    if present and len(present) != len(NODE_NAMES):
        raise InterfaceError(f"robot state gives {len(present)} of 12 node positions")
    counts = {k: _parse_count(k, d[k]) for k in EPOCH_COUNTS if k in d}
    return RobotState(
        face=d["face"], settled=_parse_bool("settled", d["settled"]),
        centroid=_parse_vec("centroid", d["centroid"]) if "centroid" in d else None,
        travel=_parse_float("travel", d["travel"]) if "travel" in d else None,
        nodes=tuple(_parse_vec(n, d[n]) for n in NODE_NAMES) if present else None,
        source=sts[0].hardware_id, stamp_ns=ns_from_time(msg.header.stamp),
        firmware=d.get(FIRMWARE), robot_session=d.get(ROBOT_SESSION),
        watchdog_stops=counts.get("watchdog_stops"), link_sessions=counts.get("link_sessions"),
        firmware_restarts=counts.get("firmware_restarts"),
        deactivations=counts.get("deactivations"), activations=counts.get("activations"))


def robot_state_typed(state: RobotState) -> dict[str, object]:
    """The robot state as standard typed messages, by topic (ROBOT_NODES_TOPIC,
    ROBOT_CENTROID_TOPIC, ROBOT_FACE_TOPIC): header stamp = the state's, frame
    GROUND_FRAME_ID. Not observed: no poses, a NaN centroid. One-way (robot_state is the
    lossless record)."""
    header = Header(stamp=time_from_ns(state.stamp_ns), frame_id=GROUND_FRAME_ID)
    nodes = PoseArray(header=header)
    for p in state.nodes or ():
        pose = Pose()
        pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        nodes.poses.append(pose)  # orientation: identity (Pose's default)
    c = state.centroid if state.centroid is not None else (math.nan,) * 3
    centroid = PointStamped(header=header, point=Point(x=float(c[0]), y=float(c[1]),
                                                       z=float(c[2])))
    return {ROBOT_NODES_TOPIC: nodes, ROBOT_CENTROID_TOPIC: centroid,
            ROBOT_FACE_TOPIC: String(data=state.face)}


def transforms_msgs(transforms: Iterable, stamp_ns: int) -> list[TransformStamped]:
    """:class:`~.frames.Transform` s as ``geometry_msgs/TransformStamped`` (the items of
    a ``tf2_msgs/TFMessage``), all stamped ``stamp_ns``."""
    out = []
    for t in transforms:
        m = TransformStamped()
        m.header = Header(stamp=time_from_ns(stamp_ns), frame_id=t.parent)
        m.child_frame_id = t.child
        m.transform.translation = Vector3(x=t.translation[0], y=t.translation[1],
                                          z=t.translation[2])
        m.transform.rotation = Quaternion(x=t.rotation[0], y=t.rotation[1], z=t.rotation[2],
                                          w=t.rotation[3])
        out.append(m)
    return out


# ---- trial record ----------------------------------------------------------------------
def trial_to_status(rec: TrialRecord) -> DiagnosticStatus:
    level = DiagnosticStatus.OK if rec.success else DiagnosticStatus.WARN
    return diagnostic_status(TRIAL_RECORD_NAME, level, rec.outcome, hardware_id=rec.backend,
                             values=trial_to_metadata(rec))


def trial_from_status(status: DiagnosticStatus) -> TrialRecord:
    if status.name != TRIAL_RECORD_NAME:
        raise InterfaceError(f"not a trial record: status name {status.name!r}")
    return trial_from_metadata(_status_dict(status))


# ---- markers -------------------------------------------------------------------------
def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


def markers_msg(nodes: Sequence[Sequence[float]], face: str, ns: int,
                marker_ns: str = "tensegrity") -> MarkerArray:
    """Struts (thick grey lines), tendons (thin orange lines), nodes (spheres) and the
    touching-ground face (green triangle) for RViz / Foxglove, in ``odom`` [m]."""
    desc = robot_description()
    stamp = time_from_ns(ns)
    # one Point per node, shared by every list that draws it (the message holds values:
    # serialising copies them), so a marker array builds 12 points instead of 75
    points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in nodes]

    def marker(mid: int, mtype: int, scale: float, color: ColorRGBA,
               pairs: Iterable[Sequence[int]]) -> Marker:
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = FRAME_ID
        m.ns = marker_ns
        m.id = mid
        m.type = mtype
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = color
        m.points = [points[i] for pair in pairs for i in pair]
        return m

    out = MarkerArray()
    out.markers.append(marker(0, Marker.LINE_LIST, 0.008, _color(0.3, 0.3, 0.35), desc.struts))
    out.markers.append(marker(1, Marker.LINE_LIST, 0.002, _color(1.0, 0.55, 0.0), desc.tendons))
    out.markers.append(marker(2, Marker.SPHERE_LIST, 0.012, _color(0.1, 0.1, 0.1),
                              [(i,) for i in range(len(nodes))]))
    if face in desc.face_names():
        out.markers.append(marker(3, Marker.TRIANGLE_LIST, 1.0, _color(0.1, 0.8, 0.2, 0.6),
                                  [desc.face(face).nodes]))
    else:
        gone = Marker()
        gone.header.stamp = stamp
        gone.header.frame_id = FRAME_ID
        gone.ns = marker_ns
        gone.id = 3
        gone.action = Marker.DELETE
        out.markers.append(gone)
    return out
