"""Test helper: a sim node in its own process and a client node that talks to it over DDS."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from conftest import spin_until
from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I

ROOT = Path(__file__).resolve().parents[1]


def start_sim(namespace: str, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "tensegrity_sim.sim_node", "--ros-args", "-r",
            f"__ns:={namespace}"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ))


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stdout.read() if proc.stdout else ""


class SimClient:
    """Subscribes to everything a backend publishes; sends commands; calls services."""

    def __init__(self, ros, namespace: str, name: str = "sim_client", node_name: str = "sim_node"):
        self.node = ros.create_node(name, namespace=namespace)
        self.ns = namespace
        self.states: list[I.ActuatorState] = []
        self.robot: list[I.RobotState] = []
        self.diagnostics: list = []
        self.clock_ns: list[int] = []
        n = self.node
        n.create_subscription(JointState, I.ACTUATOR_STATE_TOPIC,
                              lambda m: self.states.append(C.actuator_state_from_msg(m)),
                              I.STATE_QOS.to_rclpy())
        n.create_subscription(DiagnosticArray, I.ROBOT_STATE_TOPIC,
                              lambda m: self.robot.append(C.robot_state_from_msg(m)),
                              I.ROBOT_STATE_QOS.to_rclpy())
        n.create_subscription(DiagnosticArray, I.DIAGNOSTICS_TOPIC,
                              lambda m: self.diagnostics.extend(m.status),
                              I.DIAGNOSTICS_QOS.to_rclpy())
        n.create_subscription(Clock, I.CLOCK_TOPIC,
                              lambda m: self.clock_ns.append(C.ns_from_time(m.clock)),
                              I.CLOCK_QOS.to_rclpy())
        self.pub = n.create_publisher(JointState, I.ACTUATOR_COMMAND_TOPIC, I.COMMAND_QOS.to_rclpy())
        self.reset_client = n.create_client(Trigger, f"{namespace}/{node_name}/reset")
        self.params = AsyncParameterClient(n, f"{namespace}/{node_name}")

    def wait_ready(self, timeout: float = 30.0) -> bool:
        return (self.reset_client.wait_for_service(timeout_sec=timeout)
                and spin_until(self.node, lambda: self.pub.get_subscription_count() > 0
                               and bool(self.states), timeout))

    def wait_active(self, timeout: float = 30.0) -> bool:
        """Ready (:meth:`wait_ready`) and, for a managed node (hw_node), its diagnostics
        say it is in the active lifecycle state: it publishes states while configuring, and
        a reset then is refused (a CI run under load called one there)."""
        def active() -> bool:
            return any({kv.key: kv.value for kv in d.values}.get("lifecycle_state") == "active"
                       for d in self.diagnostics if d.name.endswith(": link"))
        return self.wait_ready(timeout) and spin_until(self.node, active, timeout)

    def spin(self, predicate, timeout: float = 20.0) -> bool:
        return spin_until(self.node, predicate, timeout)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        spin_until(self.node, lambda: time.monotonic() > end, seconds + 1)

    def reset(self, timeout: float = 60.0) -> Trigger.Response:
        fut = self.reset_client.call_async(Trigger.Request())
        assert self.spin(fut.done, timeout), "reset did not answer"
        return fut.result()

    def set_params(self, **values) -> list:
        fut = self.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin(fut.done, 20), "set_parameters did not answer"
        return list(fut.result().results)

    def get_param(self, name: str):
        fut = self.params.get_parameters([name])
        assert self.spin(fut.done, 20)
        return fut.result().values[0]

    def command(self, targets: dict[str, float], speeds: dict[str, float] | None = None) -> None:
        msg = JointState()
        msg.name = list(targets)
        msg.position = [float(v) for v in targets.values()]
        if speeds:
            msg.velocity = [float(speeds[k]) for k in targets]
        self.pub.publish(msg)

    def publish_raw(self, msg: JointState) -> None:
        self.pub.publish(msg)

    def latest_robot(self) -> I.RobotState | None:
        return self.robot[-1] if self.robot else None

    def close(self) -> None:
        self.node.destroy_node()
