"""A campaign on the hardware backend: eval -> hw node -> serial pty -> twin-backed
firmware emulator, with the operator scripted through the ROS prompt topic."""
from __future__ import annotations

import os
import signal
import threading
import time

from std_msgs.msg import String

from hwtools import start_emulator, start_hw_node
from simclient import stop_process
from tensegrity_eval.campaigns.campaign import TAINTED_DIR, load_config
from tensegrity_eval.runtime.graph import run_campaign
from tensegrity_eval.logs.mcaplog import (PART_SUFFIX, iter_messages, read_trial_metadata,
                                          read_trial_record, trial_files)
from tensegrity_msgs_py import interfaces as I
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


class ScriptedOperator:
    """Answers the robot's prompts on the ROS topics, as a GUI would: on 'place the
    robot' it puts the (emulated) robot back on the start face, then says ok."""

    def __init__(self, ros, namespace: str, emulator):
        self.node = ros.create_node("scripted_operator", namespace=namespace)
        self.emulator = emulator
        self.prompts: list[str] = []
        self.pub = self.node.create_publisher(String, I.OPERATOR_RESPONSE_TOPIC,
                                              I.OPERATOR_QOS.to_rclpy())
        self.node.create_subscription(String, I.OPERATOR_PROMPT_TOPIC, self._on_prompt,
                                      I.OPERATOR_QOS.to_rclpy())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor()
        ex.add_node(self.node)
        while not self._stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    def _on_prompt(self, msg: String):
        self.prompts.append(msg.data)
        if msg.data.startswith("Place the robot"):
            if self.emulator.poll() is None:
                os.kill(self.emulator.pid, signal.SIGUSR2)
            time.sleep(1.0)
            self.pub.publish(String(data="ok"))

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.node.destroy_node()


def run_hw_campaign(ros, tmp_path, samples: int, *emulator_args: str, summary=None):
    emulator, path = start_emulator("--twin", "--start-face", "TO-5", *emulator_args)
    ns = "/robot"
    hw = start_hw_node(ns, path, "start_face:=TO-5")
    operator = ScriptedOperator(ros, ns, emulator)
    try:
        config = load_config("robustness", overrides={"backend": "hw", "workers": 1,
                                                      "gaits": [10], "samples": samples})
        outcomes, files = run_campaign(config, tmp_path, [ns], progress=False, summary=summary)
        return outcomes, operator.prompts
    finally:
        operator.close()
        stop_process(hw)
        if emulator.poll() is None:
            emulator.terminate()
        emulator.wait(10)


def test_a_gait_runs_through_the_serial_link_with_the_operator_in_the_loop(ros, tmp_path):
    outcomes, prompts = run_hw_campaign(ros, tmp_path, 2)
    assert [o.record.trial_id for o in outcomes] == ["g10-r000", "g10-r001"]
    assert sum(p.startswith("Place the robot on TO-5") for p in prompts) == 2
    for o in outcomes:
        assert o.record.backend == "hw" and o.record.parameters == {}
        assert o.record.outcome in ("success", "failure")
        assert o.record.final_face.startswith(("TC", "TO")) or o.record.final_face == "none"
    # the twin behind the firmware rolls like the twin: the gait's design outcome
    assert any(o.record.success for o in outcomes)
    assert (tmp_path / "results.csv").exists()


def test_a_link_drop_mid_gait_aborts_the_trial_and_keeps_what_was_logged(ros, tmp_path):
    # one full trial takes ~10 s of real time on the emulator; hang up during the second
    outcomes, _ = run_hw_campaign(ros, tmp_path, 3, "--disconnect-after", "16", "--linger", "30")
    done = {p.stem for p in trial_files(tmp_path / "trials")}
    assert "g10-r000" in done
    read_trial_record(tmp_path / "trials" / "g10-r000.mcap")
    assert len(done) < 3  # the trial the link died in is not counted ...
    assert not list((tmp_path / "trials").glob("*" + PART_SUFFIX))  # ... nor left half-written
    assert all(o.record.outcome != "aborted" for o in outcomes)
    assert not any(o.record.reason.startswith("start face not held") for o in outcomes), \
        [o.record.reason for o in outcomes]


def test_a_robot_that_cannot_home_its_actuators_is_a_fault_not_an_infeasible_sample(ros, tmp_path):
    """Issue 21, item 3: a firmware deaf to SET_TARGETS cannot home the actuators at the
    reset; that was recorded as 'infeasible' (a property of the sample, never run
    again). It is a fault of the run: aborted, not logged, resumable."""
    why = one_robot_fault(ros, tmp_path, "--deaf-to", "SET_TARGETS")
    assert why.startswith("robot fault: reset failed: cannot home the actuators"), why


def one_robot_fault(ros, tmp_path, *emulator_args: str) -> str:
    """A one-trial hardware campaign whose trial is aborted as a robot fault (not logged
    as a result, not infeasible, missing so that it runs again): the reason."""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 1, *emulator_args, summary=summary)
    s = summary[0]
    assert outcomes == [] and s.infeasible == 0 and s.missing == ["g10-r000"]
    assert [tid for tid, _ in s.aborted] == ["g10-r000"]
    assert s.faults() == {"robot fault": 1}
    assert trial_files(tmp_path / "trials") == []
    return s.aborted[0][1]


def test_a_watchdog_stop_mid_gait_taints_the_trial_and_it_is_not_counted(ros, tmp_path):
    """A link that stalls for 500 ms mid-gait (here: a firmware deaf to heartbeats, so
    its watchdog fires 500 ms after the gait's command) holds the actuators where they
    are; the roll that follows is not the gait's. It was counted as the gait's outcome;
    now the trial is aborted as tainted, its log kept in ``trials/tainted/``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from tensegrity_msgs_py import conversions as C

    why = one_robot_fault(ros, tmp_path, "--deaf-to", "HEARTBEAT")
    assert why.startswith("robot fault: 1 watchdog stop(s) of /robot during the trial"), why
    tainted = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    assert [p.name for p in tainted] == ["g10-r000.mcap"]
    record, _ = read_trial_metadata(tainted[0])
    assert record.outcome == "aborted" and record.reason == why
    # the log holds the evidence: the robot's count rose by one during the trial
    counts = [C.robot_state_from_msg(deserialize_message(d, DiagnosticArray)).watchdog_stops
              for topic, _, d, *_ in iter_messages(tainted[0])
              if topic.endswith(I.ROBOT_STATE_TOPIC)]
    assert counts and counts[-1] == counts[0] + 1
