"""A campaign on the hardware backend: eval -> hw node -> serial pty -> twin-backed
firmware emulator, with the operator scripted through the ROS prompt topic."""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

from std_msgs.msg import String

from hwtools import start_emulator, start_hw_node
from simclient import stop_process
from tensegrity_eval.campaigns.campaign import ROBOT_FIRMWARE_KEY, TAINTED_DIR
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.runtime.graph import run_campaign
from tensegrity_eval.logs.mcaplog import (PART_SUFFIX, iter_messages, read_trial_metadata,
                                          read_trial_record, trial_files)
from tensegrity_msgs_py import interfaces as I
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


#: How long after the operator's "ok" a scripted fault strikes [s]: the gait's actuation
#: (the reset has returned and the gait command is out; a trial takes ~10 s).
FAULT_DELAY = 2.0
#: The emulator arguments every rig starts with: the twin behind the firmware.
TWIN_ARGS = ("--twin", "--start-face", "TO-5")


@dataclass
class Rig:
    """The robot side of a hardware campaign: the emulator (replaced by a power cycle)
    and the hw node on its port."""

    emulator: subprocess.Popen
    port: str
    namespace: str = "/robot"
    hw: subprocess.Popen | None = None
    #: held while the robot is off (an emulator restart): the operator places it after
    restarting: threading.Lock = field(default_factory=threading.Lock)

    def restart_emulator(self, *args: str, off_for: float = 0.0) -> None:
        """Kill the emulator and start another on the same TCP port with ``args``,
        ``off_for`` s later."""
        with self.restarting:
            self.emulator.kill()
            self.emulator.wait(10)
            time.sleep(off_for)
            tcp = self.port.rsplit(":", 1)[1]
            self.emulator, path = start_emulator(*args, "--tcp", tcp, "--reconnectable")
            assert path == self.port


class ScriptedOperator:
    """Answers the robot's prompts on the ROS topics, as a GUI would: on 'place the
    robot' it puts the (emulated) robot back on the start face, then says ok; after the
    k-th placement, ``faults[k](rig)`` strikes FAULT_DELAY s later (mid-gait)."""

    def __init__(self, ros, rig: Rig, faults: Mapping[int, Callable[[Rig], None]] | None = None,
                 answer: Callable[[str], None] | None = None):
        self.node = ros.create_node("scripted_operator", namespace=rig.namespace)
        #: how the answer is given (default: on the response topic, as a GUI would)
        self.answer = answer
        self.rig = rig
        self.faults = dict(faults or {})
        self.prompts: list[str] = []
        self.placements = 0
        self.struck: list[threading.Thread] = []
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
            with self.rig.restarting:  # a robot being switched on is placed once it is on
                emulator = self.rig.emulator
            if emulator.poll() is None:
                os.kill(emulator.pid, signal.SIGUSR2)
            time.sleep(1.0)
            if self.answer is not None:
                self.answer("ok")
            else:
                self.pub.publish(String(data="ok"))
            self.placements += 1
            fault = self.faults.pop(self.placements, None)
            if fault is not None:
                t = threading.Timer(FAULT_DELAY, fault, args=(self.rig,))
                t.start()
                self.struck.append(t)

    def close(self):
        for t in self.struck:
            t.join(30)
        self._stop.set()
        self._thread.join(2)
        self.node.destroy_node()


def run_hw_campaign(ros, tmp_path, samples: int, *emulator_args: str, summary=None,
                    faults: Mapping[int, Callable[[Rig], None]] | None = None):
    emulator, path = start_emulator(*TWIN_ARGS, *emulator_args)
    rig = Rig(emulator, path)
    rig.hw = start_hw_node(rig.namespace, path, "start_face:=TO-5")
    operator = ScriptedOperator(ros, rig, faults)
    try:
        config = load_config("robustness", overrides={"backend": "hw", "workers": 1,
                                                      "gaits": [10], "samples": samples})
        outcomes, files = run_campaign(config, tmp_path, [rig.namespace], progress=False,
                                       summary=summary)
        return outcomes, operator.prompts
    finally:
        operator.close()
        stop_process(rig.hw)
        if rig.emulator.poll() is None:
            rig.emulator.terminate()
        rig.emulator.wait(10)


def test_a_gait_runs_through_the_serial_link_with_the_operator_in_the_loop(ros, tmp_path):
    outcomes, prompts = run_hw_campaign(ros, tmp_path, 2)
    assert [o.record.trial_id for o in outcomes] == ["g10-r000", "g10-r001"]
    assert sum(p.startswith("Place the robot on TO-5") for p in prompts) == 2
    for o in outcomes:
        assert o.record.backend == "hw" and o.record.parameters == {}
        # which robot ran it: the identity its firmware announced
        assert o.extra[ROBOT_FIRMWARE_KEY].startswith("firmware 1.1."), o.extra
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
    assert [tid for tid, _ in s.aborted] == ["g10-r000"], s.text()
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
    # the log holds the evidence: the robot's count rose by one once the gait began (the
    # log starts before the reset, whose placement the deaf firmware also stopped in:
    # that stop is before the robot was placed, not the trial's)
    messages = list(iter_messages(tainted[0]))
    gait_from = min(t for topic, _, _, t, _ in messages
                    if topic.endswith(I.ACTUATOR_COMMAND_TOPIC))
    counts = [C.robot_state_from_msg(deserialize_message(d, DiagnosticArray)).watchdog_stops
              for topic, _, d, t, _ in messages
              if topic.endswith(I.ROBOT_STATE_TOPIC) and t < gait_from]
    after = [C.robot_state_from_msg(deserialize_message(d, DiagnosticArray)).watchdog_stops
             for topic, _, d, t, _ in messages
             if topic.endswith(I.ROBOT_STATE_TOPIC) and t >= gait_from]
    assert counts and after and after[-1] == counts[-1] + 1, (counts, after)


# ---- issue 34: every counted hardware trial ran as planned ------------------------------
def drop_link(rig: Rig) -> None:
    """The link drops for a moment (the emulator hangs up and takes the next connection:
    hw_node is back within ~0.2 s, and its STOP at link-up stops the gait)."""
    os.kill(rig.emulator.pid, signal.SIGUSR1)


def power_cycle(rig: Rig) -> None:
    """The robot is switched off and on again within the campaign's stale limit (3 s):
    its firmware restarts (the clock from 0) and the link drops for a moment (hw_node is
    back within ~0.2 s). Signals to the running emulator, not a new process: a new one
    builds its twin for seconds, longer than the limit on a loaded machine (that reboot is
    :func:`long_power_cycle`'s)."""
    os.kill(rig.emulator.pid, signal.SIGUSR1)  # hang up, and take the next connection
    os.kill(rig.emulator.pid, signal.SIGHUP)  # the firmware from 0 before it: one event each


#: How long :func:`long_power_cycle` keeps the robot off [s]: beyond the 3 s a hardware
#: backend waits for a state before the link counts as lost, and the 5 s the end of the
#: trial then waits for the robot's last states (``RosBackend.end_log``).
OFF_FOR = 10.0


def long_power_cycle(rig: Rig) -> None:
    """The robot is switched off for OFF_FOR s and on again: a new firmware on the same
    port, its clock from 0, the twin behind it placed anew."""
    rig.restart_emulator(*TWIN_ARGS, off_for=OFF_FOR)


def restart_firmware(rig: Rig) -> None:
    """The board browns out and restarts while its serial bridge stays up: the firmware's
    clock from 0, the link never drops."""
    os.kill(rig.emulator.pid, signal.SIGHUP)


def other_robot(rig: Rig) -> None:
    """Another robot answers on the port: a firmware with other capabilities (no IMU)."""
    rig.restart_emulator()


def deactivate_for_2_s(rig: Rig) -> None:
    """``ros2 lifecycle set /robot/hw_node deactivate``, and activate 2 s later."""
    change_state(rig, ("deactivate", 2.0), ("activate", 2.0))


def deactivate_after_the_return_command(rig: Rig) -> None:
    """Deactivate hw_node 0.5 s after the trial's last command is out (``return``: every
    actuator home) and activate it again 12 s later, once the trial is over: no command
    of the trial is refused, and the activation comes after its end."""
    import rclpy

    from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
    from tensegrity_msgs_py.robot import ACTUATOR_NAMES
    from tensegrity_msgs_py.ros import create_subscription

    node = rclpy.create_node("late_lifecycle_operator", namespace=rig.namespace)
    home = threading.Event()

    def on_command(msg) -> None:
        if (sorted(msg.name) == sorted(ACTUATOR_NAMES)
                and all(abs(p - ACTUATOR_REST_LENGTH) < 1e-9 for p in msg.position)):
            home.set()

    create_subscription(node, I.ACTUATOR_COMMAND_TOPIC, on_command)
    try:
        deadline = time.monotonic() + 60
        while not home.is_set() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert home.is_set(), "the trial's return command never came"
    finally:
        node.destroy_node()
    time.sleep(0.5)
    change_state(rig, ("deactivate", 12.0), ("activate", 0.0))


def change_state(rig: Rig, *steps: tuple[str, float]) -> None:
    """``ros2 lifecycle set <ns>/hw_node <transition>`` for each (transition, then wait
    [s]) of ``steps``."""
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    ids = {"deactivate": Transition.TRANSITION_DEACTIVATE,
           "activate": Transition.TRANSITION_ACTIVATE}
    node = rclpy.create_node("lifecycle_operator")
    try:
        cli = node.create_client(ChangeState, f"{rig.namespace}/hw_node/change_state")
        assert cli.wait_for_service(timeout_sec=30)
        for transition, then in steps:
            fut = cli.call_async(ChangeState.Request(transition=Transition(id=ids[transition])))
            rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
            assert fut.done() and fut.result().success, transition
            time.sleep(then)
    finally:
        node.destroy_node()


def interrupted_then_resumed(ros, tmp_path, fault, *emulator_args: str) -> str:
    """Two repeats of gait 10 with ``fault`` striking mid-gait in the first: that trial
    is aborted (never counted, its log kept in trials/tainted/ with the reason), the
    second counted; the resume on a clean link runs the first again, and the counted
    results are those of a clean run (the gait's design outcome, 2 of 2). The reason."""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, *emulator_args, summary=summary,
                                  faults={1: fault})
    s = summary[0]
    assert [o.record.trial_id for o in outcomes] == ["g10-r001"], s.text()
    assert s.missing == ["g10-r000"] and not s.complete, s.text()
    assert [tid for tid, _ in s.aborted] == ["g10-r000"], s.text()
    why = s.aborted[0][1]
    tainted = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    assert [p.name for p in tainted] == ["g10-r000.mcap"]
    record, _ = read_trial_metadata(tainted[0])
    assert record.outcome == "aborted" and record.reason == why
    again: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, *emulator_args, summary=again)
    assert again[0].complete, again[0].text()
    assert [(o.record.trial_id, o.record.outcome) for o in outcomes] == \
        [("g10-r000", "success"), ("g10-r001", "success")]
    return why


def robot_events(why: str) -> dict[str, int]:
    """The events a robot fault's reason names, by what happened: "robot fault: 1 a, 2 b
    of /robot during the trial (...)" -> {"a": 1, "b": 2}."""
    assert why.startswith("robot fault: ") and " of /robot during the trial" in why, why
    head = why[len("robot fault: "):why.index(" of /robot during the trial")]
    return {what: int(n) for n, what in (item.split(" ", 1) for item in head.split(", "))}


#: A link held down (a drop, a power cycle) can also let the firmware's 500 ms host
#: watchdog fire before hw_node's reconnect when the machine is loaded: that stop is as
#: real as the drop, and named beside it.
WATCHDOG = I.INTERRUPTIONS["watchdog_stops"][0]


def test_a_short_link_drop_mid_trial_aborts_it_and_the_resume_counts_a_clean_runs_results(
        ros, tmp_path):
    """hw_node reconnects in ~0.2 s and its STOP at link-up stops the gait: the trial was
    saved as the gait's failure. The robot's link-session count rose during it."""
    why = interrupted_then_resumed(ros, tmp_path, drop_link, "--tcp", "0", "--reconnectable")
    events = robot_events(why)
    assert events.pop(I.INTERRUPTIONS["link_sessions"][0]) == 1, why
    assert set(events) <= {WATCHDOG}, why


def test_a_power_cycle_of_the_robot_mid_trial_aborts_it_and_the_resume_counts_it(ros, tmp_path):
    """The firmware restarts (its clock from 0) behind a reconnect: counted as a failure
    before; now the link session (and the firmware restart hw_node sees) taint it."""
    why = interrupted_then_resumed(ros, tmp_path, power_cycle, "--tcp", "0", "--reconnectable")
    events = robot_events(why)
    assert events.pop(I.INTERRUPTIONS["link_sessions"][0]) == 1, why
    assert events.pop(I.INTERRUPTIONS["firmware_restarts"][0]) == 1, why
    assert set(events) <= {WATCHDOG}, why


def test_a_reboot_that_outlasts_the_stale_limit_loses_that_trial_only(ros, tmp_path):
    """Off for 10 s mid-gait: the trial is aborted as a lost link (its log dropped, as
    every unfinished trial's) and the next one, whose reset waited for the robot to come
    back and placed it, is counted -- the reboot (a link session, a firmware restart)
    happened before its placement, not during it. (It tainted the next trial too while
    a trial's interruption base was taken before its reset.)"""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, "--tcp", "0", "--reconnectable",
                                  summary=summary, faults={1: long_power_cycle})
    s = summary[0]
    assert [o.record.trial_id for o in outcomes] == ["g10-r001"], s.text()
    assert s.missing == ["g10-r000"] and not s.complete, s.text()
    assert [tid for tid, _ in s.aborted] == ["g10-r000"], s.text()
    assert s.aborted[0][1].startswith("link lost: no state from /robot for 3 s"), s.text()
    assert not list((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    again: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, summary=again)
    assert again[0].complete, again[0].text()
    assert [(o.record.trial_id, o.record.outcome) for o in outcomes] == \
        [("g10-r000", "success"), ("g10-r001", "success")]


def test_a_firmware_restart_with_the_link_up_aborts_the_trial_and_the_resume_counts_it(
        ros, tmp_path):
    """No link drop, no reconnect: only the firmware's clock running backwards says the
    robot restarted (its targets and any command in flight gone)."""
    why = interrupted_then_resumed(ros, tmp_path, restart_firmware)
    assert why.startswith("robot fault: 1 firmware restart(s) of /robot"), why


def test_a_lifecycle_deactivation_mid_trial_aborts_it_and_it_runs_again_once_active(
        ros, tmp_path):
    """Deactivated for 2 s mid-gait: the trial was logged 'rejected' (never counted, never
    run again) and the resume exited complete with 2 of the 3 repeats asked for. Now the
    trial is aborted (tainted), the campaign waits for the robot to be active again (a
    deactivation is its operator's pause) and runs it again: every repeat is counted."""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, summary=summary,
                                  faults={1: deactivate_for_2_s})
    s = summary[0]
    assert s.complete, s.text()
    assert [(o.record.trial_id, o.record.outcome) for o in outcomes] == \
        [("g10-r000", "success"), ("g10-r001", "success")]
    assert [tid for tid, _ in s.aborted] == ["g10-r000"], s.text()
    why = s.aborted[0][1]
    # the deactivation is seen the moment it happens (the node still publishes its state)
    assert why.startswith("robot fault: 1 lifecycle deactivation(s) of /robot"), why
    tainted = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    assert [p.name for p in tainted] == ["g10-r000.mcap"]


def test_a_deactivation_after_the_trials_last_command_aborts_it_though_no_command_is_refused(
        ros, tmp_path):
    """Deactivated during the return phase and active again only after the trial: its
    STOP froze the actuators, the trial looked stopped and settled, nothing was refused
    and ``activations`` rose only after it -- it was counted. The deactivation itself is
    now counted (``deactivations``): the trial is aborted, and runs again once active."""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, summary=summary,
                                  faults={1: deactivate_after_the_return_command})
    s = summary[0]
    assert s.complete, s.text()
    assert [tid for tid, _ in s.aborted] == ["g10-r000"], s.text()
    why = s.aborted[0][1]
    assert why.startswith("robot fault: 1 lifecycle deactivation(s) of /robot"), why
    assert [(o.record.trial_id, o.record.outcome) for o in outcomes] == \
        [("g10-r000", "success"), ("g10-r001", "success")]
    tainted = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    assert [p.name for p in tainted] == ["g10-r000.mcap"]


def test_another_robot_on_the_port_after_a_reconnect_is_refused_and_the_campaign_stops(
        ros, tmp_path):
    """A recycled port answered by another firmware (other capabilities): hw_node took it
    and the campaign counted trials across it. Now hw_node refuses it (link down) and the
    campaign stops on that robot: no trial counted from the other robot, the rest
    missing, one line saying why."""
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 3, "--tcp", "0", "--reconnectable",
                                  summary=summary, faults={1: other_robot})
    s = summary[0]
    assert outcomes == [] and not s.complete and s.counted == 0, s.text()
    assert s.missing == ["g10-r000", "g10-r001", "g10-r002"], s.text()
    assert len(s.stopped) == 1 and I.OTHER_ROBOT in s.stopped[0], s.text()
    assert "capabilities" in s.stopped[0]
    assert "STOPPED on a robot: /robot: robot changed: firmware refused: " \
        "another robot answered" in s.text()


def test_a_resume_on_another_robot_is_refused_and_nothing_of_it_is_counted(ros, tmp_path):
    """The first trial ran on one robot; the resume meets another (its firmware streams
    STATE at 40 Hz: another identity). A fresh hw_node has no robot to compare with, so
    the campaign does: the resume stops on that robot before its first reset."""
    first: list = []
    run_hw_campaign(ros, tmp_path, 1, summary=first)
    assert first[0].complete, first[0].text()
    summary: list = []
    outcomes, _ = run_hw_campaign(ros, tmp_path, 2, "--state-rate", "40", summary=summary)
    s = summary[0]
    assert [o.record.trial_id for o in outcomes] == ["g10-r000"], s.text()  # from disk
    assert s.missing == ["g10-r001"] and not s.complete, s.text()
    assert len(s.stopped) == 1, s.text()
    assert "resume refused: the campaign's logged trials ran on firmware 1.1." in s.stopped[0]
    assert "STATE 40 Hz" in s.stopped[0], s.stopped[0]


def test_the_campaign_command_stopped_by_another_robot_exits_3_with_one_line_and_no_traceback(
        ros, tmp_path):
    """The same fault through ``tensegrity-eval campaign --backend hw``, its operator at
    the terminal (the answers typed on its stdin): exit 3, the one STOPPED line, no
    traceback, and the resume command named."""
    import sys

    emulator, path = start_emulator(*TWIN_ARGS, "--tcp", "0", "--reconnectable")
    rig = Rig(emulator, path)
    rig.hw = start_hw_node(rig.namespace, path, "start_face:=TO-5")
    cli = subprocess.Popen(
        [sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness", "--backend",
         "hw", "--namespace", rig.namespace, "--gaits", "10", "--samples", "3", "--workers",
         "1", "--no-progress", "--out", str(tmp_path)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def type_answer(text: str) -> None:
        cli.stdin.write(text + "\n")
        cli.stdin.flush()

    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(cli.stdout), daemon=True)
    reader.start()  # stdin stays open for the answers (communicate() would close it)
    operator = ScriptedOperator(ros, rig, {1: other_robot}, answer=type_answer)
    try:
        cli.wait(timeout=240)
        reader.join(10)
        out = "".join(lines)
    finally:
        if cli.poll() is None:
            cli.kill()
        operator.close()
        stop_process(rig.hw)
        if rig.emulator.poll() is None:
            rig.emulator.terminate()
        rig.emulator.wait(10)
    assert cli.returncode == 3, out
    assert "Traceback" not in out and "Fatal Python error" not in out, out
    assert out.count("STOPPED on a robot: /robot: robot changed: firmware refused: "
                     "another robot answered") == 1, out
    assert "INCOMPLETE" in out and "to resume" in out, out
