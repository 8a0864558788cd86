"""ROS 2 sim node: the digital twin behind the robot's command and state interfaces.

Thin shell over the twin (:func:`tensegrity_sim.twin.make_twin`: the engine its
``physics`` parameter names, :class:`tensegrity_sim.engine.Physics`): it declares every
:class:`~tensegrity_sim.config.SimConfig` field as a ROS parameter with a descriptor
(unit, range from the config's own definitions, ``gui`` read-only; validated on set, an
integer taken for a float; physical parameters take effect at the next ``~/reset``),
wires the topics and
services of :mod:`tensegrity_msgs_py.interfaces`, and steps the physics in chunks of
``1 / publish_rate`` simulated seconds, paced by ``real_time_factor`` (0 = as fast as
possible). Sim time is published on ``clock`` (``/clock`` in the root namespace,
``<ns>/clock`` in a namespace: one clock per namespace; the ROS default reliable QoS;
the stamp of every state message is this sim time) and never runs backwards, also
across resets.
"""
from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from dataclasses import fields

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from std_msgs.msg import String

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py import phase as PH
from tensegrity_msgs_py.settings import Setting, SettingError
from tensegrity_msgs_py.node_params import (ParameterGate,
                                            accept_integers_for_floats, declare_parameters,
                                            override_values, usage,
                                            wants_help, warn_unknown_overrides)
from tensegrity_msgs_py.ros import (create_publisher, create_subscription,
                                    quiet_publisher_events, topic_qos)
from tensegrity_msgs_py.stop import StopSignals, init_rclpy, shutdown_rclpy
from tensegrity_msgs_py.conversions import (command_from_msg, diagnostic_array,
                                            diagnostic_status)

from .config import NODE_PARAMETERS, SIM_SETTINGS, SimConfig, SimConfigError
from .broadcast import Broadcast
from .engine import PhysicsError
from .twin import make_twin

_SIM_FIELDS = frozenset(f.name for f in fields(SimConfig))


class SimNode(ParameterGate, Node):
    """The digital twin as a ROS 2 node."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        params = parameter_help()
        self._specs = {p.name: p for p in params}
        self.float_parameters = frozenset(p.name for p in params if isinstance(p.default, float))
        accept_integers_for_floats(self, self.float_parameters)
        # the overrides are checked before they are declared: a refusal names the
        # parameter and its range in this node's words (not rclpy's descriptor message)
        given = override_values(self)
        defaults = SimConfig()
        try:
            SimConfig().with_values({n: given.get(n, getattr(defaults, n)) for n in _SIM_FIELDS})
            NODE_PARAMETERS.check({k: v for k, v in given.items() if k in NODE_PARAMETERS})
        except (SimConfigError, SettingError) as e:
            raise SystemExit(f"sim_node: invalid parameter: {e}") from None
        declare_parameters(self, params,
                           lambda why: SystemExit(f"sim_node: invalid parameter: {why}"))
        warn_unknown_overrides(self, self._specs)
        config = SimConfig().with_values({n: self.get_parameter(n).value for n in _SIM_FIELDS})
        self.physics = make_twin(config, gui=bool(self.get_parameter("gui").value))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.parameter_check = self._check_parameters

        # what the node publishes for a state (broadcast.py: the in-process log has the same)
        self._broadcast = Broadcast()
        self._pubs = {t: create_publisher(self, t, event_callbacks=quiet_publisher_events())
                      for t in (I.CLOCK_TOPIC, I.ACTUATOR_STATE_TOPIC, *I.ROBOT_STATE_TOPICS,
                                I.MARKERS_TOPIC)}
        # a latched topic is published whoever listens (a late subscriber gets the last)
        self._latched = {t for t in self._pubs if topic_qos(t).durability == "transient_local"}
        self._pub_diag = create_publisher(self, I.DIAGNOSTICS_TOPIC)
        create_subscription(self, I.ACTUATOR_COMMAND_TOPIC, self._on_command)
        create_subscription(self, I.STEP_TOPIC, self._on_step)
        self._pub_phase = create_publisher(self, I.PHASE_TOPIC,
                                           event_callbacks=quiet_publisher_events())
        # lock-step requests not yet served: (duration s, commands) steps and phases
        self._steps: deque[tuple[float, int] | PH.PhaseRequest] = deque()
        self._step_commands = 0  # commands received since lock-step was switched on
        #: the phase a client asked this node to run (its settle rule, state kept between
        #: the windows of one phase), and a command rejected since the last request served
        self._phase: PH.PhaseRule | None = None
        self._rejected_since_served: str | None = None
        self.create_service(Trigger, I.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, I.STOP_SERVICE, self._on_stop)
        self.rejected_commands = 0
        self.accepted_commands = 0
        self._last_rejection = ""
        self._next_diag = 0.0
        self._wall_start = time.monotonic()
        self._sim_start = self.physics.time
        self.get_logger().info(
            f"twin ready on {config.start_face} (dt {config.time_step * 1e3:g} ms, payload "
            f"{config.payload_mode}, real_time_factor {config.real_time_factor:g})")

    # ---- parameters ---------------------------------------------------------------------
    def _check_parameters(self, params) -> str | None:
        """Why ``params`` cannot be set (None: they can). The physics fields are checked
        together, as they would apply (SimConfig validation)."""
        sim_values = {}
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # not ours (use_sim_time, ...): rclpy decides
            if spec.read_only:
                return f"{p.name} is read at start only"
            if p.name in _SIM_FIELDS:
                sim_values[p.name] = p.value
            else:
                try:
                    spec.check(p.value)
                except SettingError as e:
                    return str(e)
        if sim_values:
            try:
                self.physics.config.with_values(sim_values)
            except SimConfigError as e:
                self.get_logger().warning(f"rejected parameter change: {e}")
                return str(e)
        return None

    def _on_set_parameters(self, params) -> SetParametersResult:
        reason = self._check_parameters(params)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        sim_values = {p.name: p.value for p in params if p.name in _SIM_FIELDS}
        if sim_values:
            self.physics.reconfigure(sim_values)
        if any(p.name == "lockstep" and p.value for p in params):
            self._step_commands = 0  # a lock-step client counts its commands from here
            self._steps.clear()
            self._phase = None
        return SetParametersResult(successful=True)

    # ---- interfaces --------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        self._step_commands += 1  # valid or not: the lock-step client counted it
        try:
            cmd = command_from_msg(msg)
        except I.InterfaceError as e:
            self.rejected_commands += 1
            self._last_rejection = str(e)
            self.get_logger().warning(I.rejection_text(str(e)))
            self._publish_diagnostics(force_level=DiagnosticStatus.WARN,
                                      message=I.rejection_text(str(e)))
            self._rejected_since_served = I.rejection_text(str(e))
            return
        self.accepted_commands += 1
        self.physics.set_targets(cmd.targets, cmd.speeds)


    def _on_step(self, msg) -> None:
        data = list(msg.data)
        request: tuple[float, int] | PH.PhaseRequest
        if len(data) == len(PH.PHASE_REQUEST_FIELDS):
            try:
                request = PH.PhaseRequest.parse(data)
            except PH.PhaseError as e:
                self.get_logger().warning(f"phase request refused: {e}")
                return
        elif len(data) != 2 or not all(math.isfinite(x) for x in data) or data[0] < 0 \
                or data[1] < 0 or data[1] != int(data[1]):
            self.get_logger().warning(f"step request {data!r} refused: send [duration s >= 0, "
                                      "commands sent >= 0 (whole)], or a phase request "
                                      f"[{', '.join(PH.PHASE_REQUEST_FIELDS)}]")
            return
        else:
            request = (float(data[0]), int(data[1]))
        if not self.get_parameter("lockstep").value:
            if isinstance(request, PH.PhaseRequest) or request[0] > 0:
                self.get_logger().warning("step request ignored: lockstep is false "
                                          "(free-running)", throttle_duration_sec=5.0)
            return
        self._steps.append(request)

    def serve_steps(self) -> bool:
        """Lock-step: serve the step and phase requests whose commands have all arrived,
        in order; returns whether one was served."""
        served = False
        while self._steps and self._step_commands >= _commands(self._steps[0]):
            request = self._steps.popleft()
            served = True
            if isinstance(request, PH.PhaseRequest):
                self._serve_phase(request)
                continue
            duration, _n = request
            self._rejected_since_served = None
            if duration <= 0:  # a zero step asks for the current state
                self._publish_all(force_markers=True)
                continue
            try:
                self.physics.run(max(duration, self.physics.dt))
            except PhysicsError as e:  # no state for this time: the client hears why
                self._publish_diagnostics(force_level=DiagnosticStatus.ERROR,
                                          message=f"{I.DIVERGED}: {e}")
                continue
            self._publish_all(force_markers=True)  # lock-step: markers with every state
        return served

    def _serve_phase(self, req: PH.PhaseRequest) -> None:
        """Look every ``req.poll`` s (a step of that duration, its state published with
        its markers, as for a step request) until the executor's settle rule ends the
        phase or ``req.looks`` looks have run, then reply on ``~/phase``. A command of
        this phase that was refused ends it at its first look (as the executor's
        ``take_rejection`` after its first wait)."""
        ph = self.physics
        if req.resume and not (self._phase is not None
                               and self._phase.same_phase(req.t_cmd, req.limit)):
            self._reply(PH.PhaseReply(req.id, PH.REFUSED, self._stamp(), 0,
                                     "no phase in progress with that command time and limit"))
            return
        rule = self._phase if req.resume and self._phase is not None else \
            PH.PhaseRule(req.t_cmd, req.limit)  # (a resume has its rule: checked above)
        self._phase = rule
        verdict, reason, looks = PH.CONTINUE, "", 0
        while looks < req.looks:
            try:
                ph.run(max(req.poll, ph.dt))
            except PhysicsError as e:  # as for a step: the client hears why, no reply
                self._phase = None
                self._publish_diagnostics(force_level=DiagnosticStatus.ERROR,
                                          message=f"{I.DIVERGED}: {e}")
                return
            looks += 1
            self._publish_all(force_markers=True)
            rejection, self._rejected_since_served = self._rejected_since_served, None
            if rejection:
                verdict, reason = PH.REJECTED, rejection
                break
            ended = rule.look_at(self._stamp() * 1e-9, self._broadcast.actuators,
                                 self._broadcast.state)
            if ended is not None:
                verdict = ended
                break
        if verdict != PH.CONTINUE:
            self._phase = None
        self._reply(PH.PhaseReply(req.id, verdict, self._stamp(), looks, reason))

    def _reply(self, reply: PH.PhaseReply) -> None:
        self._pub_phase.publish(String(data=reply.text()))

    def _on_reset(self, request, response):
        face = self.physics.config.start_face
        try:
            settled, on = self.physics.place(face, float(self.get_parameter("settle_timeout").value))
        except PhysicsError as e:
            response.success, response.message = False, f"{I.DIVERGED}: {e}"
            return response
        self._publish_all(force_markers=True)
        self._phase, self._rejected_since_served = None, None
        response.success = bool(settled and on == face)
        response.message = (f"{I.PLACED_ON} {face}; settled={settled}; face={on}; "
                            f"sim_time={self.physics.time:.3f}s")
        return response

    def _on_stop(self, request, response):
        self.physics.stop()
        response.success, response.message = True, "actuators holding their current lengths"
        return response

    # ---- publication --------------------------------------------------------------------
    def _stamp(self) -> int:
        return int(round(self.physics.time * 1e9))

    def _publish_all(self, force_markers: bool = False) -> None:
        ph = self.physics
        rate = float(self.get_parameter("marker_rate").value)
        for topic, msg in self._broadcast.messages(ph, rate, force_markers, self._wanted):
            self._pubs[topic].publish(msg)
        if ph.time >= self._next_diag:
            self._publish_diagnostics()
            self._next_diag = ph.time + 1.0

    def _wanted(self, topic: str) -> bool:
        """Whether to build and publish ``topic`` now: a latched topic always; a volatile
        one while it has a subscriber (with none, DDS drops the sample anyway)."""
        return topic in self._latched or self._pubs[topic].get_subscription_count() > 0

    def _publish_diagnostics(self, force_level: int | None = None, message: str = "") -> None:
        ph = self.physics
        wall = max(1e-9, time.monotonic() - self._wall_start)
        level = DiagnosticStatus.OK if force_level is None else force_level
        st = diagnostic_status(
            f"{self.get_fully_qualified_name()}: twin", level, message or "running",
            hardware_id="sim",
            values={"sim_time_s": f"{ph.time:.3f}",
                    "achieved_rtf": f"{(ph.time - self._sim_start) / wall:.2f}",
                    "start_face": ph.config.start_face,
                    "accepted_commands": str(self.accepted_commands),
                    "rejected_commands": str(self.rejected_commands),
                    "last_rejection": self._last_rejection})
        self._pub_diag.publish(diagnostic_array(self._stamp(), [st]))

    # ---- loop -----------------------------------------------------------------------------
    def advance(self) -> None:
        """Step one publication period of sim time and publish."""
        chunk = 1.0 / float(self.get_parameter("publish_rate").value)
        self.physics.run(chunk)
        self._publish_all()

    def destroy_node(self):
        self.physics.close()
        return super().destroy_node()


def _commands(request: tuple[float, int] | PH.PhaseRequest) -> int:
    """The commands a lock-step request waits for."""
    return request.commands if isinstance(request, PH.PhaseRequest) else request[1]


#: Environment variable a parent process sets to its pid so that the sim node dies with
#: it (a campaign's workers must not outlive a killed campaign).
PARENT_PID_ENV = "TENSEGRITY_PARENT_PID"


def _parent_gone(expected: int | None) -> bool:
    return expected is not None and os.getppid() != expected


#: Longest executor wait [s]: a stop request is seen within it.
MAX_WAIT = 0.1


def run(node: SimNode, executor, stop: StopSignals | None = None) -> None:
    """Interleave ROS callbacks with physics chunks, paced by real_time_factor.

    Returns when rclpy shuts down, when ``stop`` is requested (SIGINT/SIGTERM), or when
    the process that started this node (named in $TENSEGRITY_PARENT_PID) is gone --
    checked twice a second."""
    parent = int(os.environ[PARENT_PID_ENV]) if os.environ.get(PARENT_PID_ENV, "").isdigit() else None
    wall0, sim0, rtf0 = time.monotonic(), node.physics.time, None
    next_check = time.monotonic() + 0.5

    def going() -> bool:
        return rclpy.ok() and not (stop is not None and stop.requested)

    while going():
        if time.monotonic() >= next_check:
            next_check = time.monotonic() + 0.5
            if _parent_gone(parent):
                node.get_logger().warn(f"parent process {parent} is gone: stopping")
                return
        if node.get_parameter("lockstep").value:  # time moves only on ~/step requests
            executor.spin_once(timeout_sec=0.0 if node.serve_steps() else MAX_WAIT)
            rtf0 = None
            continue
        executor.spin_once(timeout_sec=0.0)
        rtf = node.physics.config.real_time_factor
        if rtf != rtf0:  # (re)start pacing from here
            wall0, sim0, rtf0 = time.monotonic(), node.physics.time, rtf
        node.advance()
        if rtf <= 0:
            continue
        ahead = (node.physics.time - sim0) / rtf - (time.monotonic() - wall0)
        while ahead > 0 and going():
            executor.spin_once(timeout_sec=min(ahead, MAX_WAIT))
            ahead = (node.physics.time - sim0) / rtf - (time.monotonic() - wall0)
        if ahead < -1.0:  # more than a second behind: do not try to catch up
            wall0, sim0 = time.monotonic(), node.physics.time


def parameter_help() -> list[Setting]:
    """Every parameter with its default, unit and range (``--help`` and the descriptors):
    the twin's settings (config.SIM_SETTINGS) and the node's own."""
    return list((SIM_SETTINGS + NODE_PARAMETERS).values())


def main(argv: list[str] | None = None) -> int:
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):  # before rclpy.init: nothing joins a DDS domain
        print(usage("sim_node", __doc__.split("\n\n", 1)[0], parameter_help()))
        return 0
    # SIGINT/SIGTERM (any number, in any phase) stop the loop; the clean-up runs to its
    # end (the twin's temporary directory removed) and the node exits 0
    stop = init_rclpy(argv)
    node = None
    try:
        node = SimNode()
        if stop.requested:
            return 0
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        run(node, executor, stop)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    except SystemExit as e:
        print(e, file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        shutdown_rclpy(stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
