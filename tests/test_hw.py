"""Hardware node <-> firmware emulator over a real pty, and the firmware model itself."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import serial
from sensor_msgs.msg import JointState

from hwtools import frames, start_emulator, start_hw_node
from simclient import SimClient, stop_process
from tensegrity_hw import protocol
from tensegrity_hw.firmware import Firmware
from tensegrity_hw.imu import face_from_accel
from tensegrity_msgs_py.robot import robot_description

pytestmark = pytest.mark.ros


# ---- firmware model (no I/O) ------------------------------------------------------------------
def test_firmware_slews_at_the_commanded_speed_and_acks():
    fw = Firmware()
    out = fw.receive(protocol.encode(protocol.SetTargets({0: (0.256, 0.014)}), 1))
    assert frames(out) == [protocol.Ack(1, protocol.MsgType.SET_TARGETS)]
    for _ in range(100):
        fw.receive(protocol.encode(protocol.Heartbeat(), 2))
        fw.tick(0.01)
    assert fw.lengths[0] == pytest.approx(0.2 + 0.014 * 1.0, abs=1e-9)


def test_firmware_nacks_out_of_range_targets_and_moves_nothing():
    fw = Firmware()
    body = protocol.HEADER.pack(protocol.VERSION, protocol.MsgType.SET_TARGETS, 5, 5) + bytes([1]) + \
        (3000).to_bytes(2, "little") + (140).to_bytes(2, "little")  # 300 mm
    frame = protocol.SYNC + body + protocol.crc16_ccitt_false(body).to_bytes(2, "little")
    assert frames(fw.receive(frame)) == [protocol.Nack(5, protocol.MsgType.SET_TARGETS, protocol.NackCode.OUT_OF_RANGE)]
    fw.tick(1.0)
    assert fw.lengths == [0.2] * 6


def test_firmware_applies_a_retried_command_once():
    fw = Firmware()
    f = protocol.encode(protocol.SetTargets({1: (0.21, 0.014)}), 7)
    assert frames(fw.receive(f)) == frames(fw.receive(f)) == [protocol.Ack(7, protocol.MsgType.SET_TARGETS)]
    assert fw.commands == 1


def test_firmware_watchdog_stops_the_actuators_after_500_ms_of_silence():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.SetTargets({0: (0.256, 0.014)}), 1))
    for _ in range(60):
        fw.tick(0.01)  # the host says nothing
    stopped_at = fw.lengths[0]
    assert fw.faults & protocol.Fault.WATCHDOG
    assert stopped_at == pytest.approx(0.2 + 0.014 * 0.5, abs=2e-4)
    fw.tick(1.0)
    assert fw.lengths[0] == stopped_at


def test_imu_face_is_the_face_whose_normal_points_down():
    d = robot_description()
    for f in d.faces:
        accel = -9.80665 * np.array(f.normal)  # resting on f: +1 g opposite to gravity
        assert face_from_accel(accel) == f.name
    assert face_from_accel((0.0, 0.0, 0.0)) == "none"


def _tilted(normal, degrees: float) -> np.ndarray:
    """A resting reading whose gravity is ``degrees`` off the outward ``normal``."""
    n = np.asarray(normal, dtype=float)
    side = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    t = np.radians(degrees)
    return -9.80665 * (np.cos(t) * n + np.sin(t) * side)


def test_imu_face_is_named_up_to_half_the_angle_between_two_faces_normals():
    """Adjacent faces' normals are 39.2 deg apart at the least: a reading up to 19.6 deg off
    a face's normal is that face (a robot on an open face at a slope reads ~17 deg off),
    beyond it none."""
    to5 = next(f for f in robot_description().faces if f.name == "TO-5")
    assert face_from_accel(_tilted(to5.normal, 16.6)) == "TO-5"
    assert face_from_accel(_tilted(to5.normal, 19.0)) == "TO-5"
    assert face_from_accel(_tilted(to5.normal, 20.5)) == "none"


@pytest.mark.slow
def test_the_imu_names_the_open_face_a_deformed_robot_stands_on_at_a_slope():
    """The sim-to-sim robot 2 (MuJoCo twin, k 124 N/m, F0 7.46 N, m 56 g) stands on TO-5 at a
    6.4 deg slope; its accelerometer reads 16.6 deg off TO-5's reference normal. The 15 deg
    bound called that no face, and hw_node every such placement infeasible."""
    from tensegrity_hw.firmware import TwinPlant
    from tensegrity_sim.config import RESET_SETTLE_TIMEOUT, SimConfig
    from tensegrity_sim.twin import make_twin

    physics = make_twin(SimConfig(start_face="TO-5", slope=0.111, tendon_stiffness=124.225,
                                  initial_prestress=7.458, equivalent_node_mass=0.056,
                                  physics="mujoco"))
    try:
        physics.settle(RESET_SETTLE_TIMEOUT)
        assert physics.observe().face == "TO-5"
        assert face_from_accel(TwinPlant(physics).accel()) == "TO-5"
    finally:
        physics.close()


# ---- over a real pty ------------------------------------------------------------------------
def test_emulator_watchdog_over_a_pty_when_the_host_goes_silent():
    proc, path = start_emulator()
    try:
        port = serial.serial_for_url(path, timeout=0.05)
        port.write(protocol.encode(protocol.SetTargets({2: (0.250, 0.014)}), 1))
        d = protocol.Decoder()
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:  # heartbeats for 0.3 s
            port.write(protocol.encode(protocol.Heartbeat(), 2))
            list(d.feed(port.read(4096)))
            time.sleep(0.05)
        time.sleep(1.2)  # silence: the watchdog fires after 0.5 s
        port.reset_input_buffer()
        time.sleep(0.1)
        states = [f.message for f in d.feed(port.read(4096)) if isinstance(f.message, protocol.State)]
        assert states, "no STATE from the emulator"
        s = states[-1]
        assert s.faults & protocol.Fault.WATCHDOG and s.moving == 0
        # it moved for about the 0.3 s of heartbeats plus the 0.5 s watchdog, then stopped
        assert 0.2 + 0.014 * 0.5 < s.lengths[2] < 0.2 + 0.014 * 1.0
        port.close()
    finally:
        proc.terminate()
        proc.wait(5)


def test_commands_move_the_actuators_and_state_streams(hw):
    client, _, _ = hw
    client.states.clear()
    client.command({"A5": 0.214})
    assert client.spin(lambda: client.states and client.states[-1].lengths[4] > 0.2139, 10)
    t = np.array([s.stamp_ns for s in client.states]) * 1e-9
    assert len(t) > 20 and np.median(np.diff(t)) < 0.05  # >= 20 Hz
    L = np.array([s.lengths[4] for s in client.states])
    moving = (L > 0.2015) & (L < 0.2125)
    rate = np.polyfit(t[moving], L[moving], 1)[0]
    assert rate == pytest.approx(0.014, rel=0.1)
    assert client.latest_robot().face == "TC-1" or client.latest_robot().face != "unknown"


def test_an_out_of_limit_command_never_reaches_the_wire(hw):
    client, _, _ = hw
    client.diagnostics.clear()
    client.states.clear()
    msg = JointState()
    msg.name, msg.position = ["A2"], [0.300]
    client.publish_raw(msg)
    assert client.spin(lambda: any("rejected actuator command" in d.message
                                   for d in client.diagnostics), 10)
    client.spin_for(0.5)
    assert max(s.lengths[1] for s in client.states) < 0.2001


@pytest.mark.parametrize("hw", [("--corrupt", "0.2", "--garbage", "0.2", "--seed", "4")],
                         indirect=True)
def test_corrupted_and_garbage_bytes_are_survived(hw):
    client, _, _ = hw
    client.states.clear()
    client.command({"A1": 0.207})
    assert client.spin(lambda: client.states and client.states[-1].lengths[0] > 0.2069, 20)

    def crc_errors() -> int:
        links = [d for d in client.diagnostics if d.name.endswith(": link")]
        return max((int({kv.key: kv.value for kv in d.values}["crc_errors"]) for d in links),
                   default=0)

    assert client.spin(lambda: crc_errors() > 0, 10)  # the damage was real, and survived


def test_link_loss_is_reported_as_error_and_the_actuators_were_stopped(ros):
    proc, path = start_emulator("--imu", "--disconnect-after", "6.0", "--linger", "8")
    ns = "/hwdrop"
    node = start_hw_node(ns, path)
    client = SimClient(ros, ns, name="drop_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 5, 30)
        k = len(client.diagnostics)  # the link is up now: an ERROR from here on is the drop
        assert client.spin(lambda: any(d.name.endswith(": link") and d.level == b"\x02"
                                       and "waiting for HELLO" not in d.message
                                       for d in client.diagnostics[k:]), 15)
        n = len(client.states)
        client.spin_for(0.5)
        assert len(client.states) == n  # no state is invented while the link is down
    finally:
        client.close()
        stop_process(node)
        proc.terminate()
        proc.wait(5)


def test_the_hw_node_reconnects_after_the_link_comes_back(ros):
    proc, path = start_emulator("--imu", "--tcp", "0", "--disconnect-after", "4.0",
                                "--reconnectable")
    ns = "/hwreconnect"
    node = start_hw_node(ns, path)
    client = SimClient(ros, ns, name="reconnect_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 5, 30)

        def link_levels():
            return [d.level for d in client.diagnostics if d.name.endswith(": link")]

        assert client.spin(lambda: b"\x02" in link_levels(), 20)  # ERROR: link down
        # where the ERROR came (not the count now: under load the link may be up again,
        # and its OK already received, by the time this line runs)
        down_at = next(i for i, d in enumerate(client.diagnostics)
                       if d.name.endswith(": link") and d.level == b"\x02")
        n = len(client.states)
        assert client.spin(lambda: len(client.states) > n + 20, 30), stop_process(node)  # flows again
        assert b"\x00" in [d.level for d in client.diagnostics[down_at:]
                           if d.name.endswith(": link")]
        client.states.clear()
        client.command({"A3": 0.205})  # and commands work on the new connection
        assert client.spin(lambda: client.states and client.states[-1].lengths[2] > 0.2049, 15)
    finally:
        client.close()
        stop_process(node)
        proc.terminate()
        proc.wait(5)


def test_a_command_is_not_overtaken_by_the_retry_of_the_stop_sent_at_link_up(ros):
    """hw_node sends STOP when the link comes up. When its first try is lost on the line
    (ack_timeout 1 s here, so its retry comes 1 s later), a command sent meanwhile went out
    first and the retry stopped it mid-way (seen under load in the QEMU test: A5 held at
    200.1 mm, no fault). A command now waits for that STOP."""
    proc, path = start_emulator("--lose-first", "STOP")
    ns = "/hwstoprace"
    node = start_hw_node(ns, path, "ack_timeout:=1.0")
    client = SimClient(ros, ns, name="stoprace_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 2, 30), stop_process(node)
        client.command({"A3": 0.22})
        assert client.spin(lambda: client.states[-1].lengths[2] > 0.2199, 10), \
            f"A3 held at {client.states[-1].lengths[2] * 1e3:.1f} mm"
        client.spin_for(1.2)  # later than any retry of that STOP
        assert client.states[-1].lengths[2] > 0.2199
    finally:
        client.close()
        stop_process(node)
        proc.terminate()
        proc.wait(5)


def test_the_firmware_watchdog_stops_the_robot_when_the_hw_node_freezes(ros):
    proc, path = start_emulator("--imu")
    ns = "/hwfreeze"
    node = start_hw_node(ns, path)
    client = SimClient(ros, ns, name="freeze_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 5, 30)
        client.command({"A6": 0.256})
        assert client.spin(lambda: client.states[-1].lengths[5] > 0.203, 10)
        os.kill(node.pid, signal.SIGSTOP)  # the host goes silent mid-motion
        time.sleep(1.5)
        os.kill(node.pid, signal.SIGCONT)
        client.spin_for(1.5)  # the states queued in the pty while the node was frozen
        client.states.clear()
        assert client.spin(lambda: len(client.states) > 10, 10)
        lengths = [s.lengths[5] for s in client.states[-10:]]
        assert max(lengths) - min(lengths) < 1e-4  # stopped, and it stays stopped
        assert lengths[-1] < 0.2 + 0.014 * 2.5  # well short of the 4 s it needed
        # hw_node counts the stop in its robot state, and its diagnostics say the robot
        # holds, though the heartbeats run again, until the next command
        assert client.robot[-1].watchdog_stops == 1
        robot = lambda: [d for d in client.diagnostics if d.name.endswith(": robot")]  # noqa: E731
        k = len(robot())
        assert client.spin(lambda: len(robot()) > k, 5)
        d = robot()[-1]
        assert d.level == b"\x01" and "held by the firmware watchdog" in d.message
        assert {kv.key: kv.value for kv in d.values}["watchdog_stops"] == "1"
        client.command({"A6": lengths[-1] + 0.002})  # the next command ends the hold
        assert client.spin(lambda: client.states[-1].lengths[5] > lengths[-1] + 0.0019, 10)
        assert client.robot[-1].watchdog_stops == 1
    finally:
        os.kill(node.pid, signal.SIGCONT)
        client.close()
        stop_process(node)
        proc.terminate()
        proc.wait(5)


def _reset_while_the_robot_is_off(ros, ns: str, off_for: float, *params: str):
    """hw_node's ~/reset called while its robot is switched off (the emulator killed),
    the robot switched on again ``off_for`` s later on the same port (never, if None),
    the operator answering: (the reset's answer, the placement prompts)."""
    import threading

    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from tensegrity_msgs_py import interfaces as I

    proc, path = start_emulator("--tcp", "0", "--reconnectable")
    node = start_hw_node(ns, path, *params)
    client = SimClient(ros, ns, name="reboot_client", node_name="hw_node")
    prompts: list[str] = []
    pub = client.node.create_publisher(String, I.OPERATOR_RESPONSE_TOPIC, I.OPERATOR_QOS.to_rclpy())

    def answer(m: String) -> None:  # "ok" to a placement, the face it stands on to a question
        placement = m.data.startswith(I.PLACE_PROMPT.split("{", 1)[0])
        prompts.extend([m.data] if placement else [])
        pub.publish(String(data="ok" if placement else "TC-6"))

    client.node.create_subscription(String, I.OPERATOR_PROMPT_TOPIC, answer,
                                    I.OPERATOR_QOS.to_rclpy())
    again: list = []
    switch_on = None
    try:
        assert client.wait_active(30), stop_process(node)
        proc.kill()
        proc.wait(5)
        if off_for is not None:
            tcp = path.rsplit(":", 1)[1]
            switch_on = threading.Timer(off_for, lambda: again.append(
                start_emulator("--tcp", tcp, "--reconnectable")[0]))
            switch_on.start()
        fut = client.reset_client.call_async(Trigger.Request())
        assert client.spin(fut.done, 60), f"reset did not answer: {stop_process(node)}"
        return fut.result(), prompts
    finally:
        if switch_on is not None:  # not left to switch a robot on after the test
            switch_on.cancel()
            switch_on.join(30)
        client.close()
        stop_process(node)
        for p in [proc, *again]:
            if p.poll() is None:
                p.terminate()
                p.wait(5)


def test_a_reset_while_the_robot_reboots_waits_for_its_link_and_places_it(ros):
    """A robot power-cycled between trials is back within seconds: the next trial's reset
    waits for its link (link_wait) rather than aborting that trial too (a CI run's power
    cycle whose emulator took longer than one trial's abort to come back aborted both)."""
    res, prompts = _reset_while_the_robot_is_off(ros, "/hwreboot", 3.0)
    assert res.success and res.message.startswith("placed on TC-6"), res.message
    assert len(prompts) == 1


def test_a_link_down_longer_than_link_wait_answers_link_down_without_a_prompt(ros):
    res, prompts = _reset_while_the_robot_is_off(ros, "/hwnoreboot", None, "link_wait:=1.0")
    assert not res.success and res.message.startswith("link down: "), res.message
    assert prompts == []


def _reset_answered(ros, ns: str, emulator_args: tuple[str, ...], *params: str, before=None):
    """hw_node's ~/reset on the emulator started with ``emulator_args``, the operator
    answering ``ok`` (``before(client)`` called first, once the node is active): the
    reset's answer."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from tensegrity_msgs_py import interfaces as I

    proc, path = start_emulator(*emulator_args)
    node = start_hw_node(ns, path, *params)
    client = SimClient(ros, ns, name="settle_client", node_name="hw_node")
    pub = client.node.create_publisher(String, I.OPERATOR_RESPONSE_TOPIC, I.OPERATOR_QOS.to_rclpy())
    client.node.create_subscription(String, I.OPERATOR_PROMPT_TOPIC,
                                    lambda m: pub.publish(String(data="ok")),
                                    I.OPERATOR_QOS.to_rclpy())
    try:
        assert client.wait_active(30), stop_process(node)
        if before is not None:
            before(client)
        fut = client.reset_client.call_async(Trigger.Request())
        assert client.spin(fut.done, 120), f"reset did not answer: {stop_process(node)}"
        return fut.result()
    finally:
        client.close()
        stop_process(node)
        proc.terminate()
        proc.wait(5)


@pytest.mark.slow
@pytest.mark.parametrize("wobble, answer", [
    (False, "placed on TC-6; settled=True; face=TC-6"),
    (True, "placed on TC-6; settled=False; face=TC-6"),
])
def test_a_reset_reads_the_face_once_the_robot_rests_and_says_when_it_does_not(ros, wobble,
                                                                                 answer):
    """The twin's reset names the face after the robot settles; hw_node's waits for its
    rule of settled (no actuator moving, a still 1 g reading) as long, ``settle_timeout``
    (1 s here): a robot that keeps rocking on its start face is not called standing there."""
    args = ("--twin", "--start-face", "TC-6", *(("--wobble",) if wobble else ()))
    res = _reset_answered(ros, f"/hwsettle{int(wobble)}", args, "start_face:=TC-6",
                          "settle_timeout:=1.0")
    assert (res.success, res.message) == (not wobble, answer)


def test_a_reset_whose_homing_stalls_fails_as_the_runs_fault_not_a_placement(ros):
    """A firmware deaf to heartbeats stops its actuators 500 ms after each command (its
    watchdog): A1 driven out >= 15 mm (commands 0.4 s apart), the reset's homing
    command brings it back only ~7 mm before the stop. The robot is quiet and placed, but
    a trial from there would not start from home: the reset fails, naming the actuator,
    and not as a placement (``placed on``: a sample that cannot stand)."""
    from tensegrity_msgs_py.parameters import ACTUATOR_MAX_LENGTH

    def drive_out(client) -> None:
        # commands until A1 is measured 15 mm out, not a count of them: under load a
        # command may come after the previous one's watchdog stop, and three commands
        # then drive A1 out less than the homing command brings back
        for _ in range(20):
            client.command({"A1": ACTUATOR_MAX_LENGTH})
            if client.spin(lambda: client.states[-1].lengths[0] > 0.215, 0.4):
                break
        assert client.states[-1].lengths[0] > 0.215, client.states[-1].lengths[0]
        client.spin_for(1.0)  # the watchdog stop

    res = _reset_answered(ros, "/hwstall", ("--deaf-to", "HEARTBEAT"), "start_face:=TC-6",
                          "settle_timeout:=2.0", before=drive_out)
    assert not res.success
    assert res.message.startswith("actuators not home after the placement: A1 at 2"), res.message
    assert res.message.endswith("mm (rest 200.0 mm)") and "A2" not in res.message, res.message
