"""The sim node over real DDS: a client sees what a robot would show it."""
from __future__ import annotations

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from sensor_msgs.msg import JointState

from simclient import SimClient, start_sim, stop_process

pytestmark = pytest.mark.ros

NS = "/simtest"


@pytest.fixture(scope="module")
def sim(ros):
    proc = start_sim(NS, "real_time_factor:=0.0", "publish_rate:=25.0")
    client = SimClient(ros, NS)
    try:
        ok = client.wait_ready(60)
        if not ok:
            pytest.fail("sim node did not come up:\n" + stop_process(proc))
        yield client
    finally:
        client.close()
        out = stop_process(proc)
        assert proc.returncode in (0, -2), out


def test_reset_places_the_robot_on_the_start_face_and_settles(sim):
    resp = sim.reset()
    assert resp.success, resp.message
    assert "face=TC-6" in resp.message
    assert sim.spin(lambda: sim.latest_robot() is not None
                    and sim.latest_robot().face == "TC-6" and sim.latest_robot().settled)
    st = sim.latest_robot()
    assert st.nodes is not None and len(st.nodes) == 12 and st.source == "sim"


def test_actuator_length_slews_at_14_mm_per_s_in_sim_time(sim):
    assert sim.reset().success
    sim.states.clear()
    sim.command({"A3": 0.250})
    assert sim.spin(lambda: sim.states and sim.states[-1].lengths[2] > 0.2495, 60)
    t = np.array([s.stamp_ns for s in sim.states]) * 1e-9
    L = np.array([s.lengths[2] for s in sim.states])
    mid = (L > 0.205) & (L < 0.245)
    assert mid.sum() > 10
    rate = np.polyfit(t[mid], L[mid], 1)[0]
    assert rate == pytest.approx(0.014, rel=0.01)
    assert all(abs(s.rates[2]) <= 0.014 * 1.005 for s in sim.states)


def test_face_changes_after_a_tipping_actuation(sim):
    from tipping import TIPPING_TARGETS, TIPPED_FACE

    assert sim.reset().success
    sim.command(TIPPING_TARGETS)
    assert sim.spin(lambda: sim.latest_robot().face == TIPPED_FACE
                    and sim.latest_robot().settled, 90)
    assert sim.latest_robot().travel > 0.03


def test_an_out_of_range_parameter_is_rejected_with_its_reason_and_the_sim_runs_on(sim):
    results = sim.set_params(tendon_stiffness=-5.0)
    assert not results[0].successful
    assert "tendon_stiffness" in results[0].reason and "outside" in results[0].reason
    assert sim.get_param("tendon_stiffness").double_value == pytest.approx(104.0)
    n = len(sim.clock_ns)
    assert sim.spin(lambda: len(sim.clock_ns) > n + 5)


def test_a_valid_parameter_is_accepted_and_applies_at_reset(sim):
    results = sim.set_params(start_face="TO-5", slope=0.0)
    assert all(r.successful for r in results)
    resp = sim.reset()
    assert resp.success and "face=TO-5" in resp.message
    assert sim.set_params(start_face="TC-6", slope=0.0872664626)[0].successful


def test_a_malformed_command_is_rejected_and_reported_on_diagnostics(sim):
    sim.diagnostics.clear()
    msg = JointState()
    msg.name, msg.position = ["A7", "A1"], [0.2, 0.3]
    sim.publish_raw(msg)
    assert sim.spin(lambda: any("unknown actuator 'A7'" in d.message for d in sim.diagnostics))
    warn = next(d for d in sim.diagnostics if "unknown actuator" in d.message)
    assert warn.level == b"\x01"


def test_an_out_of_limit_command_never_moves_the_actuators(sim):
    assert sim.reset().success
    sim.states.clear()
    sim.command({"A1": 0.300})
    sim.spin_for(1.0)
    assert sim.states and max(s.lengths[0] for s in sim.states) < 0.2005


def test_sim_time_never_runs_backwards_also_across_resets(sim):
    sim.clock_ns.clear()
    sim.spin(lambda: len(sim.clock_ns) > 5)
    assert sim.reset().success
    sim.spin(lambda: len(sim.clock_ns) > 20)
    c = np.array(sim.clock_ns)
    assert np.all(np.diff(c) >= 0) and c[-1] > c[0]


# ---- ROS-native parameters and QoS (issue 13) -----------------------------------------------
def describe(client, names):
    fut = client.params.describe_parameters(list(names))
    assert client.spin(fut.done, 20), "describe_parameters did not answer"
    return {d.name: d for d in fut.result().descriptors}


def test_every_parameter_is_described_with_its_unit_and_range_as_ros2_param_describe_shows(sim):
    from tensegrity_msgs_py.parameters import UNCERTAIN
    from tensegrity_sim.config import SIM_SETTINGS
    from tensegrity_sim.sim_node import parameter_help

    params = parameter_help()
    d = describe(sim, [p.name for p in params])
    assert set(d) == {p.name for p in params}
    assert all(x.description for x in d.values())
    slope = d["slope"]
    assert "[rad]" in slope.description
    (r,) = slope.floating_point_range
    assert (r.from_value, r.to_value, r.step) == (UNCERTAIN["slope"].low,
                                                   UNCERTAIN["slope"].high, 0.0)
    (r,) = d["time_step"].floating_point_range
    assert (r.from_value, r.to_value) == (SIM_SETTINGS["time_step"].low,
                                          SIM_SETTINGS["time_step"].high)
    (r,) = d["publish_rate"].floating_point_range
    assert (r.from_value, r.to_value) == (1.0, 1000.0) and "[Hz]" in d["publish_rate"].description
    assert "TO-12" in d["start_face"].additional_constraints
    assert d["gui"].read_only and not d["slope"].read_only and not d["real_time_factor"].read_only


def test_a_start_only_parameter_is_read_only_and_refused_with_the_reason(sim):
    (r,) = sim.set_params(gui=True)
    assert not r.successful and r.reason == "gui is read at start only"


def test_an_integer_for_a_float_parameter_is_taken_at_run_time(sim):
    (r,) = sim.set_params(slope=0)  # what `ros2 param set /sim_node slope 0` sends: INTEGER
    assert r.successful, r.reason
    value = sim.get_param("slope")
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 0.0
    (r,) = sim.set_params(publish_rate=25)
    assert r.successful and sim.get_param("publish_rate").double_value == 25.0
    assert sim.set_params(slope=0.0872664626)[0].successful


def test_an_integer_out_of_range_is_refused_in_the_nodes_words(sim):
    (r,) = sim.set_params(real_time_factor=5000)
    assert not r.successful and "real_time_factor = 5000" in r.reason and "outside" in r.reason


def test_a_late_joiner_to_robot_state_gets_the_current_state_not_a_backlog(ros, sim):
    from diagnostic_msgs.msg import DiagnosticArray

    from conftest import spin_until
    from tensegrity_msgs_py import conversions as C
    from tensegrity_msgs_py import interfaces as I

    assert sim.spin(lambda: len(sim.robot) >= 3)
    before = sim.robot[-1].stamp_ns  # published before the late joiner exists
    late = ros.create_node("late_joiner", namespace=NS)
    got = []
    try:
        late.create_subscription(DiagnosticArray, I.ROBOT_STATE_TOPIC,
                                 lambda m: got.append(C.robot_state_from_msg(m)),
                                 I.ROBOT_STATE_QOS.to_rclpy())
        assert spin_until(late, lambda: got, 30)
    finally:
        late.destroy_node()
    # sim time never runs backwards: a sample older than `before` would be a stale backlog
    assert got[0].stamp_ns >= before


# ---- the clock (issue 25, item 3) -----------------------------------------------------------
def test_the_sim_clock_is_in_the_sim_nodes_namespace_never_on_the_global_clock(sim):
    node = sim.node
    assert sim.spin(lambda: node.count_publishers(f"{NS}/clock") == 1)
    assert node.count_publishers("/clock") == 0
    (info,) = node.get_publishers_info_by_topic(f"{NS}/clock")
    assert info.topic_type == "rosgraph_msgs/msg/Clock"


def test_a_subscriber_with_the_default_reliable_qos_gets_the_clock(sim, ros):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    node = ros.create_node("default_qos_clock_reader", namespace=NS)
    got: list = []
    try:
        profile = QoSProfile(depth=10)
        assert profile.reliability == ReliabilityPolicy.RELIABLE
        node.create_subscription(Clock, "clock", got.append, profile)
        assert sim.spin(lambda: (__import__("rclpy").spin_once(node, timeout_sec=0.01),
                                 len(got) > 3)[1], 30)
        (info,) = node.get_publishers_info_by_topic(f"{NS}/clock")
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    finally:
        node.destroy_node()


def test_a_use_sim_time_node_beside_the_sim_follows_its_clock_when_remapped(sim, ros):
    import rclpy
    from rclpy.parameter import Parameter

    node = ros.create_node("sim_time_reader", namespace=NS,
                           cli_args=["--ros-args", "-r", f"/clock:={NS}/clock"],
                           parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        assert node.get_clock().now().nanoseconds == 0  # no clock message yet
        assert sim.spin(lambda: (rclpy.spin_once(node, timeout_sec=0.01),
                                 node.get_clock().now().nanoseconds > 0)[1], 30)
        t = node.get_clock().now().nanoseconds
        sim.clock_ns.clear()
        assert sim.spin(lambda: len(sim.clock_ns) > 0)
        # sim time, not wall time (a wall stamp is ~1.8e18 ns)
        assert 0 < t < 10**15 and abs(sim.clock_ns[-1] - t) < 60 * 10**9
    finally:
        node.destroy_node()
