"""Topic and service names, QoS profiles and typed message dataclasses.

The sim node and the hardware node expose exactly these interfaces; the evaluation
node drives either one through them. The dataclasses are plain Python (no ROS import);
:mod:`.conversions` maps them losslessly to and from common_interfaces messages.

Names are relative (resolved in the node's namespace, so parallel sim workers live in
their own namespaces) except ``/diagnostics``, global by ROS convention. The clock is
relative too: a sim node in the root namespace publishes ``/clock`` (what ROS tools and
``use_sim_time`` nodes read); one in a namespace (a campaign's sim workers) publishes
``<ns>/clock``, so one domain never carries several clocks on ``/clock``. A
``use_sim_time`` node next to a namespaced sim remaps it: ``-r /clock:=/w0/clock``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Mapping, Sequence

from .frames import FIXED_FRAME
from .parameters import ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED, ACTUATOR_MIN_LENGTH
from .robot import ACTUATOR_NAMES, N_NODES, robot_description

# ---- names ---------------------------------------------------------------------------
ACTUATOR_COMMAND_TOPIC = "actuator_command"  #: sensor_msgs/JointState, client -> robot
ACTUATOR_STATE_TOPIC = "actuator_state"  #: sensor_msgs/JointState, robot -> client
ROBOT_STATE_TOPIC = "robot_state"  #: diagnostic_msgs/DiagnosticArray, robot -> client
MARKERS_TOPIC = "markers"  #: visualization_msgs/MarkerArray, robot -> viewers
#: The robot state again, as standard typed messages a plotting / 3-D tool reads directly
#: (published with every robot_state, same stamp; robot_state stays the lossless record):
ROBOT_NODES_TOPIC = "robot_nodes"  #: geometry_msgs/PoseArray: the 12 node positions
ROBOT_CENTROID_TOPIC = "robot_centroid"  #: geometry_msgs/PointStamped: the centroid
ROBOT_FACE_TOPIC = "robot_face"  #: std_msgs/String: the touching-ground face
#: Every topic a robot's state goes out on (ros.RobotStatePublisher publishes them all).
ROBOT_STATE_TOPICS = (ROBOT_STATE_TOPIC, ROBOT_NODES_TOPIC, ROBOT_CENTROID_TOPIC,
                      ROBOT_FACE_TOPIC)
DIAGNOSTICS_TOPIC = "/diagnostics"  #: diagnostic_msgs/DiagnosticArray
CLOCK_TOPIC = "clock"  #: rosgraph_msgs/Clock (sim only): /clock in the root namespace
OPERATOR_PROMPT_TOPIC = "operator_prompt"  #: std_msgs/String, hw -> operator GUI
OPERATOR_RESPONSE_TOPIC = "operator_response"  #: std_msgs/String, operator -> hw
#: The hardware node's prompts on operator_prompt (a program playing the operator parses
#: them: :func:`placement_prompt_face`): put the robot down on a face ...
PLACE_PROMPT = "Place the robot on {face} and answer 'ok' (or 'cancel')."
#: ... and, without an IMU, say which face it rests on.
FACE_PROMPT = "Which face is on the ground? (TC-1..TC-8, TO-1..TO-12, or none)"
RESET_SERVICE = "~/reset"  #: std_srvs/Trigger: place on start face and settle
STOP_SERVICE = "~/stop"  #: std_srvs/Trigger: stop all actuators where they are
#: std_msgs/Float64MultiArray, client -> sim node in lock-step: data = [duration s,
#: commands sent so far]. The sim advances by exactly ``duration`` (whole physics steps,
#: as the in-process twin's ``run``) once it has received that many actuator commands,
#: then publishes the state for the new time; nothing else advances its time.
STEP_TOPIC = "~/step"
#: std_msgs/String (JSON), sim node -> client in lock-step: the answer to a phase request
#: on ``~/step`` (``tensegrity_msgs_py.phase``: the node runs looks until the executor's
#: settle rule ends the phase, or a window of looks runs out).
PHASE_TOPIC = "~/phase"
#: What a trial log records of a robot (with the robot node's own /diagnostics): its
#: state streams, its markers and the commands it was sent.
LOGGED_TOPICS = (ACTUATOR_STATE_TOPIC, ROBOT_STATE_TOPIC, MARKERS_TOPIC, ACTUATOR_COMMAND_TOPIC)
#: How a robot node's diagnostics begins the message of a refused actuator command.
REJECTED_COMMAND = "rejected actuator command"


def placement_prompt_face(prompt: str) -> str | None:
    """The face a :data:`PLACE_PROMPT` asks for; None for another prompt."""
    head, _, tail = PLACE_PROMPT.partition("{face}")
    if not (prompt.startswith(head) and prompt.endswith(tail)):
        return None
    face = prompt[len(head):len(prompt) - len(tail)]
    return face if face in robot_description().face_names() else None


def service_of(node: str, service: str) -> str:
    """The full name of a node's private service: ``service_of("/w0/sim_node",
    RESET_SERVICE)`` is ``/w0/sim_node/reset``."""
    if not service.startswith("~/"):
        return service
    return f"{node.rstrip('/')}/{service[2:]}"


def rejection_text(reason: str) -> str:
    """The diagnostics message of a refused actuator command."""
    return f"{REJECTED_COMMAND}: {reason}"


def is_rejection(message: str) -> bool:
    return message.startswith(REJECTED_COMMAND)
#: The one fixed frame of every message (markers, robot_state, the typed state topics):
#: ``odom``, ground-fixed, z up (REP-103/105; :mod:`.frames` has base_link and the struts).
FRAME_ID = FIXED_FRAME
#: frame_id of the typed state topics: the same fixed frame (it was "ground" before the
#: frames were unified; the axes were always those of FRAME_ID).
GROUND_FRAME_ID = FIXED_FRAME

#: A ~/reset answer starting with this says the robot is unreachable (not a failed reset).
LINK_DOWN = "link down"
#: The hardware node's link diagnostic says this when the firmware that answered after a
#: reconnect is not the one it connected to (other capabilities or another identity):
#: it refuses that robot (link down); a campaign running on it stops.
OTHER_ROBOT = "another robot answered"
#: A robot node's refusal of a command (or a ~/reset) because its actuators are not
#: enabled (a hardware node outside its active lifecycle state): a fault of the run, not
#: a rejection of the trial's command.
NOT_ACTIVE = "actuators not enabled"
#: Prefix of a ~/reset answer when the twin blew up numerically (not a property of the sample).
DIVERGED = "physics diverged"
#: A ~/reset answer starting with this says the robot was placed on its start face; when
#: the reset failed, it did not stay there (the sample is infeasible). A failed reset
#: with any other answer is a fault of the run (homing, an unconfirmed command, the
#: operator), never a property of the sample.
PLACED_ON = "placed on"
#: Longest settling after a reset places the robot on its face [s]: of sim time for the
#: twin (the sim node's ``settle_timeout`` default and every in-process reset), of wall
#: time for the robot (hw_node's ``settle_timeout``): a robot still moving after it did
#: not settle there, and the reset says so (``settled=False``).
RESET_SETTLE_TIMEOUT = 10.0

FACE_NONE = "none"  #: the contact and normal estimates of the ground face disagree
FACE_UNKNOWN = "unknown"  #: the backend cannot observe the ground face


class InterfaceError(ValueError):
    """A message that breaks the interface rules; the text says what to fix."""


# ---- QoS -----------------------------------------------------------------------------
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data: ``reliability`` in {reliable, best_effort},
    ``durability`` in {volatile, transient_local}, history keep-last ``depth``."""

    reliability: str
    durability: str
    depth: int

    def to_rclpy(self):
        """The equivalent ``rclpy.qos.QoSProfile`` (imports rclpy)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.depth,
            reliability={"reliable": ReliabilityPolicy.RELIABLE,
                         "best_effort": ReliabilityPolicy.BEST_EFFORT}[self.reliability],
            durability={"volatile": DurabilityPolicy.VOLATILE,
                        "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[self.durability])


#: Commands must not be lost: reliable, keep last 10.
COMMAND_QOS = QosSpec("reliable", "volatile", 10)
#: Step requests: reliable, in order; one is outstanding at a time.
STEP_QOS = QosSpec("reliable", "volatile", 10)
#: Phase replies: reliable, in order; one is outstanding at a time.
PHASE_QOS = QosSpec("reliable", "volatile", 10)
#: State streams: reliable (they are logged), keep last 100: the writer keeps 10 s of sim
#: time at 10 Hz for retransmission -- 0.4 s of wall time of a 25x twin -- so a logger
#: starved of CPU for a moment loses no sample.
STATE_QOS = QosSpec("reliable", "volatile", 100)
#: Robot state: a stream like the actuator state (published with every state sample), so
#: the same QoS: reliable with the same retransmission depth for the logger, and not
#: latched -- a late joiner gets the next (current) state, never a burst of stale ones.
ROBOT_STATE_QOS = STATE_QOS
#: Typed robot-state topics: the robot state's stream QoS (a plot subscribes like a logger).
ROBOT_TYPED_QOS = ROBOT_STATE_QOS
#: Markers: latched so RViz/Foxglove draw the robot on connect.
MARKERS_QOS = QosSpec("reliable", "transient_local", 10)
DIAGNOSTICS_QOS = QosSpec("reliable", "volatile", 10)
#: The clock: the ROS default QoS (reliable, volatile, keep last 10), so a subscriber
#: with default settings (``ros2 topic echo``, a plain ``create_subscription``) gets it;
#: rclpy's TimeSource (best effort, depth 1) matches a reliable publisher too.
CLOCK_QOS = QosSpec("reliable", "volatile", 10)
#: Global names of earlier versions: a log written then has ``/clock`` for the sim's
#: clock, never a robot topic (:func:`tensegrity_eval.logs.mcaplog.relative_topic`).
LEGACY_GLOBAL_TOPICS = ("/clock",)
#: Operator prompt: latched, so an operator GUI that joins late sees the open question.
OPERATOR_QOS = QosSpec("reliable", "transient_local", 1)
#: Operator answers: volatile (reliable), so a plain ``ros2 topic pub`` (volatile by
#: default) reaches the robot; a latched publisher matches it too.
OPERATOR_RESPONSE_QOS = QosSpec("reliable", "volatile", 10)


@dataclass(frozen=True)
class InterfaceSpec:
    name: str
    kind: str  # "topic" | "service"
    type: str
    direction: str
    qos: QosSpec | None
    units: str
    sim: bool
    hw: bool


#: Every interface of a robot backend (drives the README table and the tests).
INTERFACES: tuple[InterfaceSpec, ...] = (
    InterfaceSpec(ACTUATOR_COMMAND_TOPIC, "topic", "sensor_msgs/msg/JointState", "subscribed",
                  COMMAND_QOS, "position: target length m; velocity: speed m/s (optional)",
                  True, True),
    InterfaceSpec(ACTUATOR_STATE_TOPIC, "topic", "sensor_msgs/msg/JointState", "published",
                  STATE_QOS, "position m, velocity m/s, effort N", True, True),
    InterfaceSpec(ROBOT_STATE_TOPIC, "topic", "diagnostic_msgs/msg/DiagnosticArray", "published",
                  ROBOT_STATE_QOS, "face, settled, centroid m, travel m, node positions m; "
                  "hw: watchdog stops, link sessions, firmware restarts, (de)activations, "
                  "firmware, robot session", True, True),
    InterfaceSpec(ROBOT_NODES_TOPIC, "topic", "geometry_msgs/msg/PoseArray", "published",
                  ROBOT_TYPED_QOS, "node positions m (frame odom, identity orientations; "
                  "no poses where not observed)", True, True),
    InterfaceSpec(ROBOT_CENTROID_TOPIC, "topic", "geometry_msgs/msg/PointStamped", "published",
                  ROBOT_TYPED_QOS, "centroid m (frame odom; NaN where not observed)",
                  True, True),
    InterfaceSpec(ROBOT_FACE_TOPIC, "topic", "std_msgs/msg/String", "published",
                  ROBOT_TYPED_QOS, "face name, 'none' or 'unknown'", True, True),
    InterfaceSpec(MARKERS_TOPIC, "topic", "visualization_msgs/msg/MarkerArray", "published",
                  MARKERS_QOS, "m", True, False),
    InterfaceSpec(DIAGNOSTICS_TOPIC, "topic", "diagnostic_msgs/msg/DiagnosticArray", "published",
                  DIAGNOSTICS_QOS, "-", True, True),
    InterfaceSpec(CLOCK_TOPIC, "topic", "rosgraph_msgs/msg/Clock", "published", CLOCK_QOS,
                  "s (sim time)", True, False),
    InterfaceSpec(OPERATOR_PROMPT_TOPIC, "topic", "std_msgs/msg/String", "published",
                  OPERATOR_QOS, "-", False, True),
    InterfaceSpec(OPERATOR_RESPONSE_TOPIC, "topic", "std_msgs/msg/String", "subscribed",
                  OPERATOR_RESPONSE_QOS, "'ok', 'cancel' or a face name", False, True),
    InterfaceSpec(STEP_TOPIC, "topic", "std_msgs/msg/Float64MultiArray", "subscribed",
                  STEP_QOS, "[duration s, commands sent] or a phase request (lock-step only)",
                  True, False),
    InterfaceSpec(PHASE_TOPIC, "topic", "std_msgs/msg/String", "published", PHASE_QOS,
                  "JSON: id, verdict, end_ns ns, looks (lock-step only)", True, False),
    InterfaceSpec(RESET_SERVICE, "service", "std_srvs/srv/Trigger", "server", None, "-",
                  True, True),
    InterfaceSpec(STOP_SERVICE, "service", "std_srvs/srv/Trigger", "server", None, "-",
                  True, True),
)


# ---- dataclasses ---------------------------------------------------------------------
def _finite(name: str, value: float, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InterfaceError(f"{what} for {name} is not a number: {value!r}") from None
    if not math.isfinite(v):
        raise InterfaceError(f"{what} for {name} is {v!r}; it must be finite")
    return v


@dataclass(frozen=True)
class ActuatorCommand:
    """Target lengths for a subset of actuators A1..A6.

    Attributes:
        targets: actuator name -> target length [m], each within 0.156-0.256 m.
        speeds: actuator name -> slew speed [m/s], 0 < v <= 0.014; missing = 0.014.
        stamp_ns: time of the command [ns] (ROS time of the sender).
    """

    targets: Mapping[str, float]
    speeds: Mapping[str, float] = field(default_factory=dict)
    stamp_ns: int = 0

    @classmethod
    def create(cls, names: Sequence[str], positions: Sequence[float],
               velocities: Sequence[float] = (), stamp_ns: int = 0) -> "ActuatorCommand":
        """Validate raw arrays (as in a JointState) and build a command.

        Raises:
            InterfaceError: unknown or duplicate names, size mismatch, NaN/inf, length
                outside 156-256 mm, speed <= 0 or above 14 mm/s, empty command.
        """
        names = list(names)
        if not names:
            raise InterfaceError("empty command: name[] lists no actuator")
        if len(positions) != len(names):
            raise InterfaceError(f"array size mismatch: {len(names)} names but "
                                 f"{len(positions)} positions")
        if len(velocities) not in (0, len(names)):
            raise InterfaceError(f"array size mismatch: {len(names)} names but {len(velocities)} "
                                 "velocities (give none or one per name)")
        seen = set()
        for n in names:
            if n not in ACTUATOR_NAMES:
                raise InterfaceError(f"unknown actuator {n!r}; valid names are "
                                     f"{', '.join(ACTUATOR_NAMES)}")
            if n in seen:
                raise InterfaceError(f"duplicate actuator {n!r} in one command")
            seen.add(n)
        targets, speeds = {}, {}
        for i, n in enumerate(names):
            L = _finite(n, positions[i], "target length")
            if not ACTUATOR_MIN_LENGTH <= L <= ACTUATOR_MAX_LENGTH:
                raise InterfaceError(
                    f"target length {L * 1e3:.2f} mm for {n} is outside the mechanical range "
                    f"{ACTUATOR_MIN_LENGTH * 1e3:.0f}-{ACTUATOR_MAX_LENGTH * 1e3:.0f} mm")
            targets[n] = L
            if velocities:
                v = _finite(n, velocities[i], "speed")
                if not 0.0 < v <= ACTUATOR_MAX_SPEED + 1e-12:
                    raise InterfaceError(
                        f"speed {v * 1e3:.3f} mm/s for {n} is outside (0, "
                        f"{ACTUATOR_MAX_SPEED * 1e3:.0f}] mm/s")
                speeds[n] = v
        return cls(targets=targets, speeds=speeds, stamp_ns=int(stamp_ns))

    def speed(self, name: str) -> float:
        return self.speeds.get(name, ACTUATOR_MAX_SPEED)


@dataclass(frozen=True)
class ActuatorState:
    """Measured state of all six actuators, in A1..A6 order.

    Attributes:
        lengths: current lengths [m].
        rates: length rates [m/s].
        forces: axial forces [N] (positive = compression); NaN where not measured.
        stamp_ns: time of the measurement [ns].
    """

    lengths: tuple[float, ...]
    rates: tuple[float, ...]
    forces: tuple[float, ...]
    stamp_ns: int = 0

    def __post_init__(self):
        for what, arr in (("lengths", self.lengths), ("rates", self.rates),
                          ("forces", self.forces)):
            if len(arr) != len(ACTUATOR_NAMES):
                raise InterfaceError(f"actuator state needs 6 {what}, got {len(arr)}")

    @property
    def names(self) -> tuple[str, ...]:
        return ACTUATOR_NAMES


@dataclass(frozen=True)
class RobotState:
    """What a backend observes of the whole robot.

    Attributes:
        face: touching-ground face name, or ``"none"`` / ``"unknown"``.
        settled: kinetic energy and centroid speed below the backend's thresholds.
        centroid: mean of the 12 node positions [m] in the fixed frame (odom), or None.
        travel: distance of the centroid from its position at the last reset, in the
            ground plane [m], or None.
        nodes: (12 x 3) node positions [m] or None where not observed.
        source: ``"sim"`` or ``"hw"``.
        stamp_ns: time [ns].
        watchdog_stops: how many times the robot's firmware stopped its actuators because
            the host went silent for 500 ms, since the robot node started (a hardware
            node counts them; None where there is no such watchdog, as in the twin).
        link_sessions: how many times the link to the robot came up (a compatible HELLO
            accepted) since the robot node started: a rise means the link dropped and
            came back, and the robot node's STOP at link-up stopped whatever moved.
        firmware_restarts: how many firmware restarts the robot node detected with the
            link up (the firmware's clock ran backwards: a brown-out, a reset).
        deactivations: how many times the robot node left its active lifecycle state
            (a rise: it was deactivated, which stops the actuators; it still publishes
            its state while inactive, so a trial sees this at once, even when no later
            command of the trial is refused and the node is active again only after it).
        activations: how many times the robot node entered its active lifecycle state
            (a rise: it was deactivated, which stops the actuators, and activated again).
        firmware: the robot's identity as its firmware announced it (version,
            capabilities, actuators, STATE rate), or None where there is none.
        robot_session: which run of the robot node published it (its process and
            start), or None: another value during a trial means the robot node restarted
            -- its counts began again from 0 and its STOP at link-up stopped the gait.
        The five counts (:data:`EPOCH_COUNTS`) are None for the twin: an event that
        raises one of them during a trial interrupted it (its log is tainted).
    """

    face: str
    settled: bool
    centroid: tuple[float, float, float] | None = None
    travel: float | None = None
    nodes: tuple[tuple[float, float, float], ...] | None = None
    source: str = "sim"
    stamp_ns: int = 0
    watchdog_stops: int | None = None
    link_sessions: int | None = None
    firmware_restarts: int | None = None
    deactivations: int | None = None
    activations: int | None = None
    firmware: str | None = None
    robot_session: str | None = None

    def epochs(self) -> dict[str, int]:
        """The counts of :data:`EPOCH_COUNTS` this state carries (none for the twin)."""
        return {k: v for k in EPOCH_COUNTS if (v := getattr(self, k)) is not None}

    @property
    def node_active(self) -> bool | None:
        """Whether the robot node was in its active lifecycle state when it published this
        state (it enters it once more often than it left it), None without the counts
        (the twin): a node that says ``active`` on its ``get_state`` service may still
        have a state of before its activation on the way."""
        if self.activations is None or self.deactivations is None:
            return None
        return self.activations > self.deactivations

    def __post_init__(self):
        valid = set(robot_description().face_names()) | {FACE_NONE, FACE_UNKNOWN}
        if self.face not in valid:
            raise InterfaceError(f"unknown face {self.face!r} in robot state")
        if self.nodes is not None and len(self.nodes) != N_NODES:
            raise InterfaceError(f"robot state needs 12 node positions, got {len(self.nodes)}")


#: The robot-state counts of events that interrupt a trial on a robot (the hardware node
#: counts them from its start; the twin has none): (what happened, what it did), for the
#: reason a tainted trial is recorded with.
EPOCH_COUNTS = {
    "watchdog_stops": ("watchdog stop(s)", "the firmware heard no host frame for 500 ms and "
                       "held the actuators mid-gait: the link stalled"),
    "link_sessions": ("link drop(s) and reconnect(s)", "the robot node's STOP at link-up "
                      "stopped the gait"),
    "firmware_restarts": ("firmware restart(s)", "the firmware's clock ran backwards: its "
                          "targets and any command in flight were lost"),
    "deactivations": ("lifecycle deactivation(s)", "the robot node was deactivated, which "
                      "stops the actuators where they are"),
    "activations": ("lifecycle re-activation(s)", "the robot node was deactivated, which "
                    "stops the actuators, and activated again"),
}

#: A robot node that restarted during a trial (another ``robot_session``, or a count that
#: fell): the key and (what happened, what it did) beside :data:`EPOCH_COUNTS`'.
ROBOT_NODE_RESTART = "robot_node_restarts"
INTERRUPTIONS = {**EPOCH_COUNTS, ROBOT_NODE_RESTART: (
    "robot node restart(s)", "the robot node started again: its STOP at link-up stopped "
    "the gait, and its counts began again from 0")}


def interruptions(base: RobotState, now: RobotState) -> dict[str, int]:
    """What interrupted the robot between its state ``base`` (when a trial began) and
    ``now``, by :data:`INTERRUPTIONS` key: how much each count of :data:`EPOCH_COUNTS`
    rose; a restarted robot node (another session, or a count that fell) as one
    :data:`ROBOT_NODE_RESTART`, whatever its new counts say. Empty: nothing did."""
    b, n = base.epochs(), now.epochs()
    if base.robot_session != now.robot_session or any(v < b.get(k, v) for k, v in n.items()):
        return {ROBOT_NODE_RESTART: 1}
    return {k: v - b.get(k, v) for k, v in n.items() if v > b.get(k, v)}


#: Outcomes of a trial. ``aborted`` (link loss, operator cancel) and ``rejected`` (the
#: backend refused the parameters or the command) trials never count towards a rate.
#: ``infeasible``: the sampled robot cannot stand on the start face (a property of the
#: sample, not of the gait: reported, never counted as a failure of the gait).
#: ``diverged``: the twin blew up numerically on this trial, again on a fresh retry (a
#: deterministic twin diverges again: recorded once, reported per gait, never counted).
class TrialOutcome(StrEnum):
    """How a trial ended (str-valued: a record, a log and a CSV hold the plain text, and
    a member equals its text)."""

    SUCCESS = "success"
    FAILURE = "failure"
    TIMEOUT = "timeout"
    REJECTED = "rejected"
    ABORTED = "aborted"
    INFEASIBLE = "infeasible"
    DIVERGED = "diverged"


#: The outcomes' texts, in :class:`TrialOutcome` order.
TRIAL_OUTCOMES = tuple(o.value for o in TrialOutcome)
#: Outcomes that are recorded but say nothing about the gait: never counted.
NOT_COUNTED = (TrialOutcome.ABORTED, TrialOutcome.REJECTED, TrialOutcome.INFEASIBLE,
               TrialOutcome.DIVERGED)


class RobotKind(StrEnum):
    """Which robot a backend drives (str-valued, as records and node parameters hold it):
    the digital twin or the hardware."""

    SIM = "sim"
    HW = "hw"


@dataclass(frozen=True)
class TrialRecord:
    """One execution of one gait on one sample of the uncertain parameters.

    Attributes:
        campaign: campaign name; trial_id: unique within the campaign.
        gait_id: library gait id; start_face / expected_face / final_face: face names.
        parameters: the sample's uncertain parameters (SI, see parameters.UNCERTAIN).
        seed: campaign seed; outcome: one of TRIAL_OUTCOMES; reason: free text.
        travel: centroid travel in the ground plane [m] (NaN if unknown).
        duration: wall time of the trial [s]; sim_duration: simulated time [s].
        code_version: version string of the code that ran it; backend: "sim" or "hw".
    """

    campaign: str
    trial_id: str
    gait_id: int
    start_face: str
    expected_face: str
    final_face: str
    parameters: Mapping[str, float]
    seed: int
    outcome: str
    reason: str = ""
    travel: float = math.nan
    duration: float = math.nan
    sim_duration: float = math.nan
    code_version: str = ""
    backend: str = "sim"

    def __post_init__(self):
        if self.outcome not in TRIAL_OUTCOMES:
            raise InterfaceError(f"unknown trial outcome {str(self.outcome)!r}; "
                                 f"one of {', '.join(TRIAL_OUTCOMES)}")
        # the plain text, whether given a member or its text (records serialise alike)
        object.__setattr__(self, "outcome", str(TrialOutcome(self.outcome)))

    @property
    def success(self) -> bool:
        return self.outcome == TrialOutcome.SUCCESS

    @property
    def counted(self) -> bool:
        """Whether the trial counts towards a success rate."""
        return self.outcome not in NOT_COUNTED
