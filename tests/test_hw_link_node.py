"""The nodes' command lines and the hardware node's command handling over a real pty to
the firmware emulator (issue 11, items 7, 11 and 12).

No test asserts a duration: waits are generous upper bounds on events that must happen.
"""
from __future__ import annotations

import subprocess
import sys

import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hwtools import Output, latest, start_emulator, start_hw_node, values
from simclient import SimClient, start_sim, stop_process
from tensegrity_hw import hw_node
from tensegrity_hw.commands import CommandSlot, Reconciler
from tensegrity_hw import protocol

pytestmark = pytest.mark.ros


# ---- 7: command lines -------------------------------------------------------------------------
def test_hw_node_help_lists_every_parameter_with_units_and_ranges_and_starts_nothing(capsys):
    import rclpy

    assert hw_node.main(["hw_node", "--help"]) == 0
    out = capsys.readouterr().out
    for p in hw_node.PARAMETERS:
        assert f"  {p.name} = " in out
    assert "[5, 100] Hz" in out and "[0.02, 2] s" in out and "[1200, 4000000] Bd" in out
    assert not rclpy.ok()  # rclpy was never initialised: no node, no DDS participant


def test_sim_node_help_lists_every_parameter_and_starts_nothing(capsys):
    import rclpy
    from tensegrity_sim import sim_node

    assert sim_node.main(["sim_node", "-h"]) == 0
    out = capsys.readouterr().out
    assert "tendon_stiffness = 104.0" in out and "N/m" in out and "publish_rate" in out
    assert not rclpy.ok()


def test_help_from_the_command_line_exits_0():
    for module in ("tensegrity_hw.hw_node", "tensegrity_sim.sim_node"):
        r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0 and "parameters" in r.stdout, r.stderr


def test_a_heartbeat_rate_of_zero_is_refused_with_the_valid_range():
    r = subprocess.run([sys.executable, "-m", "tensegrity_hw.hw_node", "--ros-args", "-p",
                        "heartbeat_rate:=0.0", "-p", "port:=/dev/does-not-exist"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "heartbeat_rate = 0 Hz is outside the valid range [5, 100] Hz" in r.stderr
    assert "Traceback" not in r.stderr + r.stdout


def test_a_float_for_an_integer_parameter_is_refused_by_name():
    r = subprocess.run([sys.executable, "-m", "tensegrity_hw.hw_node", "--ros-args", "-p",
                        "retries:=2.5"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "retries expects a int" in r.stderr
    assert "Traceback" not in r.stderr


def test_a_runtime_parameter_change_out_of_range_or_of_a_start_only_one_is_refused(hw):
    client, _, node = hw
    (r,) = client.set_params(stale_timeout=-1.0)
    assert not r.successful and "stale_timeout = -1 s is outside the valid range [0.05, 10] s" in r.reason
    (r,) = client.set_params(heartbeat_rate=20.0)
    assert not r.successful and "read at start only" in r.reason
    (r,) = client.set_params(stale_timeout=0.5)
    assert r.successful and node.poll() is None


def test_hw_parameters_are_described_with_unit_and_range_and_start_only_ones_are_read_only(hw):
    client, _, _ = hw
    fut = client.params.describe_parameters([p.name for p in hw_node.PARAMETERS])
    assert client.spin(fut.done, 20)
    d = {x.name: x for x in fut.result().descriptors}
    by_name = {p.name: p for p in hw_node.PARAMETERS}
    for name, p in by_name.items():
        assert d[name].read_only == p.read_only, name
    (r,) = d["heartbeat_rate"].floating_point_range
    assert (r.from_value, r.to_value, r.step) == (5.0, 100.0, 0.0)
    assert "[Hz]" in d["heartbeat_rate"].description
    (r,) = d["retries"].integer_range
    assert (r.from_value, r.to_value, r.step) == (0, 10, 1)
    assert {n for n, x in d.items() if x.read_only} == {"port", "baudrate", "heartbeat_rate",
                                                         "ack_timeout", "retries",
                                                         "max_state_rate", "hello_timeout",
                                                         "autostart"}


def test_hw_node_takes_an_integer_for_a_float_at_run_time(hw):
    client, _, _ = hw
    (r,) = client.set_params(stale_timeout=1)  # `ros2 param set /robot/hw_node stale_timeout 1`
    assert r.successful, r.reason
    assert client.get_param("stale_timeout").double_value == 1.0


def test_an_operator_answer_from_a_plain_volatile_publisher_reaches_the_hw_node(hw):
    """What `ros2 topic pub --once <ns>/operator_response std_msgs/msg/String "{data: ok}"`
    does: a reliable, volatile publisher (the rclpy/ros2cli default QoS)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from tensegrity_msgs_py import interfaces as I

    client, _, _ = hw
    n = client.node
    prompts = []
    n.create_subscription(String, I.OPERATOR_PROMPT_TOPIC, lambda m: prompts.append(m.data),
                          I.OPERATOR_QOS.to_rclpy())
    pub = n.create_publisher(String, I.OPERATOR_RESPONSE_TOPIC,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.VOLATILE))
    fut = client.reset_client.call_async(Trigger.Request())
    assert client.spin(lambda: any(p.startswith("Place the robot on") for p in prompts), 30)
    assert client.spin(lambda: pub.get_subscription_count() > 0, 30)
    pub.publish(String(data="ok"))
    assert client.spin(fut.done, 30), "the hw node never got the answer"
    assert fut.result().message.startswith("placed on TC-6"), fut.result().message


def test_hw_node_takes_an_integer_for_a_float_and_names_unknown_parameters():
    emulator, path = start_emulator()
    node = start_hw_node("/hwcli", path, "heartbeat_rate:=20", "stale_timeout:=1", "bogus:=1")
    out = Output(node)
    try:
        assert out.wait_for("firmware 1.1.0"), out.text
        assert "unknown parameter(s) bogus ignored; valid: ack_timeout, autostart, baudrate" in out.text
        assert node.poll() is None and "Traceback" not in out.text
    finally:
        stop_process(node)
        emulator.terminate()
        emulator.wait(5)


def test_sim_node_takes_an_integer_for_a_float_and_names_unknown_parameters(ros):
    sim = start_sim("/simcli", "tendon_stiffness:=200", "bogus:=1")
    out = Output(sim)
    client = SimClient(ros, "/simcli", name="simcli_client")
    try:
        assert out.wait_for("twin ready", 60), out.text
        assert "unknown parameter(s) bogus ignored; valid:" in out.text
        assert client.params.wait_for_services(timeout_sec=60)
        value = client.get_param("tendon_stiffness")
        assert value.double_value == 200.0
    finally:
        client.close()
        stop_process(sim)


def test_a_missing_port_is_logged_and_retried_and_diagnostics_say_why(ros):
    node = start_hw_node("/hwnoport", "/dev/does-not-exist")
    out = Output(node)
    client = SimClient(ros, "/hwnoport", name="noport_client", node_name="hw_node")
    try:
        assert out.wait_for("cannot open /dev/does-not-exist"), out.text
        assert out.wait_for("retry 3"), out.text  # it keeps trying, with back-off
        def link_says_why() -> bool:
            s = latest(client, ": link")
            return s is not None and "cannot open /dev/does-not-exist" in s.message

        assert client.spin(link_says_why)
        assert node.poll() is None
    finally:
        client.close()
        stop_process(node)


def test_a_state_with_a_failed_length_sensor_is_refused_and_reported(ros):
    emulator, path = start_emulator("--broken-sensor", "2")
    node = start_hw_node("/hwsensor", path)
    client = SimClient(ros, "/hwsensor", name="sensor_client", node_name="hw_node")
    try:
        def refused() -> bool:
            s = latest(client, ": commands")
            return s is not None and int(values(s)["bad_states"]) > 10

        assert client.spin(refused, 30)
        assert "STATE refused: STATE length of A2 0.0 mm is outside 150.0..262.0 mm" in \
            latest(client, ": state").message
        assert client.states == []  # nothing invented from a broken reading
        assert node.poll() is None
    finally:
        client.close()
        stop_process(node)
        emulator.terminate()
        emulator.wait(5)


# ---- 11: unconfirmed commands are reconciled from STATE ---------------------------------------
def test_a_reconciler_calls_a_command_applied_when_the_actuators_reach_their_targets():
    r = Reconciler({0: (0.21, 0.014)})
    assert r.observe(protocol.State(1000, (0.2,) * 6, 0b1, 0, 7.4)) is None  # moving towards it
    assert r.observe(protocol.State(1500, (0.207,) + (0.2,) * 5, 0b1, 0, 7.4)) is None
    assert r.observe(protocol.State(2000, (0.2099,) + (0.2,) * 5, 0, 0, 7.4)) == "applied"


def test_a_reconciler_calls_a_command_not_applied_when_nothing_moves():
    r = Reconciler({0: (0.21, 0.014)})
    assert r.observe(protocol.State(1000, (0.2,) * 6, 0, 0, 7.4)) is None
    assert r.observe(protocol.State(1100, (0.2,) * 6, 0, 0, 7.4)) == "not applied"
    assert "A1 at 200.0 mm (target 210.0 mm)" in r.detail


@pytest.mark.parametrize("hw", [("--drop-type", "ACK")], indirect=True)
def test_a_command_whose_ack_was_lost_is_unconfirmed_then_found_applied(hw):
    client, _, _ = hw
    client.diagnostics.clear()
    client.command({"A1": 0.205})
    assert client.spin(lambda: any("command unconfirmed" in d.message
                                   for d in client.diagnostics), 20)
    assert client.spin(lambda: any("unconfirmed command applied" in d.message
                                   for d in client.diagnostics), 30)
    assert client.states[-1].lengths[0] == pytest.approx(0.205, abs=2e-4)
    assert not any("not delivered" in d.message for d in client.diagnostics)


@pytest.mark.parametrize("hw", [("--drop-type", "ACK", "--deaf-to", "SET_TARGETS")],
                         indirect=True)
def test_a_command_lost_on_the_way_out_is_unconfirmed_then_found_not_applied(hw):
    client, _, _ = hw
    client.diagnostics.clear()
    client.command({"A1": 0.205})
    assert client.spin(lambda: any("unconfirmed command not applied" in d.message
                                   for d in client.diagnostics), 30)
    assert client.states[-1].lengths[0] == pytest.approx(0.2, abs=1e-4)
    assert values(latest(client, ": commands"))["not_applied_per_state_commands"] == "1"


# ---- 12: a flood of commands: latest wins, every command accounted for -------------------------
def test_a_command_slot_keeps_the_latest_and_counts_the_superseded():
    slot = CommandSlot()
    for i in range(5):
        slot.put({0: (0.2 + i * 1e-3, 0.014)})
    assert slot.take(0.0) == {0: (0.2 + 4 * 1e-3, 0.014)} and slot.take(0.0) is None
    assert (slot.received, slot.superseded) == (5, 4)


def test_under_a_flood_of_commands_the_last_one_wins_and_none_is_lost_silently(hw):
    client, _, _ = hw
    n = 1000
    for i in range(1, n + 1):  # as fast as rclpy publishes: well above 1000 per second
        msg = JointState()
        msg.name, msg.position = ["A1"], [0.2 + i * 1e-5]  # the last: 210.0 mm
        client.publish_raw(msg)

    def accounted():
        s = latest(client, ": commands")
        if s is None:
            return False
        v = {k: int(x) for k, x in values(s).items() if k.endswith("_commands")}
        done = (v["sent_commands"] + v["superseded_commands"] + v["rejected_commands"]
                + v["unconfirmed_commands"] + v["not_delivered_commands"])
        return v["received_commands"] > 0 and done == v["received_commands"]

    assert client.spin(lambda: client.states and client.states[-1].lengths[0] > 0.2099, 30)
    assert client.spin(accounted, 10)
    v = values(latest(client, ": commands"))
    assert v["semantics"] == "latest wins"
    assert int(v["received_commands"]) + int(v["lost_commands"]) <= n
