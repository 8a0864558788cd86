"""ROS 2 evaluation node: runs a campaign against sim nodes (or the hardware node).

``ros2 run tensegrity_eval eval_node --ros-args -p analysis:=robustness -p workers:=2``

Parameters: ``analysis`` (robustness | sensitivity), ``config`` (YAML path, optional),
``out`` (output directory), ``workers`` (parallel sim nodes), ``namespaces`` (robots to
use; empty = start ``workers`` sim nodes in namespaces /tensegrity_w0.. itself),
``samples`` (overrides the config when > 0), ``gaits`` (ids; empty = config).

The node only wires ROS: the campaign, the executor and the logs are plain modules.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from .campaign import CampaignConfig, CampaignRunner, load_config
from .report import write_report
from .ros_backend import RosBackend

#: Sim node settings for campaigns: as fast as possible, state at CAMPAIGN_PUBLISH_RATE Hz
#: of sim time (the executor reacts at that rate; 5 Hz measured faster than 10 Hz for a
#: whole campaign), markers at 1 Hz.
CAMPAIGN_PUBLISH_RATE = 5.0
CAMPAIGN_SIM_PARAMS = ("real_time_factor:=0.0", f"publish_rate:={CAMPAIGN_PUBLISH_RATE}",
                       "marker_rate:=1.0")


class EvalError(RuntimeError):
    """The campaign could not start (no robot answered, bad config)."""


def start_sim_nodes(n: int, prefix: str = "/tensegrity_w",
                    params: Sequence[str] = CAMPAIGN_SIM_PARAMS) -> list[tuple[str, subprocess.Popen]]:
    """Start ``n`` sim node processes, each in its own namespace."""
    procs = []
    for i in range(n):
        ns = f"{prefix}{i}"
        args = [sys.executable, "-m", "tensegrity_sim.sim_node", "--ros-args", "-r", f"__ns:={ns}"]
        for p in params:
            args += ["-p", p]
        procs.append((ns, subprocess.Popen(args, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.PIPE, text=True)))
    return procs


def stop_processes(procs: Sequence[tuple[str, subprocess.Popen]], timeout: float = 10.0) -> None:
    for _, p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for _, p in procs:
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class OperatorConsole:
    """Shows the robot's operator prompts on this terminal and sends the answers back."""

    def __init__(self, node: Node, namespace: str, ask=input, show=print):
        from std_msgs.msg import String

        from tensegrity_msgs_py import interfaces as I

        self._String = String
        self._ask, self._show = ask, show
        ns = namespace.rstrip("/")
        self._pub = node.create_publisher(String, f"{ns}/{I.OPERATOR_RESPONSE_TOPIC}",
                                          I.OPERATOR_QOS.to_rclpy())
        node.create_subscription(String, f"{ns}/{I.OPERATOR_PROMPT_TOPIC}", self._on_prompt,
                                 I.OPERATOR_QOS.to_rclpy())

    def _on_prompt(self, msg) -> None:
        def answer():
            self._show(f"\n[robot] {msg.data}")
            try:
                reply = self._ask("> ")
            except EOFError:
                reply = "cancel"
            self._pub.publish(self._String(data=reply.strip()))
        threading.Thread(target=answer, daemon=True).start()


@contextmanager
def robot_backends(node: Node, namespaces: Sequence[str], kind: str = "sim",
                   node_name: str = "sim_node", timeout: float = 60.0) -> Iterator[list[RosBackend]]:
    """Backends for the robots in ``namespaces``, with the node spun on a background thread."""
    stale, reset_timeout = (10.0, 120.0) if kind == "sim" else (3.0, 900.0)
    backends = [RosBackend(node, ns, node_name=node_name, kind=kind, stale_after=stale,
                           reset_timeout=reset_timeout) for ns in namespaces]
    # one executor thread: the trial threads only block on conditions and futures that
    # its callbacks resolve; measured faster than MultiThreadedExecutor (21 s vs 27-38 s
    # for 72 trials), whose per-spin wait-set rebuild dominated the eval node's CPU
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        for b, ns in zip(backends, namespaces):
            if not b.wait_ready(timeout):
                raise EvalError(f"no robot answered in namespace {ns!r} within {timeout:g} s "
                                f"(is {ns}/{node_name} running in ROS_DOMAIN_ID "
                                f"{os.environ.get('ROS_DOMAIN_ID', '0')}?)")
        yield backends
    finally:
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)


def run_campaign(config: CampaignConfig, out: str | Path, namespaces: Sequence[str] | None = None,
                 progress: bool = True, node_name: str = "eval_node",
                 operator_console: bool = False) -> tuple[list, dict]:
    """Run ``config`` through the ROS graph; starts sim nodes unless namespaces are given."""
    started: list[tuple[str, subprocess.Popen]] = []
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init()
    try:
        if not namespaces:
            if config.backend != "sim":
                raise EvalError("the hardware backend needs the namespace of a running hw_node")
            started = start_sim_nodes(config.workers)
            namespaces = [ns for ns, _ in started]
        node = rclpy.create_node(node_name)
        if operator_console:
            for ns in namespaces:
                OperatorConsole(node, ns)
        try:
            target = "sim_node" if config.backend == "sim" else "hw_node"
            with robot_backends(node, namespaces, config.backend, target) as backends:
                runner = CampaignRunner(config, out, backends, progress=progress)
                outcomes = runner.run()
        finally:
            node.destroy_node()
        files = write_report(outcomes, out, title=config.campaign)
        return outcomes, files
    finally:
        stop_processes(started)
        if own_context and rclpy.ok():
            rclpy.shutdown()


class EvalNode(Node):
    """Declares the campaign parameters; :func:`main` runs the campaign they describe."""

    def __init__(self):
        super().__init__("eval_node")
        self.declare_parameter("analysis", "robustness")
        self.declare_parameter("config", "")
        self.declare_parameter("out", "out/campaign")
        self.declare_parameter("workers", 2)
        self.declare_parameter("samples", 0)
        self.declare_parameter("gaits", [0])
        self.declare_parameter("namespaces", [""])

    def settings(self) -> dict[str, Any]:
        g = self.get_parameter
        gaits = [int(i) for i in g("gaits").value if int(i) > 0]
        return {"analysis": g("analysis").value, "config": g("config").value or None,
                "out": g("out").value, "namespaces": [n for n in g("namespaces").value if n],
                "overrides": {"workers": int(g("workers").value),
                              "samples": int(g("samples").value) or None,
                              "gaits": gaits or None}}


def main(argv: list[str] | None = None) -> int:
    rclpy.init(args=argv if argv is not None else sys.argv)
    try:
        node = EvalNode()
        s = node.settings()
        node.destroy_node()
        config = load_config(s["analysis"], s["config"], s["overrides"])
        _, files = run_campaign(config, s["out"], s["namespaces"])
        print(f"report: {files['report']}")
        return 0
    except KeyboardInterrupt:
        return 130
    except Exception as e:  # noqa: BLE001 - a clear message, not a traceback, for users
        print(f"eval_node: {e}", file=sys.stderr)
        return 2
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
