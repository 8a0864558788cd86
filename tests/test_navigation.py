"""Closed-loop navigation: on the in-process twin, and through the ROS graph to one MCAP."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest


@pytest.mark.slow
def test_navigation_on_the_twin_reaches_a_goal_a_few_rolls_downhill(model):
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.planning.navigation import navigate
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    with TensegrityPhysics(SimConfig()) as ph:
        b = TwinBackend(ph, with_nodes=True)
        b.configure({"start_face": "TC-6"})
        b.reset()
        res = navigate(b, model, (0.25, 0.0), step_limit=10)
    assert res.reached, res.reason
    assert len(res.records) >= 2 and res.records[0].final_face == "TO-11"
    assert res.final_distance() <= 0.1
    # the model predicted where the robot went to within a centimetre per roll
    r0 = res.records[0]
    assert math.hypot(r0.xy[0] - r0.predicted_xy[0], r0.xy[1] - r0.predicted_xy[1]) < 0.01


@pytest.mark.slow
def test_a_gait_that_keeps_failing_is_not_tried_again(model):
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.planning.navigation import navigate
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    with TensegrityPhysics(SimConfig()) as ph:
        b = TwinBackend(ph, with_nodes=True)
        b.configure({"start_face": "TC-6", "actuation_factor": 0.2})  # nothing rolls
        b.reset()
        res = navigate(b, model, (0.25, 0.0), step_limit=6)
    assert not res.reached
    assert len(res.records) == 1 and res.records[0].final_face == "TC-6"
    assert "no plan" in res.reason


@pytest.mark.slow
def test_without_node_positions_the_robot_is_dead_reckoned_close_to_where_it_is(model):
    # the physical robot has no position sensor: face from the IMU, position from the model
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.planning.navigation import navigate
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    with TensegrityPhysics(SimConfig()) as ph:
        b = TwinBackend(ph, with_nodes=False)
        b.configure({"start_face": "TC-6"})
        b.reset()
        assert b.robot_state().nodes is None
        c0 = np.array(ph.centroid()[:2])
        res = navigate(b, model, (0.25, 0.0), step_limit=10)
        true_xy = np.array(ph.centroid()[:2]) - c0
    assert res.reached, res.reason
    assert {r.position for r in res.records} == {"dead-reckoned"}
    assert res.records[0].final_face == "TO-11"
    est = np.array(res.records[-1].xy)
    assert np.hypot(*(est - true_xy)) < 0.01 * len(res.records), (est, true_xy)


class _Cut(Exception):
    pass


class CutLink:
    """A twin backend whose link drops ``after`` seconds of sim time into the run."""

    def __init__(self, inner, after: float):
        self.inner, self.cut = inner, inner.now() + after
        self.kind = inner.kind

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def wait(self, dt: float) -> None:
        from tensegrity_eval.trial.backend import LinkLost

        if self.now() >= self.cut:
            raise LinkLost("no state from /w0 for 10 s")
        self.inner.wait(dt)


@pytest.mark.slow
def test_a_link_lost_mid_gait_ends_the_run_and_the_robot_is_told_to_hold(model):
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.planning.navigation import navigate
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    with TensegrityPhysics(SimConfig()) as ph:
        b = TwinBackend(ph, with_nodes=True)
        b.configure({"start_face": "TC-6"})
        b.reset()
        res = navigate(CutLink(b, 1.0), model, (0.25, 0.0), step_limit=10)
        held = ph.actuator_lengths().copy()
        ph.run(3.0)  # the actuators were moving towards the gait's targets at the cut
        after = ph.actuator_lengths()
    assert not res.reached and res.records == []
    assert res.reason.startswith("link lost: no state from /w0") and "held" in res.reason
    assert np.abs(np.asarray(after) - np.asarray(held)).max() < 5e-4  # they stopped


@pytest.mark.ros
def test_a_sim_node_lost_mid_navigation_ends_the_run_and_keeps_its_log(model, tmp_path):
    import os
    import signal

    from rosbags.rosbag2 import Reader

    from tensegrity_eval.runtime.graph import start_sim_nodes, stop_processes
    from tensegrity_eval.logs.mcaplog import read_trial_metadata
    from tensegrity_eval.nodes.navigator_node import run_navigation

    (worker,) = start_sim_nodes(1, prefix=f"/lost_{os.getpid()}_w")
    try:
        res, mcap, png = run_navigation(
            model, (0.25, 0.0), tmp_path, namespace=worker.namespace, step_limit=10,
            on_gait=lambda r: os.kill(worker.proc.pid, signal.SIGKILL))
    finally:
        stop_processes([(worker.namespace, worker.proc)])
    assert not res.reached and res.gaits == 1
    assert res.reason.startswith("link lost"), res.reason
    record, extra = read_trial_metadata(mcap)
    assert record.outcome == "aborted" and record.reason == res.reason
    assert len(json.loads(extra["gait_records"])) == 1
    with Reader(mcap) as r:  # the log of the gait that ran is kept, readable by others
        assert sum(1 for _ in r.messages()) > 10
    assert png.stat().st_size > 1000


@pytest.mark.ros
def test_navigate_through_the_ros_graph_logs_one_mcap_with_per_gait_records(model, tmp_path):
    from rosbags.rosbag2 import Reader

    from tensegrity_eval.logs.mcaplog import read_trial_metadata
    from tensegrity_eval.nodes.navigator_node import run_navigation

    first = model.options("TC-6", 0.0)[0]
    goal = tuple(1.5 * first.displacement)  # one roll, 0.13 m: beyond the 0.1 m tolerance
    res, mcap, png = run_navigation(model, goal, tmp_path, step_limit=3)
    assert res.reached, res.reason
    record, extra = read_trial_metadata(mcap)
    assert record.campaign == "navigation" and record.outcome == "success"
    gaits = json.loads(extra["gait_records"])
    assert len(gaits) == res.gaits >= 1 and gaits[0]["final_face"] == "TO-11"
    assert float(extra["planning_cpu_s"]) == pytest.approx(res.planning_cpu_s, abs=1e-4)
    assert res.planning_cpu_s > 0
    with Reader(mcap) as r:  # an independent reader sees the robot's messages
        assert sum(1 for _ in r.messages()) > 10
    assert png.stat().st_size > 1000


@pytest.mark.ros
def test_the_navigator_node_takes_a_goal_pose_and_reports_reaching_it(model, tmp_path, ros):
    import os
    import signal
    import subprocess
    import sys
    import time

    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    from conftest import spin_until
    from tensegrity_eval.runtime.graph import start_sim_nodes, stop_processes

    path = tmp_path / "model.json"
    model.save(path)
    first = model.options("TC-6", 0.0)[0]
    goal = 1.5 * first.displacement
    (worker,) = start_sim_nodes(1, prefix=f"/nav_{os.getpid()}_w")
    nav = subprocess.Popen([sys.executable, "-m", "tensegrity_eval.nodes.navigator_node", "--ros-args",
                            "-p", f"robot_namespace:={worker.namespace}", "-p", f"model:={path}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = ros.create_node(f"nav_probe_{os.getpid()}")
    got: list[dict] = []
    node.create_subscription(String, "navigator/status", lambda m: got.append(json.loads(m.data)), 10)
    pub = node.create_publisher(PoseStamped, "goal_pose", 10)
    try:
        deadline = time.monotonic() + 60
        while not any(s["state"] == "accepted" for s in got) and time.monotonic() < deadline:
            msg = PoseStamped()
            msg.pose.position.x, msg.pose.position.y = float(goal[0]), float(goal[1])
            pub.publish(msg)
            spin_until(node, lambda: any(s["state"] == "accepted" for s in got), 2.0)
        assert spin_until(node, lambda: any(s["state"] == "done" for s in got), 120), got
        done = next(s for s in got if s["state"] == "done")
        assert done["reached"] and done["gaits"] >= 1, done
        assert any(s["state"] == "moving" and s["final_face"] == "TO-11" for s in got)
        bad = PoseStamped()
        bad.pose.position.x = math.nan
        pub.publish(bad)
        assert spin_until(node, lambda: any(s["state"] == "rejected" for s in got), 10)
    finally:
        node.destroy_node()
        nav.send_signal(signal.SIGINT)
        out, err = nav.communicate(timeout=30)
        stop_processes([(worker.namespace, worker.proc)])
    assert nav.returncode == 0 and "Traceback" not in err, err


def test_the_study_table_counts_arrivals_with_a_ci_and_what_ended_the_others():
    from tensegrity_eval.planning.study import study_markdown, study_table

    rows = [{"goal": "downhill", "objective": "recovery", "replan": True, "sample": j,
             "outcome": o, "reached": o == "reached", "gaits": 5, "sim_s": 50.0,
             "predicted_p": 0.1, "reason": why, "plan_cpu_s": 0.1 * (j + 1)}
            for j, (o, why) in enumerate([("reached", "within 0.1 m of the goal")] * 3
                                         + [("failed", "step limit (40 gaits) reached"),
                                            ("no plan", "no plan from TC-2 at (0.1, 0) m: x"),
                                            ("infeasible", "cannot stand on TC-6")])]
    (t,) = study_table(rows)
    assert (t["reached"], t["runs"]) == (3, 5)  # the infeasible sample is not a run
    assert 0.2 < t["ci_low"] < 0.6 < t["ci_high"] < 1.0
    assert t["ended"] == {"step limit": 1, "no plan": 1}
    assert "| downhill | recovery | yes | no plan 1, step limit 1 |" in study_markdown([t])
    # planning CPU over the 5 runs, the infeasible one left out: 0.1 ... 0.5 s
    assert (t["plan_cpu_mean"], t["plan_cpu_max"]) == pytest.approx((0.3, 0.5))
    assert "| 0.100 | 0.30 / 0.50 |" in study_markdown([t])


def test_a_study_that_did_not_record_planning_cpu_says_so_rather_than_zero():
    from tensegrity_eval.planning.study import study_markdown, study_table

    rows = [{"goal": "uphill", "objective": "fewest", "replan": True, "sample": 0,
             "outcome": "failed", "reached": False, "gaits": 40, "sim_s": 400.0,
             "predicted_p": 0.0, "reason": "step limit (40 gaits) reached"}]
    (t,) = study_table(rows)
    assert "| 0.000 | - / - |" in study_markdown([t])


def test_the_navigator_help_lists_its_parameters_and_starts_nothing(capsys, monkeypatch):
    import tensegrity_msgs_py.stop as stop

    from tensegrity_eval.nodes.navigator_node import NAVIGATOR_PARAMETERS, main

    def no_ros(*_a, **_k):
        raise AssertionError("--help started rclpy")

    monkeypatch.setattr(stop, "init_rclpy", no_ros)
    assert main(["navigator", "--help"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {n} = " in out for n in NAVIGATOR_PARAMETERS)
    assert "one of robust, fewest, recovery" in out


@pytest.mark.ros
def test_navigate_stopped_by_a_signal_says_what_was_done_and_promises_no_resume(
        model, tmp_path, monkeypatch, capsys):
    """Issue 34, item 4: a navigation stopped by SIGINT/SIGTERM said "finished trials are
    kept: run the same command again to resume" -- nothing resumes a navigation. It now
    says it was stopped, after how many gaits, and where the log of them is."""
    import os
    import signal

    from tensegrity_eval.cli import main
    from tensegrity_eval.logs.mcaplog import read_trial_metadata
    from tensegrity_eval.nodes import navigator_node

    real = navigator_node.navigate

    def stopped_after_one_gait(*args, on_gait=None, **kwargs):
        def landed(record):
            if on_gait is not None:
                on_gait(record)
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` would, mid-navigation

        return real(*args, on_gait=landed, **kwargs)

    monkeypatch.setattr(navigator_node, "navigate", stopped_after_one_gait)
    path = tmp_path / "model.json"
    model.save(path)
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        code = main(["navigate", "--goal", "0.25,0", "--model", str(path), "--step-limit",
                     "10", "--out", str(tmp_path / "nav")])
    finally:  # the command leaves them ignored after a stop: the rest of the run needs them
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])
    err = capsys.readouterr().err.strip().splitlines()
    log = tmp_path / "nav" / "navigation.mcap"
    assert code == 143
    assert err[-1] == ("tensegrity-eval navigate: stopped by SIGTERM after 1 gait(s), goal not "
                       f"reached; the run so far is logged in {log}"), err
    assert not any("resume" in line for line in err)
    record, extra = read_trial_metadata(log)  # the gait done is there, the stop its reason
    assert record.outcome == "aborted" and record.reason == "stopped by SIGTERM"
    assert len(json.loads(extra["gait_records"])) == 1
