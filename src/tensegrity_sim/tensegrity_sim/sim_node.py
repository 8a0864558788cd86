"""ROS 2 sim node: the digital twin behind the robot's command and state interfaces.

Thin shell over :class:`tensegrity_sim.physics.TensegrityPhysics`: it declares every
:class:`~tensegrity_sim.config.SimConfig` field as a ROS parameter (validated on set;
physical parameters take effect at the next ``~/reset``), wires the topics and
services of :mod:`tensegrity_msgs_py.interfaces`, and steps the physics in chunks of
``1 / publish_rate`` simulated seconds, paced by ``real_time_factor`` (0 = as fast as
possible). Sim time is published on ``/clock`` and never runs backwards, also across
resets.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import fields

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.node_params import (NodeParam, accept_integers_for_floats, usage,
                                            wants_help, warn_unknown_overrides)
from tensegrity_msgs_py.parameters import UNCERTAIN
from tensegrity_msgs_py.ros import create_publisher, create_subscription
from tensegrity_msgs_py.conversions import (actuator_state_to_msg, clock_msg, command_from_msg,
                                            diagnostic_array, diagnostic_status, markers_msg,
                                            robot_state_to_msg)

from .config import RANGES, SimConfig, SimConfigError
from .physics import PhysicsError, TensegrityPhysics

#: Node parameters that are not physics (SimConfig) fields.
NODE_PARAMETERS = {
    "publish_rate": (50.0, "state publication rate [Hz of sim time], 1..1000"),
    "marker_rate": (10.0, "marker publication rate [Hz of sim time], 0..100 (0 = off)"),
    "settle_timeout": (10.0, "longest settling on ~/reset [s of sim time], 0.1..120"),
    "gui": (False, "open the PyBullet GUI (read at start only)"),
}
_NODE_RANGES = {"publish_rate": (1.0, 1000.0), "marker_rate": (0.0, 100.0),
                "settle_timeout": (0.1, 120.0)}


class SimNode(Node):
    """The digital twin as a ROS 2 node."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        defaults = SimConfig()
        accept_integers_for_floats(self, [p.name for p in parameter_help()
                                          if isinstance(p.default, float)])
        for f in fields(SimConfig):
            rng = RANGES.get(f.name)
            desc = f"SimConfig.{f.name}" + (f" [{rng.unit}], valid {rng.low:g}..{rng.high:g}"
                                            if rng else "")
            self.declare_parameter(f.name, getattr(defaults, f.name),
                                   ParameterDescriptor(description=desc))
        for name, (value, desc) in NODE_PARAMETERS.items():
            self.declare_parameter(name, value, ParameterDescriptor(description=desc))
        warn_unknown_overrides(self, [p.name for p in parameter_help()])
        values = {f.name: self.get_parameter(f.name).value for f in fields(SimConfig)}
        try:
            config = SimConfig().with_values(values)
        except SimConfigError as e:
            raise SystemExit(f"sim_node: invalid parameter: {e}") from None
        for name, (lo, hi) in _NODE_RANGES.items():
            v = self.get_parameter(name).value
            if not lo <= v <= hi:
                raise SystemExit(f"sim_node: {name} = {v} outside {lo}..{hi}")
        self.physics = TensegrityPhysics(config, gui=bool(self.get_parameter("gui").value))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._pub_state = create_publisher(self, I.ACTUATOR_STATE_TOPIC)
        self._pub_robot = create_publisher(self, I.ROBOT_STATE_TOPIC)
        self._pub_markers = create_publisher(self, I.MARKERS_TOPIC)
        self._pub_diag = create_publisher(self, I.DIAGNOSTICS_TOPIC)
        self._pub_clock = create_publisher(self, I.CLOCK_TOPIC)
        create_subscription(self, I.ACTUATOR_COMMAND_TOPIC, self._on_command)
        self.create_service(Trigger, I.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, I.STOP_SERVICE, self._on_stop)
        self.rejected_commands = 0
        self.accepted_commands = 0
        self._last_rejection = ""
        self._next_marker = 0.0
        self._next_diag = 0.0
        self._wall_start = time.monotonic()
        self._sim_start = self.physics.time
        self.get_logger().info(
            f"twin ready on {config.start_face} (dt {config.time_step * 1e3:g} ms, payload "
            f"{config.payload_mode}, real_time_factor {config.real_time_factor:g})")

    # ---- parameters ---------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        sim_values = {}
        for p in params:
            if p.name in _NODE_RANGES:
                lo, hi = _NODE_RANGES[p.name]
                v = p.value
                if not isinstance(v, (int, float)) or not lo <= v <= hi or not math.isfinite(v):
                    return SetParametersResult(successful=False,
                                               reason=f"{p.name} = {v!r} outside {lo:g}..{hi:g}")
            elif p.name == "gui":
                return SetParametersResult(successful=False, reason="gui is read at start only")
            elif p.name in {f.name for f in fields(SimConfig)}:
                sim_values[p.name] = p.value
        if sim_values:
            try:
                self.physics.reconfigure(sim_values)
            except SimConfigError as e:
                self.get_logger().warning(f"rejected parameter change: {e}")
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    # ---- interfaces --------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        try:
            cmd = command_from_msg(msg)
        except I.InterfaceError as e:
            self.rejected_commands += 1
            self._last_rejection = str(e)
            self.get_logger().warning(f"rejected actuator command: {e}")
            self._publish_diagnostics(force_level=DiagnosticStatus.WARN,
                                      message=f"rejected actuator command: {e}")
            return
        self.accepted_commands += 1
        self.physics.set_targets(cmd.targets, cmd.speeds)

    def _on_reset(self, request, response):
        face = self.physics.config.start_face
        try:
            self.physics.reset(face)
            settled = self.physics.settle(float(self.get_parameter("settle_timeout").value))
            self.physics.mark_origin()  # travel is measured from the settled start pose
        except PhysicsError as e:
            response.success, response.message = False, f"{I.DIVERGED}: {e}"
            return response
        obs = self.physics.observe()
        self._publish_all(force_markers=True)
        response.success = bool(settled and obs.face == face)
        response.message = (f"placed on {face}; settled={settled}; face={obs.face}; "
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
        ns = self._stamp()
        ph = self.physics
        self._pub_clock.publish(clock_msg(ns))
        state = I.ActuatorState(lengths=tuple(ph.actuator_lengths()),
                                rates=tuple(ph.actuator_rates()),
                                forces=tuple(ph.actuator_forces()), stamp_ns=ns)
        self._pub_state.publish(actuator_state_to_msg(state))
        obs = ph.observe()
        self._pub_robot.publish(robot_state_to_msg(obs.robot_state()))
        rate = float(self.get_parameter("marker_rate").value)
        if force_markers or (rate > 0 and ph.time >= self._next_marker):
            self._pub_markers.publish(markers_msg(obs.nodes, obs.face, ns))
            self._next_marker = ph.time + (1.0 / rate if rate > 0 else math.inf)
        if ph.time >= self._next_diag:
            self._publish_diagnostics()
            self._next_diag = ph.time + 1.0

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


#: Environment variable a parent process sets to its pid so that the sim node dies with
#: it (a campaign's workers must not outlive a killed campaign).
PARENT_PID_ENV = "TENSEGRITY_PARENT_PID"


def _parent_gone(expected: int | None) -> bool:
    return expected is not None and os.getppid() != expected


def run(node: SimNode, executor) -> None:
    """Interleave ROS callbacks with physics chunks, paced by real_time_factor.

    Returns when rclpy shuts down, or when the process that started this node (named in
    $TENSEGRITY_PARENT_PID) is gone -- checked twice a second."""
    parent = int(os.environ[PARENT_PID_ENV]) if os.environ.get(PARENT_PID_ENV, "").isdigit() else None
    wall0, sim0, rtf0 = time.monotonic(), node.physics.time, None
    next_check = time.monotonic() + 0.5
    while rclpy.ok():
        if time.monotonic() >= next_check:
            next_check = time.monotonic() + 0.5
            if _parent_gone(parent):
                node.get_logger().warn(f"parent process {parent} is gone: stopping")
                return
        executor.spin_once(timeout_sec=0.0)
        rtf = node.physics.config.real_time_factor
        if rtf != rtf0:  # (re)start pacing from here
            wall0, sim0, rtf0 = time.monotonic(), node.physics.time, rtf
        node.advance()
        if rtf <= 0:
            continue
        ahead = (node.physics.time - sim0) / rtf - (time.monotonic() - wall0)
        while ahead > 0 and rclpy.ok():
            executor.spin_once(timeout_sec=ahead)
            ahead = (node.physics.time - sim0) / rtf - (time.monotonic() - wall0)
        if ahead < -1.0:  # more than a second behind: do not try to catch up
            wall0, sim0 = time.monotonic(), node.physics.time


def parameter_help() -> list[NodeParam]:
    """Every parameter with its default, unit and range (for ``--help``)."""
    defaults, out = SimConfig(), []
    for f in fields(SimConfig):
        rng = RANGES.get(f.name)
        desc = f"SimConfig.{f.name}" + (f" [{rng.unit}], valid {rng.low:g}..{rng.high:g}"
                                        if rng else "")
        if f.name in UNCERTAIN:
            u = UNCERTAIN[f.name]
            desc = f"{u.description} [{u.unit}], valid {u.range_text()}"
        out.append(NodeParam(f.name, getattr(defaults, f.name), desc))
    return out + [NodeParam(n, v, d) for n, (v, d) in NODE_PARAMETERS.items()]


def main(argv: list[str] | None = None) -> int:
    argv = argv if argv is not None else sys.argv
    if wants_help(argv):  # before rclpy.init: nothing joins a DDS domain
        print(usage("sim_node", __doc__.split("\n\n", 1)[0], parameter_help()))
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            run(node, executor)
        except Exception:  # noqa: BLE001
            if rclpy.ok():
                raise
            # SIGTERM/SIGINT shut the context down under a publish: a normal stop
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    except SystemExit as e:
        print(e, file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
