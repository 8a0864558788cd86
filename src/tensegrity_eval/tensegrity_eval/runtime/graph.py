"""Graph orchestration shared by the eval node, the CLI, the study and the navigator:
sim worker processes in run-unique namespaces, robot backends spun on one thread, the
operator console of the hardware node, the output-directory lock and the campaign run
itself. The nodes and commands stay thin over this module (as ros2cli's verbs over its
api modules).
"""
from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_msgs_py.stop import ensure_rclpy

from tensegrity_eval.campaigns.analyses import write_report
from tensegrity_eval.campaigns.config import CAMPAIGN_SIM_SETTINGS, CampaignConfig
from tensegrity_eval.runtime.runner import CampaignRunner, EvalError, out_dir_lock
from tensegrity_eval.trial.backend import BackendError
from tensegrity_eval.trial.ros_backend import RosBackend


CAMPAIGN_SIM_PARAMS = tuple(f"{k}:={v!r}" for k, v in CAMPAIGN_SIM_SETTINGS.items())


def run_prefix() -> str:
    """Namespace prefix unique to this campaign run, e.g. ``/tensegrity_3f2a_9c1e_w``: two
    campaigns in one ROS domain never share a worker namespace."""
    return f"/tensegrity_{os.getpid():x}_{secrets.token_hex(2)}_w"


def _libc_prctl():
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return None


#: Resolved here, in the parent: the child between fork and exec must not import or
#: look anything up (another thread of the parent may have held a lock at fork time).
_PRCTL = _libc_prctl()


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """PR_SET_PDEATHSIG: the kernel sends SIGTERM to the worker when the thread that
    started it dies (with the watchdog on $TENSEGRITY_PARENT_PID for the process)."""
    if _PRCTL is not None:
        _PRCTL(1, 15)  # PR_SET_PDEATHSIG = 1, SIGTERM = 15


class SimWorker:
    """One sim node process in its own namespace, which dies with this process (the
    kernel's parent-death signal, and the node's own watchdog on its parent pid)."""

    def __init__(self, namespace: str, params: Sequence[str] = CAMPAIGN_SIM_PARAMS):
        self.namespace = namespace
        self.params = tuple(params)
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.start()

    def start(self) -> None:
        args = [sys.executable, "-m", "tensegrity_sim.sim_node", "--ros-args", "-r",
                f"__ns:={self.namespace}"]
        for p in self.params:
            args += ["-p", p]
        env = {**os.environ, "TENSEGRITY_PARENT_PID": str(os.getpid())}
        # stderr to a file, not a pipe nobody reads (a full pipe would block the worker)
        self.stderr = tempfile.TemporaryFile(mode="w+")
        # a session of its own: a Ctrl-C at the terminal reaches the driver only, which
        # stops its workers in order (they die with it in any case: _die_with_parent)
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self.stderr,
                                     text=True, env=env, preexec_fn=_die_with_parent,
                                     start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def exit_text(self) -> str:
        code = self.proc.poll() if self.proc is not None else None
        if code is None:
            return "running"
        if code < 0:
            try:
                return f"was killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"was killed by signal {-code}"
        try:
            self.stderr.seek(0)
            last = [ln for ln in self.stderr.read().splitlines() if ln.strip()][-1:]
        except (OSError, ValueError):
            last = []
        return f"exited with code {code}" + (f" ({last[0].strip()[:200]})" if last else "")

    def restart(self) -> None:
        """Replace a dead (or hung) worker process by a fresh one in the same namespace."""
        stop_processes([(self.namespace, self.proc)] if self.proc is not None else [], 5.0)
        self.stderr.close()
        self.restarts += 1
        self.start()


def start_sim_nodes(n: int, prefix: str | None = None,
                    params: Sequence[str] = CAMPAIGN_SIM_PARAMS) -> list[SimWorker]:
    """Start ``n`` sim node processes, each in its own namespace under ``prefix``
    (default: a prefix unique to this run)."""
    prefix = prefix or run_prefix()
    return [SimWorker(f"{prefix}{i}", params) for i in range(n)]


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


        self._String = String
        self._ask, self._show = ask, show
        ns = namespace.rstrip("/")
        self._pub = node.create_publisher(String, f"{ns}/{I.OPERATOR_RESPONSE_TOPIC}",
                                          I.OPERATOR_RESPONSE_QOS.to_rclpy())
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
    stale, reset_timeout = (10.0, 120.0) if kind == RobotKind.SIM else (3.0, 900.0)
    backends = [RosBackend(node, ns, node_name=node_name, kind=kind, stale_after=stale,
                           reset_timeout=reset_timeout) for ns in namespaces]
    # one executor thread: the trial threads only block on conditions and futures that
    # its callbacks resolve; measured faster than MultiThreadedExecutor (21 s vs 27-38 s
    # for 72 trials), whose per-spin wait-set rebuild dominated the eval node's CPU
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stopping = threading.Event()

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:  # the context went down under it: the end
            pass
        except Exception as e:  # noqa: BLE001 - an entity destroyed under a late wake-up
            # (rclpy's InvalidHandle) while stopping is the end too; before, it is said
            # once, without a traceback from a thread the interpreter is shutting down
            if not stopping.is_set():
                print(f"tensegrity-eval: the ROS executor stopped: {type(e).__name__}: {e}",
                      file=sys.stderr)

    spinner = threading.Thread(target=spin, daemon=True, name="eval-spin")
    spinner.start()
    try:
        for b, ns in zip(backends, namespaces, strict=True):
            if not b.wait_ready(timeout):
                raise EvalError(f"no robot answered in namespace {ns!r} within {timeout:g} s "
                                f"(is {ns}/{node_name} running in ROS_DOMAIN_ID "
                                f"{os.environ.get('ROS_DOMAIN_ID', '0')}?)")
        yield backends
    finally:
        stopping.set()
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)


def run_campaign(config: CampaignConfig, out: str | Path, namespaces: Sequence[str] | None = None,
                 progress: bool = True, node_name: str = "eval_node",
                 operator_console: bool = False, summary: list | None = None,
                 node: Node | None = None, on_trial=None) -> tuple[list, dict]:
    """Run ``config`` through the ROS graph; starts sim nodes unless namespaces are given.

    Robots the user started (``namespaces``) are switched to the campaign's stepping mode
    (sim: CAMPAIGN_SIM_SETTINGS, whatever they were started with) and every parameter the
    campaign changed on them (that, the start face, the sampled parameters) is set back
    to its value from before the campaign when it ends, also when it fails.

    ``summary`` (a list), if given, receives the run's :class:`CampaignSummary`: the
    caller must check ``complete`` (a dead worker is restarted and its trial run again;
    a trial that still did not run is missing, never silently dropped). ``node``: the
    node to run on (the eval node with its parameters); default a new ``node_name``.
    ``on_trial(outcome)``: called after every finished trial (CampaignRunner's)."""
    workers: list[SimWorker] = []
    with out_dir_lock(out):
        own_context = ensure_rclpy()
        try:
            if not namespaces:
                if config.backend != RobotKind.SIM:
                    raise EvalError("the hardware backend needs the namespace of a running hw_node")
                workers = start_sim_nodes(config.workers, params=CAMPAIGN_SIM_PARAMS
                                          + (f"physics:={config.physics}",))
                namespaces = [w.namespace for w in workers]
            own_node = node is None
            # a node of its own has no parameters: no parameter services (7 fewer entities
            # in every spin of the executor that serves the campaign's states)
            ros_node = (rclpy.create_node(node_name, start_parameter_services=False)
                        if node is None else node)
            if operator_console:
                for ns in namespaces:
                    OperatorConsole(ros_node, ns)
            try:
                target = "sim_node" if config.backend == RobotKind.SIM else "hw_node"
                with robot_backends(ros_node, namespaces, config.backend, target) as backends:
                    # no workers when the robots are the user's nodes (namespaces given)
                    for b, w in zip(backends, workers, strict=False):
                        b.worker = w
                    users = [b for b in backends if b.worker is None]
                    if config.backend == RobotKind.SIM:  # a user's sim node runs its own engine
                        for b in users:
                            ran = b.parameter("physics")
                            if ran is not None and ran != config.physics:
                                raise EvalError(f"{b.target} runs physics {ran!r}, the "
                                                f"campaign asks for {config.physics!r} (start "
                                                f"it with -p physics:={config.physics})")
                    try:
                        if config.backend == RobotKind.SIM:  # every sim node in the campaign's mode
                            for b in backends:
                                b.configure(CAMPAIGN_SIM_SETTINGS)
                        runner = CampaignRunner(config, out, backends, progress=progress,
                                                on_trial=on_trial)
                        outcomes = runner.run_into(summary)
                    finally:
                        _restore(ros_node, users)
            finally:
                if own_node:
                    ros_node.destroy_node()
            files = write_report(outcomes, out, title=config.campaign)
            return outcomes, files
        finally:
            stop_processes([(w.namespace, w.proc) for w in workers if w.proc is not None])
            if own_context and rclpy.ok():
                rclpy.shutdown()


def _restore(node: Node, backends: Sequence[RosBackend]) -> None:
    """Set the robots' parameters back (a robot that does not answer is warned about)."""
    for b in backends:
        try:
            names = b.restore()
        except BackendError as e:
            node.get_logger().warning(f"could not restore the parameters of {b.target}: {e}")
        else:
            if names:
                node.get_logger().info(f"restored {b.target}: {', '.join(names)}")
