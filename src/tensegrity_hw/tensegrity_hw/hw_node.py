"""``ros2 run tensegrity_hw hw_node``: the physical robot behind the same interfaces as
the twin (tensegrity_msgs_py.interfaces), over the STM32 serial protocol.

* ``actuator_command`` -> validated (interface rules) and clamped to the wire range,
  then SET_TARGETS with ACK and retry; a rejected command is reported on /diagnostics
  and never reaches the wire. Latest wins: one SET_TARGETS is on the wire at a time, a
  command arriving meanwhile replaces the one waiting (counted ``superseded_commands``;
  the middleware's own drops, where it reports them, ``lost_commands``). A command
  without ACK is *unconfirmed* (it may have been applied) and STATE then decides whether
  it is in effect; "not delivered" means it never left the host.
* ``actuator_state`` from every STATE frame (stamped with this node's clock);
  ``robot_state``: the ground face from the IMU when the board has one, else ``unknown``
  (or the face the operator entered); settled = no actuator moving for 0.5 s and, with an
  IMU, a still 1 g reading. An actuator moves while the firmware says so *and* its length
  still changes: one that stopped short of its target (a position-feedback error, a load,
  an end stop) is quiet after 0.5 s, as it is to an operator's eye.
* ``/diagnostics``: link up/down (up = a compatible HELLO came), stale state, firmware
  faults, battery, link and command counters, STATE frames refused (bad values). A
  firmware watchdog stop (the link went quiet for 500 ms: the actuators hold until the
  next command) is counted, as ``watchdog_stops`` there and in every ``robot_state``, so
  a campaign can tell that a trial was interrupted.
* ``~/stop``: emergency stop (STOP frame); on link loss: ERROR, and STOP once the link is
  back (it reconnects with back-off by itself); a command waits for that STOP.
* ``~/reset``: homes the actuators to 200 mm and asks the operator (``operator_prompt``,
  answered on ``operator_response`` -- the CLI does both) to place the robot on
  ``start_face``; it then waits for the robot to settle (at most ``settle_timeout``: past
  it the answer is ``settled=False``, an infeasible trial) and, with an IMU, checks the
  face it rests on. Without an IMU the operator is also
  asked for the observed face when the actuators are back at 200 mm after a move.

A managed (lifecycle) node, as ROS drivers are (``ros2 lifecycle get|set /hw_node ...``):

* unconfigured: parameters only; no port is open;
* ``configure``: opens the port and waits up to ``hello_timeout`` for a compatible HELLO
  (the firmware's version and actuator count checked); without one the transition fails
  and the port is closed again. Inactive: state, robot state and diagnostics are
  published, the heartbeat runs (a thread, sending while the executor is alive:
  :mod:`.heartbeat`); ``~/stop`` works;
* ``activate``: the actuators are enabled: ``actuator_command`` and ``~/reset`` are served.
  Outside the active state a command is refused (reported on /diagnostics, never sent);
* ``deactivate``: STOP (the actuators stop and hold where they are), commands refused;
* ``cleanup`` / ``shutdown``: the port is closed.

``autostart`` (default true) configures and activates the node when it starts (trying
the configure again a second after each failed try while no robot answers), so ``ros2 run`` and the
campaign tools work unchanged; ``-p autostart:=false`` leaves it unconfigured.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import deque

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.conversions import (actuator_state_to_msg, command_from_msg,
                                            diagnostic_array, diagnostic_status)
from tensegrity_msgs_py.settings import Setting, SettingError, Settings
from tensegrity_msgs_py.node_params import (ParameterGate,
                                            accept_integers_for_floats, declare_parameters,
                                            override_values, usage,
                                            wants_help, warn_unknown_overrides)
from tensegrity_msgs_py.ros import RobotStatePublisher, create_publisher, create_subscription
from tensegrity_msgs_py.stop import init_rclpy, shutdown_rclpy
from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from . import protocol
from .commands import ARRIVAL_TOLERANCE, CommandSlot, Reconciler
from .heartbeat import LivenessGate
from .imu import Stillness, face_from_accel
from .state_gate import StateGate
from .transport import REFUSED, CommandRejected, CommandUnconfirmed, LinkError, SerialLink

LOW_BATTERY_V = 6.6  #: 2S LiPo under load

PARAMETERS = (
    Setting("port", "socket://127.0.0.1:5760", "pyserial URL of the robot: /dev/rfcomm0, "
            "/dev/ttyUSB0, /dev/pts/N, socket://host:port", read_only=True),
    Setting("baudrate", 115200, "UART baud rate", "Bd", 1200, 4_000_000, read_only=True),
    Setting("start_face", DEFAULT_START_FACE, "face the operator places the robot on at ~/reset",
            choices=tuple(robot_description().face_names())),
    Setting("heartbeat_rate", 10.0, "HEARTBEAT rate (the firmware watchdog fires after "
            "500 ms of silence)", "Hz", 5.0, 100.0, read_only=True),
    Setting("stale_timeout", 0.3, "firmware state older than this is STALE", "s", 0.05, 10.0),
    Setting("link_wait", 20.0, "~/reset: how long a link that is down (a robot rebooting, a "
            "Bluetooth reconnect) is waited for before the reset answers link down", "s", 0.0,
            600.0),
    Setting("settle_timeout", I.RESET_SETTLE_TIMEOUT, "~/reset: how long the robot may take "
            "to settle after the operator's answer (no actuator moving and, with an IMU, a "
            "still 1 g reading) before its face is read; past it the reset answers "
            "settled=False and the trial is infeasible, as the twin's reset does after as "
            "long in sim time", "s", 0.1, 120.0),
    Setting("operator_timeout", 600.0, "how long to wait for the operator's answer", "s",
              1.0, 86400.0),
    Setting("ack_timeout", 0.1, "wait for the ACK of SET_TARGETS / STOP before resending",
            "s", 0.02, 2.0, read_only=True),
    Setting("retries", 3, "resends (same seq) before a command is unconfirmed", "", 0, 10,
            read_only=True),
    Setting("max_state_rate", 100.0, "STATE frames republished at most at this rate (twice "
            "the firmware's documented 50 Hz; a flood is dropped and counted, every frame is "
            "still decoded)", "Hz", 20.0, 1000.0, read_only=True),
    Setting("hello_timeout", 5.0, "configure: how long to wait for the firmware's HELLO",
            "s", 0.1, 600.0, read_only=True),
    Setting("autostart", True, "configure and activate at start (false: stay unconfigured "
            "until `ros2 lifecycle set`)", read_only=True),
)
_BY_NAME = {p.name: p for p in PARAMETERS}
#: ``~/reset``: how long to wait, after the operator's answer, for a firmware state that
#: shows where the robot now is [s] (the link's STATE comes at 50 Hz; a firmware or a
#: Bluetooth link busy at that moment may pause it for a few seconds).
PLACEMENT_STATE_TIMEOUT = 10.0
#: Settled needs every actuator quiet for this long [s] ...
QUIET_HOLD = 0.5
#: ... where an actuator the firmware still calls moving is quiet once its reported length
#: has spread by at most this over the last QUIET_HOLD [m]: it has stopped short of its
#: target (a position-feedback error, a load it cannot push, an end stop) and will not get
#: there. 2.5 wire units: a reading's one-unit flicker is not motion; a slewing actuator
#: (14 mm/s) crosses it in one STATE period.
MOTION_TOL = 2.5e-4


def settings_markdown() -> str:
    """The docs table of the hardware node's parameters."""
    return Settings(PARAMETERS).markdown()


class HwNodeError(RuntimeError):
    """The node cannot start (a parameter outside its range)."""


def clamp_targets(cmd: I.ActuatorCommand) -> dict[int, tuple[float, float]]:
    """Wire targets: every length in 156-256 mm and speed in (0, 14] mm/s, whatever the input."""
    out = {}
    for name, L in cmd.targets.items():
        out[ACTUATOR_NAMES.index(name)] = (
            min(ACTUATOR_MAX_LENGTH, max(ACTUATOR_MIN_LENGTH, float(L))),
            min(ACTUATOR_MAX_SPEED, max(protocol.SPEED_UNIT, float(cmd.speed(name)))))
    return out


def not_home(s: protocol.State) -> str | None:
    """Which actuators of ``s`` are not at their rest length (within the arrival
    tolerance), named with their readings [mm]; None: every one is home. A trial starts
    from home: the reset's homing must have completed, whatever interrupted the robot
    before its placement (a watchdog stop, a firmware restart or a reconnect's STOP
    freezes the actuators where they are)."""
    off = [f"A{i + 1} at {L * 1e3:.1f} mm" for i, L in enumerate(s.lengths)
           if abs(L - ACTUATOR_REST_LENGTH) > ARRIVAL_TOLERANCE]
    return (", ".join(off) + f" (rest {ACTUATOR_REST_LENGTH * 1e3:.1f} mm)") if off else None


class HwNode(ParameterGate, LifecycleNode):
    float_parameters = frozenset(p.name for p in PARAMETERS if isinstance(p.default, float))
    #: the robot this node connected to first since it was configured (its HELLO's
    #: identity, protocol.hello_identity); None before that
    _identity: str | None = None

    def __init__(self):
        super().__init__("hw_node")
        self._declare()
        self._group = ReentrantCallbackGroup()
        self.link: SerialLink | None = None
        self._heartbeat_thread: threading.Thread | None = None
        self._heartbeat_stop = threading.Event()
        #: ticked by an executor timer; the heartbeat thread sends while it is recent
        self._liveness = LivenessGate()
        self._active = False
        self._wire(self._group)
        self._init_state()
        self._sender = threading.Thread(target=self._send_commands, daemon=True,
                                        name="command-sender")
        self._sender.start()
        self.create_timer(1.0, self._publish_diagnostics, callback_group=self._group)
        self.create_timer(0.1, lambda: self._liveness.tick(time.monotonic()),
                          callback_group=self._group)

    # ---- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the port; succeed once a compatible HELLO came (within hello_timeout)."""
        link = self._start_link()
        deadline = time.monotonic() + float(self.get_parameter("hello_timeout").value)
        while not link.up and time.monotonic() < deadline and not self._closing.is_set():
            time.sleep(0.02)
        if not link.up:
            why = self._link_msg
            self._close_link()
            self.get_logger().error(f"configure failed: no compatible HELLO from "
                                    f"{self.get_parameter('port').value} within "
                                    f"{self.get_parameter('hello_timeout').value:g} s ({why})")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Actuators enabled: commands and ~/reset are served from now on."""
        with self._lock:  # one state: both counted and served, or neither
            self.activations += 1
            self._active = True
        self.get_logger().info("active: actuator commands enabled")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop and hold: commands refused, a waiting one dropped, STOP sent; counted
        (``deactivations`` in robot_state) before anything stops."""
        with self._lock:
            self.deactivations += 1
            self._active = False
        self._slot.clear()
        try:
            if self.link is None:
                raise LinkError("no port is open")
            self.link.command(protocol.Stop())
            self.get_logger().info("inactive: actuators stopped and holding")
        except LinkError as e:
            self.get_logger().warning(f"deactivate: STOP not acknowledged: {e}")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close_link()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._close_link()
        return TransitionCallbackReturn.SUCCESS

    def _close_link(self) -> None:
        if self._heartbeat_thread is not None:
            self._heartbeat_stop.set()
            self._heartbeat_thread.join(timeout=2.0)
            self._heartbeat_thread = None
        link, self.link = self.link, None
        if link is not None:
            link.close()
        self._link_msg = "not configured"
        with self._lock:
            self._identity = None  # the next configure may connect to another robot

    def autostart(self, stop: threading.Event) -> None:
        """Configure (retrying while no robot answers) and activate, until ``stop``."""
        from lifecycle_msgs.msg import State

        while not stop.is_set() and not self._closing.is_set():
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                break
            stop.wait(1.0)
        if self._state_id() == State.PRIMARY_STATE_INACTIVE and not stop.is_set():
            self.trigger_activate()

    def _state_id(self) -> int:
        return self._state_machine.current_state[0]

    def _declare(self) -> None:
        """Check the start-up overrides, declare every parameter with its descriptor."""
        accept_integers_for_floats(self, self.float_parameters)
        # the overrides are checked before they are declared: a refusal names the
        # parameter and its range in this node's words (not rclpy's descriptor message)
        given = override_values(self)
        for p in PARAMETERS:
            if p.name not in given:
                continue
            if type(given[p.name]) is not type(p.default):
                raise HwNodeError(f"hw_node: invalid parameter: {p.name} expects a "
                                  f"{type(p.default).__name__}")
            try:
                p.check(given[p.name])
            except SettingError as e:
                raise HwNodeError(f"hw_node: invalid parameter: {e}") from None
        declare_parameters(self, PARAMETERS,
                           lambda why: HwNodeError(f"hw_node: invalid parameter: {why}"))
        warn_unknown_overrides(self, _BY_NAME)
        self.add_on_set_parameters_callback(self._on_params)
        self.parameter_check = self._check_parameters

    def _wire(self, group) -> None:
        """Publishers, subscriptions and services of the robot interfaces."""
        self._pub_state = create_publisher(self, I.ACTUATOR_STATE_TOPIC)
        self._pub_robot = RobotStatePublisher(self)  # robot_state and its typed forms
        self._pub_diag = create_publisher(self, I.DIAGNOSTICS_TOPIC)
        self._pub_prompt = create_publisher(self, I.OPERATOR_PROMPT_TOPIC)
        self.lost_commands = 0
        try:
            create_subscription(self, I.ACTUATOR_COMMAND_TOPIC, self._on_command,
                                callback_group=group, event_callbacks=SubscriptionEventCallbacks(
                                    message_lost=self._on_lost, use_default_callbacks=False))
        except Exception:  # noqa: BLE001 - an RMW without the message-lost event
            create_subscription(self, I.ACTUATOR_COMMAND_TOPIC, self._on_command,
                                callback_group=group)
        create_subscription(self, I.OPERATOR_RESPONSE_TOPIC, self._on_response,
                            callback_group=group)
        self.create_service(Trigger, I.RESET_SERVICE, self._on_reset, callback_group=group)
        self.create_service(Trigger, I.STOP_SERVICE, self._on_stop, callback_group=group)

    def _init_state(self) -> None:
        """What the node knows of the robot, the link and the commands."""
        self._lock = threading.Lock()
        self._hello: protocol.Hello | None = None
        self._state: protocol.State | None = None
        self._state_wall = 0.0
        self._still = Stillness()
        self._quiet_since: float | None = None
        #: (wall time, settled) of the last STATE frame: what ~/reset waits on
        self._settled: tuple[float, bool] = (0.0, False)
        #: (wall time, lengths) of the STATE frames of the last QUIET_HOLD s
        self._recent: deque[tuple[float, tuple[float, ...]]] = deque()
        self._operator_face: str | None = None
        self._asked_face = False
        self._response = threading.Event()
        self._answer = ""
        self._link_msg = "starting"
        self._rejected = 0
        self._last_rejection = ""
        self._slot = CommandSlot()
        self.counts = dict.fromkeys(("sent", "unconfirmed", "not_delivered", "applied_per_state",
                                     "not_applied_per_state", "bad_states"), 0)
        self._last_command = "none yet"
        self._reconcile: Reconciler | None = None
        self._last_bad_state = ""
        #: watchdog stops seen since the node started: STATEs whose WATCHDOG bit is set
        #: after one without it, or after a command's ACK (the firmware keeps the bit set
        #: until the next command it applies, so an ACK read between two STATEs with the
        #: bit set means it was cleared, and set again by a new stop, in between)
        self.watchdog_stops = 0
        #: link sessions (each link-up: a compatible HELLO of the robot this node connected
        #: to first accepted) and lifecycle (de)activations since the node started; with the
        #: watchdog stops and the firmware restarts the state gate counts, they go out in
        #: every robot_state: a campaign aborts a trial during which any of them rose
        self.link_sessions = 0
        self.activations = 0
        self.deactivations = 0
        #: this run of the node (in every robot_state): another one during a trial means
        #: the node restarted, its counts from 0 and its link-up STOP in the gait
        self.session = f"pid {os.getpid()}, started {time.time_ns()} ns"
        #: the robot this node connected to first since it was configured (its HELLO's
        #: identity, protocol.hello_identity): after a reconnect, another one is refused
        self._identity = None
        self._acks_seen = -1
        #: set while no STOP of a link-up is outstanding: a SET_TARGETS waits for it, so a
        #: retry of that STOP (its first try lost on the line) cannot overtake a command
        #: and stop it (STOP and SET_TARGETS are in flight independently)
        self._stopped_after_link_up = threading.Event()
        self._stopped_after_link_up.set()
        self._closing = threading.Event()
        self._gate = StateGate(float(self.get_parameter("max_state_rate").value))

    def _start_link(self) -> SerialLink:
        """Open the serial link and start the heartbeat (configure)."""
        param = lambda name: self.get_parameter(name).value  # noqa: E731
        self._link_msg = "connecting"
        self.link = SerialLink(param("port"), self._on_frame, baudrate=param("baudrate"),
                               ack_timeout=param("ack_timeout"), retries=param("retries"),
                               on_state_change=self._on_link,
                               vet_hello=self._vet_hello).start()
        # a thread of its own, gated by the executor's liveness (tensegrity_hw.heartbeat):
        # a stall of the executor under load does not trip the firmware's watchdog
        # mid-gait, a hung executor still does
        period = 1.0 / float(param("heartbeat_rate"))
        self._liveness.tick(time.monotonic())
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread = threading.Thread(
            target=self._heartbeat, args=(period, self._heartbeat_stop), daemon=True,
            name="heartbeat")
        self._heartbeat_thread.start()
        return self.link

    # ---- parameters ------------------------------------------------------------------------
    def _check_parameters(self, params) -> str | None:
        """Why ``params`` cannot be set (None: they can)."""
        for p in params:
            spec = _BY_NAME.get(p.name)
            if spec is None:
                continue  # not ours (use_sim_time, ...): rclpy decides
            if spec.read_only:
                return f"{p.name} is read at start only"
            try:
                spec.check(p.value)
            except SettingError as e:
                return str(e)
        return None

    def _on_params(self, params) -> SetParametersResult:
        reason = self._check_parameters(params)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    # ---- link -------------------------------------------------------------------------------
    def _vet_hello(self, hello: protocol.Hello) -> str | None:
        """Why to refuse the robot behind a compatible ``hello`` (None: accept it): after a
        reconnect, a firmware announcing another identity than the first one this node
        connected to is another robot (a recycled /dev/pts/N, another board paired under
        the same Bluetooth port), and trials on it would be counted as this robot's."""
        ident = protocol.hello_identity(hello)
        with self._lock:
            first = self._identity
            if first is None:
                self._identity = ident
                return None
        if ident == first:
            return None
        return (f"{I.OTHER_ROBOT} on {self.get_parameter('port').value}: {ident}, not the "
                f"{first} this node connected to; refused (reconnect that robot, or clean "
                "up and configure hw_node again to use this one)")

    def _on_link(self, up: bool, why: str) -> None:
        if up:
            with self._lock:
                self.link_sessions += 1
        self._link_msg = why
        if not self.context.ok():
            return
        level = DiagnosticStatus.OK if up else DiagnosticStatus.ERROR
        if up:
            self.get_logger().info(why)
        else:
            self.get_logger().error(why)
        self._publish_diagnostics(level_override=level)
        if up:
            self._stopped_after_link_up.clear()
            threading.Thread(target=self._stop_quietly, daemon=True).start()

    def _stop_quietly(self) -> None:
        try:
            if self.link is None:
                return
            self.link.command(protocol.Stop())
        except LinkError as e:
            self.get_logger().warning(f"STOP after reconnect failed: {e}")
        except Exception as e:  # noqa: BLE001 - never kill the node from a helper thread
            self.get_logger().error(f"STOP after reconnect failed: {e!r}")
        finally:
            self._stopped_after_link_up.set()

    def _home(self, deadline: float) -> str | None:
        """Every actuator home (~/reset), waiting until ``deadline`` (monotonic) for a link
        that is down or drops meanwhile: a robot power-cycled between trials is back within
        seconds, and its next trial need not be aborted too. Not for a link that refused
        the firmware (another robot: it stays down). Why it failed (None: homed)."""
        home = protocol.SetTargets({i: (ACTUATOR_REST_LENGTH, ACTUATOR_MAX_SPEED)
                                    for i in range(6)})
        while True:
            while (self.link is not None and not self.link.up and time.monotonic() < deadline
                   and not self._closing.is_set() and not self._link_msg.startswith(REFUSED)):
                time.sleep(0.05)
            try:
                self._command(home)
                return None
            except (CommandRejected, CommandUnconfirmed) as e:
                return f"cannot home the actuators: {e}"
            except LinkError as e:
                if (time.monotonic() >= deadline or self._closing.is_set()
                        or self._link_msg.startswith(REFUSED)):
                    return f"{I.LINK_DOWN}: {e}"
                time.sleep(0.05)  # the link dropped under the command: wait for it again

    def _command(self, msg: protocol.Message) -> None:
        """``link.command(msg)`` once the link-up STOP is done (it is answered, or given
        up on, within (1 + retries) x ack_timeout)."""
        while not self._stopped_after_link_up.wait(0.1):
            if self._closing.is_set():
                raise LinkError("the node is stopping")
        link = self.link
        if link is None:
            raise LinkError("not configured: no port is open")
        link.command(msg)

    def _heartbeat(self, period: float, stop: threading.Event) -> None:
        """A HEARTBEAT every ``period`` seconds [s] while the link is up and the executor
        alive (:class:`~.heartbeat.LivenessGate`), until ``stop``."""
        withheld = False
        while not stop.wait(period):
            now = time.monotonic()
            if not self._liveness.alive(now):
                if not withheld:  # once per stall: the watchdog stop that follows is why
                    self.get_logger().error(
                        f"executor stalled for {self._liveness.stalled_for(now):.1f} s: "
                        "heartbeats withheld, the firmware's watchdog will stop the robot")
                withheld = True
                continue
            if withheld:
                self.get_logger().warning("executor running again: heartbeats resumed")
                withheld = False
            link = self.link
            if link is not None and link.up:
                try:
                    link.send(protocol.Heartbeat())
                except LinkError:
                    pass
                except Exception as e:  # noqa: BLE001 - never end the heartbeat silently
                    self.get_logger().error(f"heartbeat not sent: {e!r}")

    def _on_frame(self, frame: protocol.Frame) -> None:
        if not self.context.ok():
            return
        try:
            self._handle_frame(frame)
        except Exception:
            if self.context.ok():
                raise

    def _handle_frame(self, frame: protocol.Frame) -> None:
        m = frame.message
        if isinstance(m, protocol.Invalid) and m.msg_type == protocol.MsgType.STATE:
            self.counts["bad_states"] += 1
            if m.reason != self._last_bad_state:
                self._last_bad_state = m.reason
                self.get_logger().warning(f"STATE refused: {m.reason}")
                self._publish_diagnostics(level_override=DiagnosticStatus.WARN,
                                          message=f"STATE refused: {m.reason}")
        elif isinstance(m, protocol.Hello):
            self._hello = m
            self.get_logger().info(f"firmware {'.'.join(map(str, m.firmware))}, "
                                   f"capabilities 0x{m.capabilities:04x}")
            for caveat in protocol.hello_caveats(m):
                self.get_logger().warning(caveat)
            if m.state_rate_hz > self._gate.max_rate:
                self.get_logger().warning(
                    f"the firmware announces STATE at {m.state_rate_hz} Hz, above "
                    f"max_state_rate = {self._gate.max_rate:g} Hz: frames beyond it are dropped")
        elif isinstance(m, protocol.State):
            self._on_state(m)

    def _on_state(self, s: protocol.State) -> None:
        now = time.monotonic()
        ns = self.get_clock().now().nanoseconds
        gate = self._gate.admit(s.time_ms, now)  # rate cap, firmware restarts
        if gate.restart is not None:
            self.get_logger().error(gate.restart)
            self._publish_diagnostics(level_override=DiagnosticStatus.ERROR,
                                      message=gate.restart)
        with self._lock:
            prev = self._state
            dt = (s.time_ms - prev.time_ms) * 1e-3 if prev is not None else 0.0
            rates = (tuple((a - b) / dt if dt > 0 else 0.0
                           for a, b in zip(s.lengths, prev.lengths, strict=True))
                     if prev else (0.0,) * len(ACTUATOR_NAMES))
            self._state, self._state_wall = s, now
            rec = self._reconcile
            link = self.link
            acks = link.stats.acks if link is not None else -1
            cleared = acks != self._acks_seen  # a command was applied since ``prev``
            self._acks_seen = acks
            stopped = bool(prev is not None and s.faults & protocol.Fault.WATCHDOG
                           and (cleared or not prev.faults & protocol.Fault.WATCHDOG))
            if stopped:
                self.watchdog_stops += 1
            stops = self.watchdog_stops
            sessions, activations = self.link_sessions, self.activations
            deactivations = self.deactivations
            identity = self._identity
        if stopped:
            self.get_logger().warning(
                f"watchdog stop {stops}: the firmware heard no host frame for 500 ms and "
                "stopped the actuators; they hold until the next command")
        if rec is not None:
            verdict = rec.observe(s)
            if verdict is not None:
                self._reconcile = None
                key = "applied_per_state" if verdict == "applied" else "not_applied_per_state"
                self.counts[key] += 1
                self._command_outcome(f"unconfirmed command {verdict}: {rec.detail}",
                                      DiagnosticStatus.WARN if verdict == "applied"
                                      else DiagnosticStatus.ERROR)
        if gate.publish:
            self._pub_state.publish(actuator_state_to_msg(I.ActuatorState(
                lengths=s.lengths, rates=rates, forces=(float("nan"),) * 6, stamp_ns=ns)))
        moving = self._moving(s, now, cleared)
        if moving:
            self._quiet_since = None
            self._asked_face = False
            self._operator_face = None
        elif self._quiet_since is None:
            self._quiet_since = now
        still = self._still.update(s.accel) if s.accel is not None else True
        quiet = self._quiet_since is not None and now - self._quiet_since >= QUIET_HOLD
        if s.accel is not None:
            face = face_from_accel(s.accel)
        else:
            face = self._operator_face or I.FACE_UNKNOWN
            home = not_home(s) is None
            if quiet and home and self._operator_face is None and not self._asked_face:
                self._asked_face = True
                threading.Thread(target=self._ask_face, daemon=True).start()
            if home and self._asked_face and self._operator_face is None:
                quiet = False  # not settled until the operator said where it is
        self._settled = (now, bool(quiet and still))
        if gate.publish:
            self._pub_robot.publish(I.RobotState(
                face=face, settled=bool(quiet and still), source="hw", stamp_ns=ns,
                watchdog_stops=stops, link_sessions=sessions,
                firmware_restarts=self._gate.time_backwards, deactivations=deactivations,
                activations=activations,
                firmware=identity, robot_session=self.session))

    # ---- operator ---------------------------------------------------------------------------
    def _on_response(self, msg: String) -> None:
        self._answer = msg.data.strip()
        self._response.set()

    def _moving(self, s: protocol.State, now: float, commanded: bool) -> bool:
        """Whether an actuator moves: the firmware's moving bit, while the actuator's length
        is still changing (more than MOTION_TOL over QUIET_HOLD). A command applied since
        the last frame (``commanded``) restarts the quiet time, so an actuator that has not
        started yet is not taken for one that has stopped."""
        recent = self._recent
        recent.append((now, tuple(s.lengths)))
        while now - recent[0][0] > QUIET_HOLD:
            recent.popleft()
        if commanded:
            self._quiet_since = None
            recent.clear()
            recent.append((now, tuple(s.lengths)))
        if len(recent) < 2 or now - recent[0][0] < QUIET_HOLD - 0.05:
            return s.moving != 0  # too short a history to tell a stop from a start
        spans = [max(L[i] for _, L in recent) - min(L[i] for _, L in recent)
                 for i in range(len(s.lengths))]
        return any(s.moving >> i & 1 and spans[i] > MOTION_TOL for i in range(len(spans)))

    def _ask(self, prompt: str) -> str | None:
        self._response.clear()
        self._pub_prompt.publish(String(data=prompt))
        self.get_logger().info(f"operator: {prompt}")
        if not self._response.wait(float(self.get_parameter("operator_timeout").value)) \
                or self._closing.is_set():
            return None
        return self._answer

    def _ask_face(self) -> None:
        names = robot_description().face_names()
        while True:
            ans = self._ask(I.FACE_PROMPT)
            if ans is None:
                return
            if ans in names or ans == I.FACE_NONE:
                self._operator_face = ans
                return

    # ---- commands and services ------------------------------------------------------------------
    def _refusal(self) -> str | None:
        """Why the actuators take no command now (None: they do)."""
        if self._active:
            return None
        label = self._state_machine.current_state[1]
        return (f"{I.NOT_ACTIVE}: hw_node is {label}; actuators are enabled only in the "
                f"active lifecycle state (ros2 lifecycle set {self.get_fully_qualified_name()} "
                "activate)")

    def _on_command(self, msg: JointState) -> None:
        why = self._refusal()
        if why is not None:
            self._reject(I.rejection_text(why))
            return
        try:
            cmd = command_from_msg(msg)
            targets = clamp_targets(cmd)
        except (I.InterfaceError, ValueError) as e:
            self._reject(I.rejection_text(str(e)))
            return
        self._slot.put(targets)  # latest wins; the sender thread puts it on the wire

    def _on_lost(self, status) -> None:
        self.lost_commands = int(status.total_count)

    def _send_commands(self) -> None:
        """The one sender of SET_TARGETS from the topic (one on the wire at a time)."""
        while not self._closing.is_set():
            targets = self._slot.take(0.1)
            if targets is None:
                continue
            try:
                self._send_targets(targets)
            except Exception as e:  # noqa: BLE001 - the sender must survive anything
                self.get_logger().error(f"command sender: {e!r}")

    def _send_targets(self, targets) -> None:
        if self._reconcile is not None:
            self._reconcile = None  # a newer command makes the old one's fate moot
        try:
            if self.link is None or not self._active:
                raise LinkError(self._refusal() or "not configured: no port is open")
            self._command(protocol.SetTargets(targets))
            self.counts["sent"] += 1
            self._last_command = "acknowledged"
        except CommandRejected as e:
            self._reject(I.rejection_text(str(e)))
        except CommandUnconfirmed as e:
            self.counts["unconfirmed"] += 1
            self._reconcile = Reconciler(targets)
            self._command_outcome(f"command unconfirmed: {e}; checking STATE",
                                  DiagnosticStatus.WARN)
        except LinkError as e:
            self.counts["not_delivered"] += 1
            self._command_outcome(f"command not delivered: {e}", DiagnosticStatus.ERROR)

    def _command_outcome(self, why: str, level) -> None:
        self._last_command = why
        (self.get_logger().warning if level == DiagnosticStatus.WARN
         else self.get_logger().error)(why)
        self._publish_diagnostics(level_override=level, message=why)

    def _reject(self, why: str) -> None:
        self._rejected += 1
        self._last_rejection = why
        self.get_logger().warning(why)
        self._publish_diagnostics(level_override=DiagnosticStatus.WARN, message=why)

    def _on_stop(self, request, response):
        self._slot.clear()  # a STOP overrides a command still waiting
        if self.link is None:
            response.success, response.message = False, "not configured: no port is open"
            return response
        try:
            self.link.command(protocol.Stop())
            response.success, response.message = True, "actuators stopped"
        except CommandUnconfirmed as e:
            response.success, response.message = False, f"STOP unconfirmed: {e}"
        except LinkError as e:
            response.success, response.message = False, f"STOP not acknowledged: {e}"
        return response

    def _on_reset(self, request, response):
        face = self.get_parameter("start_face").value
        self._slot.clear()
        why = self._refusal()
        if why is not None:
            response.success, response.message = False, why
            return response
        why = self._home(time.monotonic() + float(self.get_parameter("link_wait").value))
        if why is not None:
            response.success, response.message = False, why
            return response
        ans = self._ask(I.PLACE_PROMPT.format(face=face))
        if ans != "ok":
            response.success = False
            response.message = "operator did not answer" if ans is None else f"operator: {ans}"
            return response
        # the face is read from a state the firmware sent after the operator's answer
        # (a robot being placed, or a firmware busy at that moment, may send none for a
        # while): wait for one, at most PLACEMENT_STATE_TIMEOUT
        answered = time.monotonic()
        deadline = answered + PLACEMENT_STATE_TIMEOUT
        while (self.link is not None and self.link.up and self._state_wall < answered
               and time.monotonic() < deadline and not self._closing.is_set()):
            time.sleep(0.02)
        link, s = self.link, self._state
        age = time.monotonic() - self._state_wall if s is not None else float("inf")
        if link is None or not link.up or self._state_wall < answered:
            # the placement cannot be confirmed (a link that dropped while the operator
            # placed the robot): the campaign aborts the trial and runs it again
            response.success = False
            response.message = (f"{I.LINK_DOWN}: no firmware state after the placement "
                                f"(last {age:.1f} s ago)")
            return response
        self._operator_face = face if (self._state is None or self._state.accel is None) else None
        self._asked_face = True  # the operator just told us
        settled = self._wait_settled(answered)
        if settled is None:  # the run's fault, not the sample's: the trial runs again
            response.success = False
            response.message = f"{I.LINK_DOWN}: the link dropped while the robot settled"
            return response
        s = self._state
        away = not_home(s) if s is not None else "no firmware state"
        if away is not None:  # homing stalled (a watchdog stop, a restart): the run's fault
            response.success = False
            response.message = f"actuators not home after the placement: {away}"
            return response
        observed = face_from_accel(s.accel) if s.accel is not None else face
        response.success = settled and observed == face
        response.message = f"{I.PLACED_ON} {face}; settled={settled}; face={observed}"
        return response

    def _wait_settled(self, answered: float) -> bool | None:
        """Whether the robot settles (a STATE after ``answered`` says so) within
        ``settle_timeout`` of now: its face is read once it rests, as the twin's reset
        reads it after settling, never from a robot still rocking on a face it leaves.
        None: the link dropped (or the node is closing) meanwhile."""
        deadline = time.monotonic() + float(self.get_parameter("settle_timeout").value)
        while not self._closing.is_set() and self.link is not None and self.link.up:
            wall, settled = self._settled
            if wall >= answered and settled:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return None

    # ---- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self, level_override=None, message: str = "") -> None:
        fq = self.get_fully_qualified_name()
        st = []
        link = self.link
        up = link is not None and link.up
        lifecycle = self._state_machine.current_state[1]
        st.append(diagnostic_status(f"{fq}: link", DiagnosticStatus.OK if up else DiagnosticStatus.ERROR,
                                    self._link_msg, hardware_id="hw",
                                    values={"url": self.get_parameter("port").value,
                                            "lifecycle_state": lifecycle,
                                            **({k: str(v) for k, v in vars(link.stats).items()}
                                               if link is not None else {})}))
        slot = self._slot
        st.append(diagnostic_status(
            f"{fq}: commands", DiagnosticStatus.OK, self._last_command, hardware_id="hw",
            values={"received_commands": str(slot.received),
                    "superseded_commands": str(slot.superseded),
                    "lost_commands": str(self.lost_commands),
                    "rejected_commands": str(self._rejected),
                    **{f"{k}_commands" if k != "bad_states" else k: str(v)
                       for k, v in self.counts.items()},
                    **self._gate.values(),
                    "semantics": "latest wins"}))
        s = self._state
        age = time.monotonic() - self._state_wall if s is not None else float("inf")
        stale = age > float(self.get_parameter("stale_timeout").value)
        if s is None or stale:
            st.append(diagnostic_status(f"{fq}: state", DiagnosticStatus.STALE,
                                        f"no firmware state for {age:.1f} s"
                                        + (f"; STATE refused: {self._last_bad_state}"
                                           if self._last_bad_state else ""),
                                        hardware_id="hw"))
        else:
            level = DiagnosticStatus.OK
            notes = []
            if s.faults:
                level = DiagnosticStatus.ERROR if s.faults & ~protocol.Fault.WATCHDOG else DiagnosticStatus.WARN
                notes.append(f"faults 0x{s.faults:04x}")
            if s.faults & protocol.Fault.WATCHDOG:
                notes.append("held by the firmware watchdog (no host frame for 500 ms) "
                             "until the next command")
            if s.battery < LOW_BATTERY_V:
                level = max(level, DiagnosticStatus.WARN)
                notes.append(f"battery low {s.battery:.2f} V")
            st.append(diagnostic_status(f"{fq}: robot", level, "; ".join(notes) or "ok",
                                        hardware_id="hw",
                                        values={"battery_V": f"{s.battery:.3f}",
                                                "faults": f"0x{s.faults:04x}",
                                                "watchdog_stops": str(self.watchdog_stops),
                                                "link_sessions": str(self.link_sessions),
                                                "deactivations": str(self.deactivations),
                                                "activations": str(self.activations),
                                                "firmware": self._identity or "none",
                                                "imu": str(s.accel is not None)}))
        if level_override is not None or message:
            st.append(diagnostic_status(f"{fq}: hw", level_override if level_override is not None
                                        else DiagnosticStatus.OK, message or self._link_msg,
                                        hardware_id="hw",
                                        values={"rejected_commands": str(self._rejected),
                                                "last_rejection": self._last_rejection}))
        self._pub_diag.publish(diagnostic_array(self.get_clock().now().nanoseconds, st))

    def release_waits(self) -> None:
        """Stopping: a callback waiting for the operator returns now (unanswered)."""
        self._closing.set()
        self._answer = ""
        self._response.set()

    def destroy_node(self):
        self._closing.set()
        self._active = False
        if self.link is not None:
            self.link.close()
        return super().destroy_node()


#: Longest executor wait [s] of the main loop: a stop signal is seen within it.
STOP_POLL = 0.1


def main(argv: list[str] | None = None) -> int:
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):
        print(usage("hw_node", __doc__.split("\n\n", 1)[0], PARAMETERS))
        return 0
    # SIGINT/SIGTERM (any number, in any phase) end the loop below; the clean-up (STOP
    # worker, serial link) runs to its end and the node exits 0
    stop = init_rclpy(argv)
    try:
        node = HwNode()
    except HwNodeError as e:
        print(e, file=sys.stderr)
        shutdown_rclpy(stop)
        return 2
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    starter = None
    if node.get_parameter("autostart").value:
        # the transitions run beside the executor: configure waits for the HELLO
        starter = threading.Thread(target=node.autostart, args=(stop.event,), daemon=True,
                                   name="autostart")
        starter.start()
    try:
        while rclpy.ok() and not stop.requested:
            executor.spin_once(timeout_sec=STOP_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.release_waits()
        if starter is not None:
            starter.join(timeout=10.0)
        drain_executor(executor, node)  # no callback runs on a destroyed guard or node
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
        shutdown_rclpy(stop)
    return 0


def drain_executor(executor: MultiThreadedExecutor, node: Node, timeout: float = 5.0) -> None:
    """Wait (up to ``timeout`` s) for the callbacks still running on ``executor``'s
    threads and fetch what they raised, so that none runs on, nor fails against, the
    destroyed node. Call it after the last ``spin_once`` and before ``shutdown``:
    rclpy 7.1.6's ``Executor.shutdown`` does not wait for them (it sets its shut-down
    flag before checking it) and destroys the executor's guard condition, which a
    running callback's task triggers when it has taken its message -- "cannot use
    Destroyable because destruction was requested", raised into a task nobody read:
    "The following exception was never retrieved" on every Ctrl-C."""
    deadline = time.monotonic() + timeout
    futures = list(getattr(executor, "_futures", ()))  # the tasks it submitted
    while any(not f.done() and not f.cancelled() for f in futures) \
            and time.monotonic() < deadline:
        time.sleep(0.01)
    for f in futures:
        if f.done() and f.exception() is not None:
            node.get_logger().error(f"callback failed while stopping: {f.exception()!r}")


if __name__ == "__main__":
    sys.exit(main())
