"""What the gait executor needs from a robot: the command and state interfaces.

:class:`Backend` is the protocol; :class:`TwinBackend` runs the twin in-process (for the
gait search and for benchmarks), :class:`tensegrity_eval.trial.ros_backend.RosBackend` talks
to a sim node or a hardware node over ROS 2 topics and services. Both exchange exactly
the dataclasses of :mod:`tensegrity_msgs_py.interfaces`.
"""
from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import ActuatorCommand, ActuatorState, RobotState
from tensegrity_msgs_py.ros import interface, topic_qos
from tensegrity_sim.config import RESET_SETTLE_TIMEOUT, SimConfig, SimConfigError
from tensegrity_sim.engine import Physics, PhysicsError

from tensegrity_eval.logs.ros2msg import cdr_bytes


class BackendError(RuntimeError):
    """The backend refused a request (bad parameter, failed reset, lost link)."""


class NotStanding(BackendError):
    """The robot was placed on its start face and did not stay on it: with these
    parameters it cannot stand there. A property of the sample (the trial is
    *infeasible*: logged, not counted, never run again), not a fault of the run."""


class LinkLost(BackendError):
    """The connection to the robot dropped; the trial is aborted, not failed.

    Every subclass is a *fault of the run*, never of the sample: the trial is aborted
    (not logged as a result) and runs again. :attr:`fault` names the class in records
    and summaries."""

    fault = "link lost"


class Diverged(LinkLost):
    """The twin blew up numerically. Neither a failure of the gait nor a property of the
    sample: the trial is aborted (never logged as a result) and the run says so."""

    fault = "physics diverged"


class RobotFault(LinkLost):
    """The robot could not do what the trial needs for a reason of its own (an actuator
    that cannot home, a command the firmware never confirmed, an operator who
    cancelled the placement): aborted and run again, never called infeasible."""

    fault = "robot fault"


class RobotChanged(RobotFault):
    """Another robot answered on the robot's port (the hardware node refused it: other
    capabilities or another identity after a reconnect). The trial is aborted, and the
    campaign stops on this robot: its trials must all be the same robot's (resumable once
    that robot is back)."""

    fault = "robot changed"


class ForeignTraffic(LinkLost):
    """Another node publishes on this robot's topics (before a trial), or a command that
    is not the campaign's own reached the robot during one: the trial is tainted,
    aborted and run again."""

    fault = "foreign traffic"


def fault_reason(e: BaseException) -> str:
    """The reason an aborted attempt is recorded with: its fault class, then the message
    (``link lost: no state from /w0 for 10 s``)."""
    fault = getattr(type(e), "fault", "link lost")
    text = str(e)
    return text if text.startswith(fault) else f"{fault}: {text}"


#: The fault classes of an aborted attempt, as the summaries count them (a lost worker
#: process of the local and Dask engines is counted once per loss, not per trial).
FAULT_CLASSES = ("link lost", "physics diverged", "robot fault", "robot changed",
                 "foreign traffic", "worker lost")


class Backend(Protocol):
    kind: str  #: "sim" or "hw"

    def now(self) -> float:
        """Backend time [s]: sim time for the twin, wall time for the robot."""

    def send(self, cmd: ActuatorCommand) -> None:
        """Send an actuator command (already validated by the caller)."""

    def wait(self, dt: float) -> None:
        """Let ``dt`` seconds of backend time pass, processing incoming state."""

    def take_rejection(self) -> str | None:
        """A command rejection the robot reported since the last call, if any."""

    def run_phase(self, rule, poll: float) -> tuple[str, str] | None:
        """Run a gait phase where the physics is: look every ``poll`` s of backend time
        until ``rule`` (:class:`tensegrity_msgs_py.phase.PhaseRule`) ends it, as the
        executor's own looks would (the same instants, the same states, every state
        handed to the log); (verdict, a rejection's reason or ""). None: this backend
        does not, and the executor looks itself (``executor.look_until``)."""

    def begin_log(self, log) -> None:
        """Start handing every message of the robot to ``log(topic, type, qos, cdr, ns)``."""

    def end_log(self) -> None:
        """Stop, once every message up to the current time has been handed over."""

    def actuator_state(self) -> ActuatorState | None: ...

    def robot_state(self) -> RobotState | None: ...

    def configure(self, values: Mapping[str, Any]) -> None:
        """Set backend parameters (sample parameters, start face); raises BackendError."""

    def reset(self) -> str:
        """Place the robot on its start face and settle; returns a message or raises."""


class TwinBackend:
    """The twin in this process, through the same dataclasses as the ROS interfaces.

    It behaves as a sim node in lock-step: time moves only in :meth:`wait`, a command
    applies at the time it is sent. With a log (:meth:`begin_log`) it records what such a
    node would publish and a graph trial would log -- the same messages, built by
    ``tensegrity_sim.broadcast`` from the same physics states, serialised to the same CDR
    -- under ``namespace`` (the sim node's diagnostics, which carry wall-clock rates, are
    the one thing it has not).

    ``fresh``: every :meth:`configure` starts from the twin's default configuration (the
    design point, no slope direction) updated with the values given, at sim time 0 -- a
    trial's result does not depend on what the twin ran before (bit-identical to a fresh
    twin, tested; the studies' trials: search, transition model, navigation)."""

    kind = "sim"

    def __init__(self, physics: Physics, step: float = 0.02, with_nodes: bool = False,
                 namespace: str = "", fresh: bool = False):
        self.physics = physics
        self.step = step
        self.with_nodes = with_nodes  # node positions in robot_state (navigation needs them)
        self.namespace = namespace.rstrip("/")
        self.fresh = fresh
        self._log: Any = None
        self._broadcast: Any = None
        # (the physics' node array it was read with, the observation) of the state last
        # logged: robot_state() at that state reuses it instead of observing it again
        self._logged_obs: tuple[Any, Any] | None = None

    def now(self) -> float:
        """Sim time on the nanosecond grid of message stamps (as a sim node's clients see it)."""
        return int(round(self.physics.time * 1e9)) * 1e-9

    def send(self, cmd: ActuatorCommand) -> None:
        self.physics.set_targets(cmd.targets, cmd.speeds)
        if self._log is not None:
            from tensegrity_msgs_py.conversions import command_to_msg

            ns = int(round(self.physics.time * 1e9))
            self._write(I.ACTUATOR_COMMAND_TOPIC,
                        command_to_msg(ActuatorCommand(cmd.targets, cmd.speeds, ns)), ns)

    def wait(self, dt: float) -> None:
        self._logged_obs = None
        try:
            self.physics.run(max(dt, self.physics.dt))
        except PhysicsError as e:
            raise Diverged(str(e)) from None
        self._emit()

    def take_rejection(self) -> str | None:
        return None  # commands are validated before they reach the twin

    def run_phase(self, rule, poll: float) -> None:
        return None  # in this process the executor's looks cost no round trip

    def begin_log(self, log) -> None:
        """Hand what a lock-stepped sim node would publish to ``log(topic, type, qos,
        cdr, stamp_ns)`` from now on (a robot state with ``state=`` its domain value, as
        :meth:`~tensegrity_eval.logs.mcaplog.TrialLog.write` takes it)."""
        from tensegrity_sim.broadcast import Broadcast

        self._log, self._broadcast = log, Broadcast()

    def end_log(self) -> None:
        self._log = None

    def _emit(self) -> None:
        """Log the state now as a lock-stepped sim node publishes it: markers with every
        state (after a reset and after every step)."""
        if self._log is None:
            return
        from tensegrity_sim.broadcast import stamp_ns

        ns = stamp_ns(self.physics)
        for topic, msg in self._broadcast.messages(self.physics, 0.0, force_markers=True,
                                                   wanted=_logged):
            # a robot state goes with its domain value: the log derives the typed forms
            # and /tf from it, not from its decode
            self._write(topic, msg, ns, self._broadcast.state
                        if topic == I.ROBOT_STATE_TOPIC else None)
        self._logged_obs = (self.physics.P, self._broadcast.observation)

    def _write(self, topic: str, msg, ns: int, state: RobotState | None = None) -> None:
        kind = interface(topic).type
        self._log(f"{self.namespace}/{topic}", kind, topic_qos(topic), cdr_bytes(msg, kind), ns,
                  state=state)

    def actuator_state(self) -> ActuatorState:
        ph = self.physics
        ns = int(round(ph.time * 1e9))
        return ActuatorState(lengths=tuple(ph.actuator_lengths()), rates=tuple(ph.actuator_rates()),
                             forces=(np.nan,) * 6, stamp_ns=ns)

    def robot_state(self) -> RobotState:
        obs = self._observation()
        return obs.robot_state(with_nodes=self.with_nodes)

    def _observation(self):
        """The physics' observation now: the logged one while the state is the one it
        was made of (the same node array read at the same time), else a new one."""
        ph = self.physics
        if self._logged_obs is not None:
            nodes, obs = self._logged_obs
            if nodes is ph.P and obs.time == ph.time:
                return obs
        return ph.observe()

    def configure(self, values: Mapping[str, Any]) -> None:
        self._logged_obs = None
        if self.fresh:  # every field set: a slope direction an earlier task set does not stay
            design = SimConfig().as_dict()
            design.pop("physics")  # the twin's engine is its own (chosen when it was built)
            values = {**design, **values}
        try:
            self.physics.reconfigure(values)
        except SimConfigError as e:
            raise BackendError(str(e)) from None
        if self.fresh:
            self.physics.time = 0.0

    def reset(self) -> str:
        face = self.physics.config.start_face
        self._logged_obs = None
        try:
            settled, on = self.physics.place(face, RESET_SETTLE_TIMEOUT)
        except PhysicsError as e:
            raise Diverged(str(e)) from None
        self._emit()  # as a sim node publishes after ~/reset
        if not settled or on != face:
            raise NotStanding(f"reset: placed on {face} but settled={settled}, face={on}")
        return f"placed on {face}"


def _logged(topic: str) -> bool:
    """The topics a trial log holds (what a campaign's eval node subscribes to)."""
    return topic in I.LOGGED_TOPICS
