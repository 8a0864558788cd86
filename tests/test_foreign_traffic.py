"""A trial is valid only if every command that reached its robot is the campaign's own.

Reproduces the attack of issue 21, item 1: a node that starts publishing on a robot's
``actuator_command`` *during* a trial (after the graph check before the trial passed)
moved the robot, and the trial was saved as a success with another travel. Now the
trial is aborted as tainted, its log (with what arrived) is kept in ``trials/tainted/``,
and the trial runs again -- here on resume, since a user's sim node cannot be restarted.
"""
from __future__ import annotations

import threading

import pytest
from sensor_msgs.msg import JointState

from simclient import start_sim, stop_process
from tensegrity_eval.campaigns.campaign import TAINTED_DIR
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.runtime.graph import run_campaign
from tensegrity_eval.logs.mcaplog import iter_messages, read_trial_metadata, trial_files
from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NS = "/taint"


class Intruder:
    """Waits for the campaign's first command on the robot's command topic, then starts
    publishing commands of its own there (so the check before the trial saw no one)."""

    def __init__(self, ros, count: int = 5):
        from rclpy.executors import SingleThreadedExecutor

        self.node = ros.create_node("intruder", namespace=NS)
        self.count = count
        self.sent = 0
        self._pub = None
        self.node.create_subscription(JointState, I.ACTUATOR_COMMAND_TOPIC, self._on_command,
                                      I.COMMAND_QOS.to_rclpy())
        self._timer = None
        self._ex = SingleThreadedExecutor()
        self._ex.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self._ex.spin_once(timeout_sec=0.02)

    def _on_command(self, msg):
        if self._pub is None:
            self._pub = self.node.create_publisher(JointState, I.ACTUATOR_COMMAND_TOPIC,
                                                   I.COMMAND_QOS.to_rclpy())
            self._timer = self.node.create_timer(0.05, self._publish)

    def _publish(self):
        if self.sent >= self.count:
            return
        targets = {n: I.ACTUATOR_MIN_LENGTH for n in I.ACTUATOR_NAMES}
        self._pub.publish(C.command_to_msg(I.ActuatorCommand(targets)))
        self.sent += 1

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.node.destroy_node()


def _config():
    return load_config("robustness", overrides={"gaits": [1], "samples": 1, "workers": 1})


def test_commands_of_another_node_during_a_trial_taint_it_and_it_runs_again(ros, tmp_path):
    sim = start_sim(NS)
    try:
        intruder = Intruder(ros)
        summary: list = []
        try:
            outcomes, _ = run_campaign(_config(), tmp_path, [NS], progress=False,
                                       summary=summary)
        finally:
            intruder.close()
        s = summary[0]
        assert intruder.sent >= 1
        # not saved as a result: the trial is missing and the run says why
        assert outcomes == [] and s.missing == ["g01-s000"] and not s.complete
        assert [tid for tid, _ in s.aborted] == ["g01-s000"]
        why = s.aborted[0][1]
        assert why.startswith("foreign traffic: ") and "/taint/intruder" in why, why
        assert s.faults() == {"foreign traffic": 1}
        assert trial_files(tmp_path / "trials") == []
        # the tainted attempt is kept with what arrived: the intruder's commands
        tainted = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
        assert [p.name for p in tainted] == ["g01-s000.mcap"]
        record, _ = read_trial_metadata(tainted[0])
        assert record.outcome == "aborted" and record.reason == why
        lowest = [min(C.command_from_msg(_joint_state(d)).targets.values())
                  for topic, _, d, *_ in iter_messages(tainted[0])
                  if topic.endswith(I.ACTUATOR_COMMAND_TOPIC)]
        assert lowest.count(I.ACTUATOR_MIN_LENGTH) >= 1  # the intruder's all-min commands

        # resumed without the intruder: the trial runs, with the campaign's 2 commands only
        summary.clear()
        outcomes, _ = run_campaign(_config(), tmp_path, [NS], progress=False, summary=summary)
        assert summary[0].complete and [o.record.trial_id for o in outcomes] == ["g01-s000"]
        assert outcomes[0].record.counted
        commands = [t for t, *_ in iter_messages(outcomes[0].path)
                    if t.endswith(I.ACTUATOR_COMMAND_TOPIC)]
        assert len(commands) == 2
    finally:
        stop_process(sim)


def _joint_state(data: bytes) -> JointState:
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, JointState)
