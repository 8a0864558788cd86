"""A robot backend over ROS 2: the sim node or the hardware node, through its topics.

One :class:`RosBackend` per robot (namespace). It subscribes to the robot's state
topics, publishes actuator commands, sets parameters through the node's parameter
services and calls its ``~/reset``. Every message it sends or receives can be handed,
as the CDR bytes that crossed DDS, to a trial log (``self.log``), so a trial's MCAP holds
exactly what went over the wire.

Threading: callbacks run on an executor thread (the caller spins it); :meth:`wait` and
the service calls block the calling thread on a condition variable until the state
they need has arrived.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py import phase as PH
from tensegrity_msgs_py.ros import quiet_publisher_events
# a campaign interrupted while this backend waited: the trial is cut short, never logged
from tensegrity_msgs_py.stop import Interrupted

from tensegrity_eval.trial.ros_watch import RobotWatch
from tensegrity_eval.trial.ros_wire import (STATE_STREAMS, LogFn, header_stamp_ns, markers_stamp_ns,
                                            param_value, recorder_qos)
from tensegrity_eval.trial.backend import (BackendError, Diverged, ForeignTraffic, LinkLost, NotStanding,
                      RobotChanged, RobotFault)

#: Looks a lock-stepped sim node runs per phase request (:meth:`RosBackend.run_phase`),
#: and windows on the way at once: PHASE_AHEAD x PHASE_WINDOW looks' messages at most are
#: unreceived, no more than the markers' writer history holds (MARKERS_QOS depth 10), so
#: every one of them is still there to resend.
PHASE_WINDOW = 5
PHASE_AHEAD = 2


class RosBackend(RobotWatch):
    """Drives one robot node (``<namespace>/<node_name>``) through its interfaces."""

    def __init__(self, node: Node, namespace: str, node_name: str = "sim_node", kind: str = "sim",
                 stale_after: float = 10.0, reset_timeout: float = 120.0):
        self.node = node
        self.ns = namespace.rstrip("/")
        self.kind = kind
        self.target = f"{self.ns}/{node_name}"
        self.stale_after = stale_after
        self.reset_timeout = reset_timeout  # hw: the operator has to place the robot
        self.log: LogFn | None = None
        self._window = (0, 1 << 63)  # stamps [ns] a trial log accepts
        self._rx_robot_ns = -1
        self._rx_markers_ns = -1
        self._cv = threading.Condition()
        # latest (stamp ns, CDR bytes) per state topic, and their parsed forms
        self._raw: dict[str, tuple[int, bytes | None]] = {
            I.ACTUATOR_STATE_TOPIC: (-1, None), I.ROBOT_STATE_TOPIC: (-1, None)}
        self._cache: dict[str, tuple[int, Any]] = {}
        self._last_rx = time.monotonic()
        self._rejection: str | None = None
        self._diag_prefix = self.target
        for topic, tname, cls, qos in STATE_STREAMS:
            node.create_subscription(cls, f"{self.ns}/{topic}",
                                     self._make_cb(topic, tname, cls, qos), recorder_qos(qos),
                                     raw=True)
        node.create_subscription(DiagnosticArray, I.DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 recorder_qos(I.DIAGNOSTICS_QOS), raw=True)
        self._pub = node.create_publisher(JointState, f"{self.ns}/{I.ACTUATOR_COMMAND_TOPIC}",
                                          I.COMMAND_QOS.to_rclpy(),
                                          event_callbacks=quiet_publisher_events())
        #: lock-step: this backend drives the sim node's time (``lockstep`` set through
        #: :meth:`configure`); ``_sent`` counts the commands it published
        self.lockstep = False
        self._sent = 0
        self._step_pub = node.create_publisher(
            Float64MultiArray, I.service_of(f"{self.ns}/{node_name}", I.STEP_TOPIC),
            I.STEP_QOS.to_rclpy(), event_callbacks=quiet_publisher_events())
        #: lock-step phases (:meth:`run_phase`): the sim node's replies not yet taken, by
        #: request id, and the id of the last request
        self._phase_replies: dict[int, PH.PhaseReply] = {}
        self._phase_id = 0
        node.create_subscription(String, I.service_of(f"{self.ns}/{node_name}", I.PHASE_TOPIC),
                                 self._on_phase, I.PHASE_QOS.to_rclpy())
        self._diverged: str | None = None
        self.node_name = node_name
        #: the sim worker process behind this namespace, if this campaign started it
        self.worker: Any = None
        self._reset = node.create_client(Trigger, I.service_of(self.target, I.RESET_SERVICE))
        self._stop: Any = None  # ~/stop client, created on the first halt
        self._params = node.create_client(SetParametersAtomically,
                                          f"{self.target}/set_parameters_atomically")
        self._get_params = node.create_client(GetParameters, f"{self.target}/get_parameters")
        #: each parameter this backend changed, with its value before the first change
        self._saved: dict[str, ParameterValue] = {}
        self._interrupted = False
        #: during a trial (begin_log .. end_log): the commands this backend published that
        #: have not come back over DDS yet, and the ones that came back and were not ours
        self._watching = False
        self._own: dict[tuple, int] = {}
        self._foreign: list[tuple[int, bytes]] = []
        #: the robot's state (its counts of interrupting events, RobotState.epochs():
        #: watchdog stops, link sessions, firmware restarts, (de)activations, and its
        #: node's session) when the trial began: a rise, or another session, during the
        #: trial interrupted its gait
        self._epochs_at_begin: I.RobotState | None = None
        #: the robots (RobotState.firmware) the campaign's trials already logged ran on,
        #: set by the campaign on a resume: a robot that is none of them is refused
        self.robots_logged: frozenset[str] = frozenset()
        #: the hardware node's word that another robot answered on its port (it refused
        #: it): the campaign cannot go on with this robot
        self._other_robot: str | None = None
        #: the robot node's refusal of a command because its actuators are not enabled
        #: (outside the active lifecycle state): a fault of the run
        self._not_active: str | None = None
        self._lifecycle: Any = None  # (get_state client, its request type), made on need

    def interrupt(self, on: bool = True) -> None:
        """While on, every wait of this backend raises :class:`Interrupted` within 0.5 s
        (an interrupted campaign ends its trial threads before it cleans up)."""
        with self._cv:
            self._interrupted = on
            self._cv.notify_all()

    # ---- incoming ------------------------------------------------------------------------
    def qualified(self, topic: str) -> str:
        """The fully qualified name of an interface topic on this robot (as rosbag2 logs it)."""
        return topic if topic.startswith("/") else f"{self.ns}/{topic}"

    @property
    def namespace(self) -> str:
        """The robot's namespace, fully qualified ("/" for the root)."""
        return self.ns or "/"

    def _make_cb(self, topic: str, tname: str, cls, qos: I.QosSpec):
        """Raw callback: read the stamp straight from the CDR header, log the bytes (under
        the topic's fully qualified name), and keep the latest sample; it is deserialized
        only when the executor asks for it."""
        logged = self.qualified(topic)

        def cb(data: bytes) -> None:
            now = time.monotonic()
            stamp = header_stamp_ns(data) if topic != I.MARKERS_TOPIC else markers_stamp_ns(data)
            with self._cv:
                if stamp is None:
                    stamp = self._raw[I.ACTUATOR_STATE_TOPIC][0]
                if topic == I.MARKERS_TOPIC:
                    self._rx_markers_ns = stamp
                log = self.log
                if topic == I.ACTUATOR_COMMAND_TOPIC and self._watching \
                        and not self._take_own(data):
                    # a command that reached the robot during the trial and is not ours:
                    # logged (at the robot's time, whatever its stamp) for the tainted log
                    at = max(self._raw[I.ACTUATOR_STATE_TOPIC][0], 0)
                    self._foreign.append((at, data))
                    if log is not None:
                        log(logged, tname, qos, data, at)
                elif log is not None and self._window[0] <= stamp <= self._window[1]:
                    log(logged, tname, qos, data, stamp)
                if topic != I.ACTUATOR_COMMAND_TOPIC:  # our own echo is no sign of life
                    self._last_rx = now
                if topic in self._raw:
                    self._raw[topic] = (stamp, data)
                    if topic == I.ROBOT_STATE_TOPIC:
                        self._rx_robot_ns = stamp
                self._cv.notify_all()
        return cb

    def _on_phase(self, msg) -> None:
        try:
            reply = PH.PhaseReply.parse(msg.data)
        except PH.PhaseError as e:
            self.node.get_logger().warning(f"{self.target}: {e}")
            return
        with self._cv:
            self._phase_replies[reply.id] = reply  # (cleared as each phase begins)
            self._cv.notify_all()

    def _parsed(self, topic: str):
        with self._cv:
            stamp, data = self._raw[topic]
            cached = self._cache.get(topic)
        if data is None:
            return None
        if cached is not None and cached[0] == stamp:
            return cached[1]
        value: Any
        if topic == I.ACTUATOR_STATE_TOPIC:
            value = C.actuator_state_from_msg(deserialize_message(data, JointState))
        else:
            value = C.robot_state_from_msg(deserialize_message(data, DiagnosticArray))
        with self._cv:
            self._cache[topic] = (stamp, value)
        return value













    # ---- trial logs ------------------------------------------------------------------------
    def begin_log(self, log: LogFn) -> None:
        """Log every message stamped from now on into ``log`` (until :meth:`end_log`),
        and watch the robot's command topic: every command that reaches it must be one
        this backend sends (:meth:`take_foreign`)."""
        with self._cv:
            # from the next stamp on: a late message of the time the last trial ended at
            # belongs to that trial (the in-process log starts the same way)
            self._window = (int(round(self.now() * 1e9)) + 1, 1 << 63)
            self.log = log
            self._watching, self._own, self._foreign = True, {}, []
            self._epochs_at_begin = None
            self._not_active = None
            if self.kind == RobotKind.HW:  # only a robot has the counts
                # its counts now are the trial's base, taken again once a reset has
                # placed the robot (:meth:`reset`)
                self._epochs_in_trial()

    def end_log(self, timeout: float = 5.0) -> None:
        """Close the window at the current time, once the state streams have caught up
        with it (messages are assigned to trials by stamp, not by arrival)."""
        end = int(round(self.now() * 1e9))
        deadline = time.monotonic() + timeout
        with self._cv:
            self._window = (self._window[0], end)
            # lock-step: the markers go out with every state, so they are awaited too
            while (self._rx_robot_ns < end or (self.lockstep and self._rx_markers_ns < end)) \
                    and time.monotonic() < deadline and not self._interrupted:
                self._cv.wait(0.05)
            # our own commands have come back (a late echo is not mistaken for another's)
            while any(self._own.values()) and time.monotonic() < deadline \
                    and not self._interrupted:
                self._cv.wait(0.05)
            self.log = None
            self._window = (0, 1 << 63)
            self._watching = False



    def _check_alive(self) -> None:
        if self._interrupted:
            raise Interrupted(message=f"campaign interrupted; {self.target} left")
        if self._other_robot is not None:
            raise RobotChanged(f"{self._other_robot}; the campaign stops (its trials are "
                               "this robot's)")
        if self.worker is not None and not self.worker.alive():
            raise LinkLost(f"sim worker {self.ns} {self.worker.exit_text()}")

    def recover(self, timeout: float = 60.0) -> None:
        """Restart this backend's sim worker after it died and wait until it answers.
        Raises BackendError when there is no worker to restart (a user's robot)."""
        if self.worker is None:
            raise BackendError(f"{self.target} is not a worker this campaign started")
        self.worker.restart()
        with self._cv:  # the new process starts its own sim time
            self._raw = {k: (-1, None) for k in self._raw}
            self._cache.clear()
            self._rx_robot_ns = self._rx_markers_ns = -1
            self._last_rx = time.monotonic()
        if not self.wait_ready(timeout):
            raise BackendError(f"restarted sim worker {self.ns} did not answer within {timeout:g} s")

    # ---- Backend protocol ------------------------------------------------------------------
    def now(self) -> float:
        with self._cv:
            stamp = self._raw[I.ACTUATOR_STATE_TOPIC][0]
        return stamp * 1e-9 if stamp >= 0 else 0.0

    def wait_ready(self, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        # the node's services, polled at 20 Hz (rclpy's wait_for_service sleeps 0.25 s
        # between looks, one service after the other)
        services = (self._reset, self._params, self._get_params)
        while not all(c.service_is_ready() for c in services):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)
        while True:
            with self._cv:
                ready = (self._raw[I.ACTUATOR_STATE_TOPIC][1] is not None
                         and self._pub.get_subscription_count() > 0)
            if ready:
                self._learn_stepping(max(1.0, deadline - time.monotonic()))
                # a robot still activating (hw_node's autostart) is not ready: its first
                # activation would fall inside the first trial
                return self.kind != RobotKind.HW or self.wait_active(max(1.0, deadline - time.monotonic()))
            with self._cv:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
            # a sim node in lock-step publishes only when asked: a zero step asks for
            # the current state (a free-running one ignores it)
            self._step_pub.publish(Float64MultiArray(data=[0.0, 0.0]))
            with self._cv:
                self._cv.wait(min(left, 0.1))

    def parameter(self, name: str, timeout: float = 10.0) -> Any:
        """The value of the robot node's parameter ``name`` (None if it has none)."""
        from rclpy.parameter import parameter_value_to_python

        res = self._call(self._get_params, GetParameters.Request(names=[name]), timeout)
        v = res.values[0] if res.values else None
        if v is None or v.type == ParameterType.PARAMETER_NOT_SET:
            return None
        return parameter_value_to_python(v)

    def _learn_stepping(self, timeout: float) -> None:
        """Whether the node runs in lock-step (its ``lockstep`` parameter; a hardware node
        has none): a node started so is driven so by any client."""
        try:
            res = self._call(self._get_params, GetParameters.Request(names=["lockstep"]), timeout)
        except BackendError:
            return
        v = res.values[0] if res.values else None
        self.lockstep = bool(v is not None and v.type == ParameterType.PARAMETER_BOOL
                             and v.bool_value)
        if self.lockstep:  # set it again: the node counts our commands from 0 from here
            try:
                self._set([ParameterMsg(name="lockstep", value=param_value(True))], timeout)
            except BackendError:
                return
            self._sent = 0

    def send(self, cmd: I.ActuatorCommand) -> None:
        msg = C.command_to_msg(I.ActuatorCommand(cmd.targets, cmd.speeds,
                                                 int(round(self.now() * 1e9))))
        with self._cv:
            if self._watching:
                key = self._command_key(msg)
                self._own[key] = self._own.get(key, 0) + 1
        self._pub.publish(msg)
        self._sent += 1

    def wait(self, dt: float) -> None:
        """Let ``dt`` of sim time pass. Free-running: wait for the state of that time.
        Lock-step: ask the sim node to advance by exactly ``dt`` once it has every
        command sent so far (so DDS delivery order cannot change what it simulates) and
        wait for the actuator and robot state of the new time."""
        raw = self._raw
        if not self.lockstep:
            target = self.now() + dt
            self._wait_for(lambda: raw[I.ACTUATOR_STATE_TOPIC][0] * 1e-9 >= target - 1e-9)
            return
        with self._cv:
            before = raw[I.ACTUATOR_STATE_TOPIC][0]
            self._last_rx = time.monotonic()
        self._step_pub.publish(Float64MultiArray(data=[float(dt), float(self._sent)]))
        self._wait_for(lambda: raw[I.ACTUATOR_STATE_TOPIC][0] > before
                       and raw[I.ROBOT_STATE_TOPIC][0] == raw[I.ACTUATOR_STATE_TOPIC][0])

    def run_phase(self, rule: PH.PhaseRule, poll: float) -> tuple[str, str] | None:
        """Lock-step: the sim node runs the phase itself -- a look every ``poll`` s, the
        executor's rule on each look's state -- in windows of :data:`PHASE_WINDOW` looks,
        one request and one reply each, :data:`PHASE_AHEAD` windows asked for at once so
        that the node steps while this side logs. The looks' messages are logged as they arrive; a
        window counts as done once its reply, its last state and its markers are here (so
        at most PHASE_AHEAD windows of messages are on the way: within every writer's
        history).
        A request asked for ahead of a phase that ended is refused by the node and its
        reply ignored. Not lock-stepped (hardware, a free-running sim): None, the
        executor looks itself."""
        if not self.lockstep:
            return None
        raw = self._raw
        pending: deque[int] = deque()

        def ask(resume: bool) -> None:
            with self._cv:
                self._phase_id += 1
                rid = self._phase_id
                self._last_rx = time.monotonic()
            pending.append(rid)
            self._step_pub.publish(Float64MultiArray(data=PH.PhaseRequest(
                poll, self._sent, rule.t_cmd, rule.limit, PHASE_WINDOW, rid, resume).data()))

        with self._cv:
            self._phase_replies.clear()
        for k in range(PHASE_AHEAD):
            ask(k > 0)
        while True:
            rid = pending.popleft()

            def answered(rid: int = rid) -> bool:
                r = self._phase_replies.get(rid)
                return (r is not None
                        and (r.verdict == PH.REFUSED  # (no look was run)
                             or (raw[I.ACTUATOR_STATE_TOPIC][0] >= r.end_ns
                                 and raw[I.ROBOT_STATE_TOPIC][0] >= r.end_ns
                                 and self._rx_markers_ns >= r.end_ns)))
            self._wait_for(answered)
            with self._cv:
                reply = self._phase_replies.pop(rid)
            if reply.verdict == PH.REFUSED:
                raise BackendError(f"{self.target} refused the phase: {reply.reason}")
            if reply.verdict == PH.CONTINUE:
                ask(True)
                continue
            if reply.verdict == PH.REJECTED:
                self.take_rejection()  # the same rejection, heard on its diagnostics
            return reply.verdict, reply.reason

    def _wait_for(self, done: Callable[[], bool]) -> None:
        """Wait (on incoming state) until ``done()``; a dead worker, a diverged twin or
        ``stale_after`` s without any message end the wait."""
        with self._cv:
            while not done():
                self._check_alive()
                self._check_foreign()
                if self._watching and self.kind == RobotKind.HW:  # only a robot has the counts
                    self._check_epochs()
                if self._not_active is not None:
                    why, self._not_active = self._not_active, None
                    raise RobotFault(f"{self.target} refused a command: {why}")  # not active
                if self._diverged is not None:
                    why, self._diverged = self._diverged, None
                    raise Diverged(why)
                if time.monotonic() - self._last_rx > self.stale_after:
                    raise LinkLost(f"no state from {self.ns or '/'} for {self.stale_after:g} s")
                self._cv.wait(0.2)

    def take_rejection(self) -> str | None:
        """The robot's last 'rejected actuator command' diagnostic, once. A refusal
        because the robot's actuators are not enabled (a hardware node deactivated) is
        no rejection of the command: it raises RobotFault (the trial is aborted)."""
        with self._cv:
            r, self._rejection = self._rejection, None
            refused, self._not_active = self._not_active, None
        if refused is not None:
            raise RobotFault(f"{self.target} refused a command: {refused}")
        return r

    def actuator_state(self) -> I.ActuatorState | None:
        return self._parsed(I.ACTUATOR_STATE_TOPIC)

    def robot_state(self) -> I.RobotState | None:
        return self._parsed(I.ROBOT_STATE_TOPIC)

    def _call(self, client, request, timeout: float):
        self._check_alive()
        fut = client.call_async(request)
        done = threading.Event()
        fut.add_done_callback(lambda _: done.set())
        deadline = time.monotonic() + timeout
        while not done.wait(min(0.5, max(0.0, deadline - time.monotonic()))):
            try:
                self._check_alive()
            except LinkLost:
                client.remove_pending_request(fut)
                raise
            if time.monotonic() >= deadline:
                client.remove_pending_request(fut)
                raise LinkLost(f"{client.srv_name} did not answer within {timeout:g} s")
        if fut.exception() is not None:
            raise BackendError(f"{client.srv_name} failed: {fut.exception()}")
        return fut.result()

    def halt(self, timeout: float = 3.0) -> str:
        """Stop the robot where it is, best effort: the hardware node's ``~/stop``
        (STOP frame), a sim node a command holding its last measured lengths. A node
        whose process is gone, or that sent nothing for ``stale_after``, is not told to
        hold (nothing would hold) and the text says so."""
        if self.worker is not None and not self.worker.alive():
            return (f"no hold commanded: {self.worker.exit_text()}"
                    + ("; the firmware watchdog stops the actuators 500 ms after the last "
                       "heartbeat" if self.kind == RobotKind.HW else ""))
        silent = time.monotonic() - self._last_rx
        if self.kind != RobotKind.HW and silent > self.stale_after:
            return (f"no hold commanded: no state from {self.ns or '/'} for {silent:.0f} s "
                    "(the node is gone or hung)")
        try:
            if self.kind == RobotKind.HW:
                if self._stop is None:
                    self._stop = self.node.create_client(
                        Trigger, I.service_of(self.target, I.STOP_SERVICE))
                res = self._call(self._stop, Trigger.Request(), timeout)
                return f"stop: {res.message}" if res.success else f"stop refused: {res.message}"
            a = self.actuator_state()
            if a is None:
                return "no actuator state: could not command a hold"
            self.send(I.ActuatorCommand({n: min(max(v, I.ACTUATOR_MIN_LENGTH),
                                                I.ACTUATOR_MAX_LENGTH)
                                         for n, v in zip(I.ACTUATOR_NAMES, a.lengths, strict=True)}))
            return "actuators held at their measured lengths"
        except BackendError as e:
            return f"stop not confirmed: {e}"

    def configure(self, values: Mapping[str, Any], timeout: float = 30.0) -> None:
        """Set ``values`` atomically; the value each had before this backend first changed
        it is kept for :meth:`restore`."""
        new = [k for k in values if k not in self._saved]
        if new:
            req = GetParameters.Request(names=new)
            got = self._call(self._get_params, req, timeout).values
            self._saved.update({k: v for k, v in zip(new, got, strict=True)
                                if v.type != ParameterType.PARAMETER_NOT_SET})
        self._set([ParameterMsg(name=k, value=param_value(v)) for k, v in values.items()],
                  timeout)
        if "lockstep" in values:
            self.lockstep, self._sent = bool(values["lockstep"]), 0

    def restore(self, timeout: float = 30.0) -> list[str]:
        """Set every parameter :meth:`configure` changed back to its value before the
        first change (a robot this campaign did not start is left as it was found).
        Returns the names restored."""
        if not self._saved:
            return []
        saved = dict(self._saved)
        self._set([ParameterMsg(name=k, value=v) for k, v in saved.items()], timeout)
        self._saved.clear()
        if "lockstep" in saved:
            self.lockstep = saved["lockstep"].bool_value
        return sorted(saved)

    def _set(self, params: list, timeout: float) -> None:
        req = SetParametersAtomically.Request()
        req.parameters = params
        res = self._call(self._params, req, timeout).result
        if not res.successful:
            raise BackendError(f"{self.target} rejected parameters: {res.reason}")

    def reset(self, timeout: float | None = None) -> str:
        timeout = self.reset_timeout if timeout is None else timeout
        foreign = self.foreign_publishers()
        if foreign:
            raise ForeignTraffic(f"{', '.join(foreign)} also publish(es) on {self.ns or '/'}'s "
                                 "topics; their messages would mix into this robot's trial "
                                 "logs (another campaign or robot node in this namespace?)")
        self._check_robot_logged()
        before = self.now()
        res = self._call(self._reset, Trigger.Request(), timeout)
        if not res.success and res.message.startswith(I.LINK_DOWN):
            raise LinkLost(res.message)
        if not res.success and res.message.startswith(I.DIVERGED):
            raise Diverged(res.message)
        # the robot state the executor starts from must be one published after the reset
        answered = time.monotonic()
        deadline = answered + timeout
        with self._cv:
            while self._raw[I.ROBOT_STATE_TOPIC][0] * 1e-9 <= before:
                self._check_alive()
                now = time.monotonic()
                if now > deadline:
                    raise LinkLost(f"no robot state from {self.ns or '/'} after reset")
                # nothing at all since the answer (a link that dropped right after it):
                # lost now, not after reset_timeout (900 s on hardware)
                if now - max(self._last_rx, answered) > self.stale_after:
                    raise LinkLost(f"no message from {self.ns or '/'} for "
                                   f"{self.stale_after:g} s after reset")
                self._cv.wait(0.1)
            if self._watching and self.kind == RobotKind.HW:
                # the trial starts on the robot the reset placed: what interrupted it
                # before (a reboot that outlasted the last trial, whose homing and
                # placement the reset waited out and confirmed) is not this trial's
                self._epochs_at_begin = None
                self._epochs_in_trial()
        if not res.success:
            if res.message.startswith(I.PLACED_ON):  # placed, and did not hold the face
                raise NotStanding(f"reset failed: {res.message}")
            # homing, a command the robot never confirmed, the operator: the run's fault
            raise RobotFault(f"reset failed: {res.message}")
        return res.message
