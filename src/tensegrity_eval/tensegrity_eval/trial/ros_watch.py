"""What a robot backend watches besides the states it reads: commands on its robot's
topic that it did not publish (another publisher: the trial is not the gait's), the
robot's interrupting events (its epochs: watchdog stops, link sessions, firmware
restarts, (de)activations, its node's session) and identity, the robot node's
diagnostics (a refusal, a divergence, another robot on the port, actuators not enabled)
and its lifecycle state.

:class:`RobotWatch` is the part of :class:`~.ros_backend.RosBackend` that does this: a
base class whose state the backend sets up (``RosBackend.__init__``) and whose
abstract methods it provides.
"""
from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import RobotKind

from tensegrity_eval.trial.backend import ForeignTraffic, LinkLost, RobotChanged, RobotFault
from tensegrity_eval.trial.ros_wire import DIAGNOSTICS_TYPE, STATE_STREAMS, UNKNOWN_NODE, LogFn


class RobotWatch(ABC):
    """Foreign commands, the robot's epochs and identity, its diagnostics and lifecycle,
    for :class:`~.ros_backend.RosBackend` (which sets the state below)."""

    node: Node
    ns: str
    kind: str
    target: str
    node_name: str
    log: LogFn | None
    robots_logged: frozenset[str]
    _cv: threading.Condition
    _diag_prefix: str
    _diverged: str | None
    _epochs_at_begin: I.RobotState | None
    _foreign: list[tuple[int, bytes]]
    _lifecycle: Any
    _not_active: str | None
    _other_robot: str | None
    _own: dict[tuple, int]
    _raw: dict[str, tuple[int, bytes | None]]
    _rejection: str | None
    _window: tuple[int, int]

    @abstractmethod
    def robot_state(self) -> I.RobotState | None:
        """The latest robot state (None before the first)."""

    @abstractmethod
    def _call(self, client, request, timeout: float):
        """A service call's response (None when it did not answer within ``timeout`` s)."""

    @abstractmethod
    def _check_alive(self) -> None:
        """Raise when the backend cannot go on (interrupted, another robot, link lost)."""

    def _on_diagnostics(self, data: bytes) -> None:
        log = self.log
        msg = deserialize_message(data, DiagnosticArray)
        mine = [s for s in msg.status if s.name.startswith(self._diag_prefix)]
        for s in mine:
            if s.name == f"{self.target}: link":  # another robot on its port, or not (now)
                with self._cv:
                    self._other_robot = s.message if I.OTHER_ROBOT in s.message else None
                    self._cv.notify_all()
            if I.is_rejection(s.message) and I.NOT_ACTIVE in s.message:
                with self._cv:
                    self._not_active = s.message
                    self._cv.notify_all()
            elif I.is_rejection(s.message):
                with self._cv:
                    self._rejection = s.message
                    self._cv.notify_all()
            elif s.message.startswith(I.DIVERGED):
                with self._cv:
                    self._diverged = s.message
                    self._cv.notify_all()
        stamp = C.ns_from_time(msg.header.stamp)
        if mine and log is not None and self._window[0] <= stamp <= self._window[1]:
            log(I.DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE, I.DIAGNOSTICS_QOS, data, stamp)

    # ---- whose commands reach the robot ------------------------------------------------
    @staticmethod
    def _command_key(msg: JointState) -> tuple:
        """What identifies a command on the wire: stamp, names, targets and speeds (rclpy's
        serialize_message may leave trailing bytes that the DDS sample has not)."""
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.name),
                tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))

    def _take_own(self, data: bytes) -> bool:
        """Whether ``data`` (a command seen on the robot's command topic) is one this
        backend published during the trial (each of ours is matched once). Call with
        the condition held."""
        try:
            key = self._command_key(deserialize_message(data, JointState))
        except Exception:  # noqa: BLE001 - undecodable: certainly not ours
            return False
        n = self._own.get(key, 0)
        if n <= 0:
            return False
        self._own[key] = n - 1
        return True

    def take_foreign(self) -> list[tuple[int, bytes]]:
        """The commands not published by this backend that reached the robot's command
        topic during the last trial, as (robot time ns, CDR bytes); cleared."""
        with self._cv:
            out, self._foreign = self._foreign, []
        return out

    def foreign_text(self, commands: list[tuple[int, bytes]]) -> str:
        """Why a trial with ``commands`` from others is tainted, naming who publishes."""
        who = self.foreign_publishers(topics=(I.ACTUATOR_COMMAND_TOPIC,), settle=0.5)
        return (f"{len(commands)} actuator command(s) not sent by this campaign reached "
                f"{self.ns or '/'} during the trial (publishers on its command topic: "
                f"{', '.join(who) if who else 'gone by the end of the trial'}); the trial "
                "is tainted and runs again")

    def _check_foreign(self) -> None:
        """During a trial: a command of another publisher ends the trial at once."""
        if self._foreign:
            raise ForeignTraffic(self.foreign_text(list(self._foreign)))

    # ---- events of the robot that interrupt a trial ----------------------------------------
    def _epochs_in_trial(self) -> dict[str, int]:
        """What interrupted the robot since the trial began (a watchdog stop, a link drop
        and reconnect, a firmware restart, a lifecycle change, a restart of the robot
        node: :func:`~tensegrity_msgs_py.interfaces.interruptions`), by how often; the
        first state with counts is the trial's base. Call with the condition held."""
        try:
            rs = self.robot_state()
        except Exception:  # noqa: BLE001 - a malformed state is not ours to judge here
            return {}
        if rs is None or not rs.epochs():
            return {}
        if self._epochs_at_begin is None:
            self._epochs_at_begin = rs
            return {}
        return I.interruptions(self._epochs_at_begin, rs)

    def _check_epochs(self) -> None:
        """During a trial: an event that interrupted the robot ends the trial at once."""
        events = self._epochs_in_trial()
        if events:
            raise RobotFault(self.epochs_text(events))

    def epochs_text(self, events: Mapping[str, int]) -> str:
        """Why a trial during which ``events`` (count by EPOCH_COUNTS key) happened is
        tainted."""
        what = ", ".join(f"{n} {I.INTERRUPTIONS[k][0]}" for k, n in events.items())
        how = "; ".join(I.INTERRUPTIONS[k][1] for k in events)
        return (f"{what} of {self.ns or '/'} during the trial ({how}); the trial is tainted "
                "and runs again")

    def take_robot_fault(self) -> str | None:
        """Why the last trial was interrupted by the robot, whatever its outcome looked
        like (None: it was not): an event of EPOCH_COUNTS during it (the robot's state up
        to the end of the trial, which :meth:`end_log` waits for), or a command refused
        because the robot's actuators were not enabled; cleared."""
        with self._cv:
            events = self._epochs_in_trial() if self._epochs_at_begin is not None else {}
            self._epochs_at_begin = None
            refused, self._not_active = self._not_active, None
        if events:
            return self.epochs_text(events)
        if refused is not None:
            return f"{self.target} refused a command: {refused}"
        return None

    def wait_active(self, timeout: float) -> bool:
        """Wait (up to ``timeout`` s) until the robot node is in its active lifecycle
        state -- a deactivated hardware node is paused by its operator -- asking its
        ``get_state`` service, and until a robot state it published since says so too
        (:attr:`~tensegrity_msgs_py.interfaces.RobotState.node_active`: the next trial's
        base must count the activation, or the activation is taken for one during the
        trial); True once both are (a node without lifecycle services: at once). A stop
        signal ends the wait (Interrupted)."""
        if self._lifecycle is None:
            from lifecycle_msgs.srv import GetState

            self._lifecycle = (self.node.create_client(GetState, f"{self.target}/get_state"),
                               GetState.Request)
        client, request = self._lifecycle
        if not client.wait_for_service(timeout_sec=min(timeout, 5.0)):
            return True  # not a managed node: nothing to wait for
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            with self._cv:
                asked = self._raw[I.ROBOT_STATE_TOPIC][0]
            try:
                active = self._call(client, request(), min(5.0, left)).current_state.label \
                    == "active"
            except LinkLost:
                active = False  # no answer in time: ask again
            if active and self._state_says_active(asked, deadline):
                return True
            with self._cv:
                self._cv.wait(0.5)

    def _state_says_active(self, after_ns: int, deadline: float) -> bool:
        """Wait (until ``deadline``, monotonic) for a robot state stamped after
        ``after_ns`` that was published by an active robot node (or carries no lifecycle
        counts); False: none came, or the node is no longer active."""
        with self._cv:
            while True:
                self._check_alive()
                stamp = self._raw[I.ROBOT_STATE_TOPIC][0]
                if stamp > after_ns:
                    try:
                        rs = self.robot_state()
                    except Exception:  # noqa: BLE001 - a malformed state says nothing
                        rs = None
                    if rs is not None and rs.node_active is not False:
                        return True
                    after_ns = stamp  # an inactive node's (or a bad) state: the next one
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.1))

    # ---- whose traffic this is ---------------------------------------------------------
    def foreign_publishers(self, topics: tuple[str, ...] | None = None,
                           settle: float = 2.0) -> list[str]:
        """Nodes other than ``<namespace>/<node_name>`` publishing on this robot's state
        and command topics (another campaign, a stray robot node): their messages would
        land in this robot's trial logs, so a trial does not run while there are any."""
        mine = (self.ns or "/", self.node_name)
        me = (self.node.get_namespace(), self.node.get_name())
        deadline = time.monotonic() + settle
        names = topics if topics is not None else tuple(t for t, _, _, _ in STATE_STREAMS)
        while True:
            out, unknown = set(), False
            for topic in names:
                for info in self.node.get_publishers_info_by_topic(f"{self.ns}/{topic}"):
                    if info.node_name == UNKNOWN_NODE:
                        unknown = True  # its participant is still being discovered
                        continue
                    who = (info.node_namespace.rstrip("/") or "/", info.node_name)
                    if who != mine and (topic != I.ACTUATOR_COMMAND_TOPIC or
                                        (info.node_namespace, info.node_name) != me):
                        out.add(f"{who[0].rstrip('/')}/{who[1]}")
            if out or not unknown or time.monotonic() > deadline:
                # an endpoint whose node stays unknown for 2 s (a restarted worker's old
                # participant until its lease ends) cannot be attributed: not refused
                return sorted(out)
            time.sleep(0.1)

    def _check_robot_logged(self) -> None:
        """A resumed campaign's trials are all one robot's: before a reset, the robot
        here must be the one the logged trials name (RobotChanged: the campaign stops)."""
        if self.kind != RobotKind.HW or not self.robots_logged:
            return
        try:
            rs = self.robot_state()
        except Exception:  # noqa: BLE001 - a malformed state names no robot
            rs = None
        if rs is not None and rs.firmware and rs.firmware not in self.robots_logged:
            raise RobotChanged(
                f"resume refused: the campaign's logged trials ran on "
                f"{' / '.join(sorted(self.robots_logged))}; {self.ns or '/'} is {rs.firmware}"
                " -- resume with that robot, or give this one its own --out")
