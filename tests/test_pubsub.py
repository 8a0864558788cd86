"""Messages survive a real publish/subscribe over Fast DDS on loopback."""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from conftest import spin_until
from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.robot import robot_description
import pytest

pytestmark = pytest.mark.ros


def test_rmw_is_fast_dds(ros):
    from rclpy.utilities import get_rmw_implementation_identifier

    assert get_rmw_implementation_identifier() == "rmw_fastrtps_cpp"


def test_command_and_state_round_trip_through_dds(ros):
    node = ros.create_node("pubsub_probe")
    got_cmd, got_state = [], []
    try:
        node.create_subscription(JointState, I.ACTUATOR_COMMAND_TOPIC,
                                 lambda m: got_cmd.append(C.command_from_msg(m)),
                                 I.COMMAND_QOS.to_rclpy())
        node.create_subscription(DiagnosticArray, I.ROBOT_STATE_TOPIC,
                                 lambda m: got_state.append(C.robot_state_from_msg(m)),
                                 I.ROBOT_STATE_QOS.to_rclpy())
        pub_cmd = node.create_publisher(JointState, I.ACTUATOR_COMMAND_TOPIC,
                                        I.COMMAND_QOS.to_rclpy())
        pub_state = node.create_publisher(DiagnosticArray, I.ROBOT_STATE_TOPIC,
                                          I.ROBOT_STATE_QOS.to_rclpy())
        cmd = I.ActuatorCommand.create(["A1", "A4"], [0.1561234567, 0.2559], [0.014, 0.007],
                                       stamp_ns=987_654_321)
        st = I.RobotState(face="TO-4", settled=False, centroid=(0.01, 0.02, math.pi / 40),
                          travel=0.05, nodes=tuple(map(tuple, robot_description().nodes)),
                          stamp_ns=123)
        spin_until(node, lambda: pub_cmd.get_subscription_count() > 0
                   and pub_state.get_subscription_count() > 0, 10)
        pub_state.publish(C.robot_state_to_msg(st))
        pub_cmd.publish(C.command_to_msg(cmd))
        assert spin_until(node, lambda: got_cmd and got_state, 10)
        assert got_cmd[0] == cmd
        assert got_state[0] == st
    finally:
        node.destroy_node()
