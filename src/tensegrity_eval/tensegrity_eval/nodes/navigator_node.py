"""Navigation through the ROS graph: ``tensegrity-eval navigate`` and the ``navigator``
node.

Both drive a sim node or a hardware node through the same command/state interfaces as
campaigns (:class:`tensegrity_eval.trial.ros_backend.RosBackend`). The whole run is one MCAP
file (every message of the robot, and the per-gait records in its metadata), plus a
ground-track plot. The node takes goals on ``goal_pose`` (``geometry_msgs/PoseStamped``,
as the "2D goal" tools of RViz and Foxglove publish; x, y relative to where the robot
stood when the goal arrived) and reports progress as JSON on ``navigator/status``
(``std_msgs/String``).
"""
from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import RobotKind, TrialRecord
from tensegrity_msgs_py.node_params import declare_parameters, usage, wants_help
from tensegrity_msgs_py.settings import Setting, SettingError, Settings
from tensegrity_msgs_py.stop import Interrupted, ensure_rclpy, init_rclpy, shutdown_rclpy
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE
from tensegrity_sim.registry import DEFAULT_ENGINE

from tensegrity_eval import code_version
from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.logs.mcaplog import TrialLog
from tensegrity_eval.planning.model import PlannerError, TransitionModel
from tensegrity_eval.planning.navigation import NavigationResult, navigate
from tensegrity_eval.planning.planner import PlannerSettings
from tensegrity_eval.planning.policy import navigation_objectives
from tensegrity_eval.runtime.liveness import watch_robot_process
from tensegrity_eval.trial.gait import model_path


def plot_track(res: NavigationResult, path: Path) -> None:
    """Centroid path (executed), the first plan (predicted), faces touched, the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 5))
    xs = [0.0] + [r.xy[0] for r in res.records]
    ys = [0.0] + [r.xy[1] for r in res.records]
    ax.plot(xs, ys, "-o", ms=3, label="executed (centroid)")
    for r in res.records:
        ax.annotate(r.final_face, r.xy, fontsize=6, alpha=0.7)
    if res.plans:
        px = [0.0] + [s.after.xy[0] for s in res.plans[0].steps]
        py = [0.0] + [s.after.xy[1] for s in res.plans[0].steps]
        ax.plot(px, py, "--", alpha=0.6, label=f"first plan (p = {res.plans[0].probability:.2f})")
    ax.add_patch(plt.Circle(res.goal, PlannerSettings().tolerance, fill=False, color="g"))
    ax.plot(*res.goal, "g*", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (downhill)")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{res.objective}, {'re-planning' if res.replan else 'open loop'}: "
                 f"{'reached' if res.reached else 'not reached'} in {res.gaits} gaits")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def log_navigation(log, res: NavigationResult, kind: str, wall: float,
                   physics: str | None = None) -> Path:
    last = res.records[-1] if res.records else None
    start = res.start.face if res.start else "unknown"
    record = TrialRecord(
        campaign="navigation", trial_id="navigation", gait_id=0, start_face=start,
        expected_face=res.plans[0].steps[-1].after.face if res.plans and res.plans[0].steps
        else start, final_face=last.final_face if last else start, parameters={}, seed=0,
        outcome="success" if res.reached else
        ("aborted" if res.reason.startswith(("link lost", "stopped by")) else "failure"),
        reason=res.reason,
        travel=math.hypot(*last.xy) if last else 0.0, duration=wall, sim_duration=res.duration,
        code_version=code_version(), backend=kind)
    extra = {"analysis": "navigation", "goal_m": json.dumps(list(res.goal)),
             "objective": res.objective, "replan": "true" if res.replan else "false",
             "planning_cpu_s": f"{res.planning_cpu_s:.4f}",
             "gait_records": json.dumps([r.as_dict() for r in res.records]),
             "first_plan": json.dumps([{"gait_id": s.transition.source_id, "face": s.after.face,
                                        "p": s.transition.p, "xy": list(s.after.xy)}
                                       for s in (res.plans[0].steps if res.plans else ())])}
    if res.predicted_reach is not None:  # the policy's prediction from the start
        extra["policy"] = json.dumps({"predicted_reach": res.predicted_reach,
                                      "expected_gaits": res.expected_gaits})
    if kind == RobotKind.SIM and physics:  # the engine of a sim node this run started
        extra["physics"] = physics
    return log.commit(record, extra)


class NavigationStopped(Interrupted):
    """A stop signal (``signum``) ended a navigation after ``gaits`` gaits; their log (the
    robot's messages up to the stop, the gaits' records) is committed at ``log``. Nothing
    resumes a navigation: a new goal starts a new one."""

    def __init__(self, signum: int | None, gaits: int, log: Path):
        super().__init__(signum)
        self.gaits, self.log = gaits, log


def run_navigation(model: TransitionModel, goal: Sequence[float], out: str | Path,
                   objective: str = "robust", replan: bool = True, namespace: str | None = None,
                   kind: str = "sim", step_limit: int = 40, on_gait=None,
                   settings: PlannerSettings | None = None, physics: str = DEFAULT_ENGINE,
                   ) -> tuple[NavigationResult, Path, Path]:
    """Navigate a sim node (started here on ``physics`` unless ``namespace`` is given) or the hardware
    node in ``namespace``; returns (result, MCAP path, plot path). ``on_gait`` is called
    with each :class:`GaitRecord` as it happens. A stop signal during the gaits raises
    :class:`NavigationStopped` once the log of the gaits done is committed (before
    them: the KeyboardInterrupt as it came, no log)."""
    import rclpy

    from tensegrity_eval.runtime.graph import (CAMPAIGN_SIM_PARAMS, EvalError, robot_backends, start_sim_nodes,
                        stop_processes)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    own = ensure_rclpy()
    workers = []
    try:
        if not namespace:
            if kind != RobotKind.SIM:
                raise EvalError("the hardware backend needs the namespace of a running hw_node")
            workers = start_sim_nodes(1, params=CAMPAIGN_SIM_PARAMS + (f"physics:={physics}",))
            namespace = workers[0].namespace
        node = rclpy.create_node("navigate")
        try:
            target = "sim_node" if kind == RobotKind.SIM else "hw_node"
            with robot_backends(node, [namespace], kind, target) as (backend,):
                _watch(node, backend, workers, target)  # a killed node is seen at once
                backend.configure({**(P.design_values() if kind == RobotKind.SIM else {}),
                                   "start_face": DEFAULT_START_FACE})
                backend.reset()
                t0 = time.perf_counter()
                done: list = []  # the gaits done, for the log of a stopped run

                def landed(record) -> None:
                    done.append(record)
                    if on_gait is not None:
                        on_gait(record)

                with TrialLog(out / "navigation.mcap") as log:
                    backend.begin_log(log.write)
                    stopped: KeyboardInterrupt | None = None
                    try:
                        res = navigate(backend, model, goal, objective, replan,
                                       settings=settings, step_limit=step_limit,
                                       on_gait=landed, executor=GRAPH_EXECUTOR)
                    except KeyboardInterrupt as e:  # a stop signal: keep what was done
                        stopped = e
                    finally:
                        backend.end_log()
                    signum = getattr(stopped, "signum", None)
                    if stopped is not None:
                        why = signal.Signals(signum).name if signum is not None else "interrupt"
                        res = NavigationResult(
                            (float(goal[0]), float(goal[1])), objective, replan, False,
                            f"stopped by {why}", records=done,
                            duration=sum(r.duration for r in done))
                    path = log_navigation(log, res, kind, time.perf_counter() - t0,
                                          physics if workers else None)
                    if stopped is not None:
                        raise NavigationStopped(signum, len(done), path) from None
        finally:
            node.destroy_node()
    finally:
        stop_processes([(w.namespace, w.proc) for w in workers if w.proc is not None])
        if own and rclpy.ok():
            rclpy.shutdown()
    plot = out / "ground_track.png"
    plot_track(res, plot)
    return res, path, plot


def _watch(node, backend, workers, target: str) -> None:
    """Let ``backend`` see its robot's process die (not only, 10 s later, its silence):
    the sim worker started here, else the local process behind the user's node."""
    if workers:
        backend.worker = workers[0]
    elif backend.worker is None:
        backend.worker = watch_robot_process(
            node, backend.qualified(I.ACTUATOR_STATE_TOPIC), target, backend.namespace,
            backend.qualified(I.ACTUATOR_COMMAND_TOPIC))


#: How the executor runs each gait through the ROS graph: the robustness campaign's
#: settings (each look is a round trip to a lock-stepped node).
GRAPH_EXECUTOR = gait_executor_settings()

def _either(items: Sequence[str]) -> str:
    """``a, b, or c`` (``a or b``; ``a``)."""
    if len(items) < 3:
        return " or ".join(items)
    return ", ".join(items[:-1]) + ", or " + items[-1]


def navigator_parameters() -> Settings:
    """The navigator node's parameters (read when it starts); ``objective`` offers the
    objectives registered in :data:`.planner.OBJECTIVES` and the policy
    (:func:`.policy.navigation_objectives`)."""
    objectives = navigation_objectives()
    return Settings([
        Setting("robot_namespace", "", "namespace of the robot node to drive (e.g. /w0; "
                "required)", read_only=True),
        Setting("kind", RobotKind.SIM.value, "the robot node: sim_node or hw_node", choices=tuple(RobotKind),
                read_only=True),
        Setting("objective", "robust", "planner: " + _either(
                    list(objectives.values())), choices=tuple(objectives)),
        Setting("replan", True, "plan again from what was observed after a gait lands "
                "elsewhere"),
        Setting("model", "", "transition model JSON, or a named library's: current, v1-nested "
                "('' = current, the packaged one)", read_only=True),
    ])


def __getattr__(name: str) -> Any:
    """``NAVIGATOR_PARAMETERS``: :func:`navigator_parameters` as the registry stands now."""
    if name == "NAVIGATOR_PARAMETERS":
        return navigator_parameters()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def settings_markdown() -> str:
    """The docs table of the navigator node's parameters."""
    return navigator_parameters().markdown()


class Navigator:
    """Goals on ``goal_pose`` -> a navigation of the robot behind ``backend``, progress as
    JSON on ``navigator/status``; one navigation at a time."""

    def __init__(self, node, backend, model: TransitionModel):
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        self.node, self.backend, self.model = node, backend, model
        self._string = String
        self._status = node.create_publisher(String, "navigator/status", 10)
        self._busy = threading.Lock()
        node.create_subscription(PoseStamped, "goal_pose", self._on_goal, 10)

    def say(self, **kw: Any) -> None:
        self._status.publish(self._string(data=json.dumps(kw)))

    def _param(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    def _on_goal(self, msg) -> None:
        goal = (msg.pose.position.x, msg.pose.position.y)
        if not all(math.isfinite(v) for v in goal):
            self.say(state="rejected", reason=f"goal {goal} is not finite")
            return
        if not self._busy.acquire(blocking=False):
            self.say(state="rejected", reason="a navigation is running")
            return
        self.say(state="accepted", goal=list(goal))
        threading.Thread(target=self._work, args=(goal,), daemon=True).start()

    def _work(self, goal) -> None:
        try:
            res = navigate(self.backend, self.model, goal, self._param("objective"),
                           bool(self._param("replan")), executor=GRAPH_EXECUTOR,
                           on_gait=lambda r: self.say(state="moving", **r.as_dict()))
            self.say(state="done", reached=res.reached, reason=res.reason, gaits=res.gaits)
        except Exception as e:  # noqa: BLE001 - report, stay alive for the next goal
            self.say(state="error", reason=str(e))
        finally:
            self._busy.release()


def _check_change(params):
    """A run-time change (``ros2 param set /navigator objective ...``) checked by its setting."""
    from rcl_interfaces.msg import SetParametersResult

    settings = navigator_parameters()
    for p in params:
        try:
            settings.check({p.name: p.value}) if p.name in settings else None
        except SettingError as e:
            return SetParametersResult(successful=False, reason=str(e))
    return SetParametersResult(successful=True)


def main(argv: list[str] | None = None) -> int:
    """The ``navigator`` node: goals on goal_pose, progress on navigator/status."""
    args = sys.argv if argv is None else argv
    if wants_help(args):
        print(usage("navigator", "Takes goals on goal_pose (geometry_msgs/PoseStamped, x/y "
                    "relative to where the robot stands) and drives the robot in "
                    "robot_namespace there, re-planning after every gait; progress as JSON "
                    "on navigator/status (std_msgs/String).", navigator_parameters().values()))
        return 0
    import rclpy


    from tensegrity_eval.runtime.graph import robot_backends

    stop = init_rclpy(args)
    node = rclpy.create_node("navigator")
    try:
        try:
            settings = navigator_parameters()
            declare_parameters(node, settings.values(), SettingError)
            ns, kind = node.get_parameter("robot_namespace").value, node.get_parameter("kind").value
            if not ns:
                raise SettingError("set robot_namespace (e.g. -p robot_namespace:=/w0)")
            settings.check({n: node.get_parameter(n).value for n in settings})
            model = TransitionModel.load(node.get_parameter("model").value or default_model_path())
            node.add_on_set_parameters_callback(_check_change)
        except (SettingError, PlannerError) as e:
            print(f"navigator: {e}", file=sys.stderr)
            return 2
        with robot_backends(node, [ns], kind, "sim_node" if kind == RobotKind.SIM else "hw_node") as (b,):
            _watch(node, b, [], "sim_node" if kind == RobotKind.SIM else "hw_node")
            Navigator(node, b, model)
            print(f"navigator ready: goals on {node.resolve_topic_name('goal_pose')}", flush=True)
            while not stop.requested:
                stop.event.wait(0.1)
        return 0
    finally:
        node.destroy_node()
        shutdown_rclpy(stop)


def default_model_path() -> Path:
    return model_path("current")


if __name__ == "__main__":
    sys.exit(main())
