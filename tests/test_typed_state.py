"""The robot state as standard typed messages (robot_nodes / robot_centroid / robot_face):
the same values as robot_state, same stamps, frame "odom", from the sim node and the
hardware node (over the firmware emulator)."""
from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import PointStamped, PoseArray
from std_msgs.msg import String

from simclient import SimClient, start_sim, stop_process
from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.ros import interface


def test_typed_forms_carry_the_robot_state_values_and_stamp():
    from tensegrity_msgs_py.robot import robot_description

    nodes = tuple(tuple(float(v) for v in p) for p in robot_description().nodes)
    st = I.RobotState(face="TC-6", settled=True, centroid=(0.1, -0.2, 0.3), travel=0.0,
                      nodes=nodes, stamp_ns=12_345_678_901)
    m = C.robot_state_typed(st)
    assert set(m) == set(I.ROBOT_STATE_TOPICS) - {I.ROBOT_STATE_TOPIC}
    arr, c, face = m[I.ROBOT_NODES_TOPIC], m[I.ROBOT_CENTROID_TOPIC], m[I.ROBOT_FACE_TOPIC]
    for msg in (arr, c):
        assert C.ns_from_time(msg.header.stamp) == st.stamp_ns
        assert msg.header.frame_id == I.GROUND_FRAME_ID == "odom"
    assert [(p.position.x, p.position.y, p.position.z) for p in arr.poses] == list(nodes)
    assert all(p.orientation.w == 1.0 for p in arr.poses)
    assert (c.point.x, c.point.y, c.point.z) == st.centroid and face.data == "TC-6"
    unobserved = C.robot_state_typed(I.RobotState(face="unknown", settled=False, source="hw"))
    assert unobserved[I.ROBOT_NODES_TOPIC].poses == []
    assert math.isnan(unobserved[I.ROBOT_CENTROID_TOPIC].point.x)
    for t in I.ROBOT_STATE_TOPICS:  # in the interface table (types, QoS), both backends
        assert interface(t).sim and interface(t).hw and interface(t).direction == "published"


class Typed:
    """Subscribes to the typed state topics on ``client``'s node."""

    def __init__(self, client: SimClient):
        self.nodes: dict[int, PoseArray] = {}
        self.centroid: dict[int, PointStamped] = {}
        self.faces: list[str] = []
        n = client.node
        qos = I.ROBOT_TYPED_QOS.to_rclpy()
        n.create_subscription(PoseArray, I.ROBOT_NODES_TOPIC,
                              lambda m: self.nodes.__setitem__(C.ns_from_time(m.header.stamp), m),
                              qos)
        n.create_subscription(PointStamped, I.ROBOT_CENTROID_TOPIC,
                              lambda m: self.centroid.__setitem__(C.ns_from_time(m.header.stamp),
                                                                  m), qos)
        n.create_subscription(String, I.ROBOT_FACE_TOPIC, lambda m: self.faces.append(m.data), qos)

    def common(self, client: SimClient) -> list[tuple[I.RobotState, PoseArray, PointStamped]]:
        return [(s, self.nodes[s.stamp_ns], self.centroid[s.stamp_ns]) for s in client.robot
                if s.stamp_ns in self.nodes and s.stamp_ns in self.centroid]


@pytest.mark.ros
def test_a_sim_node_publishes_its_robot_state_as_typed_messages(ros):
    ns = "/typedsim"
    proc = start_sim(ns, "real_time_factor:=0.0", "publish_rate:=25.0")
    client = SimClient(ros, ns, name="typed_client")
    typed = Typed(client)
    try:
        assert client.wait_ready(60), stop_process(proc)
        assert client.reset().success
        client.robot.clear()
        typed.faces.clear()
        assert client.spin(lambda: len(typed.common(client)) >= 10 and len(typed.faces) >= 10, 60)
        for st, arr, c in typed.common(client):
            assert arr.header.frame_id == c.header.frame_id == "odom"
            got = [v for p in arr.poses for v in (p.position.x, p.position.y, p.position.z)]
            assert got == pytest.approx([v for p in st.nodes for v in p], abs=1e-12)
            assert (c.point.x, c.point.y, c.point.z) == pytest.approx(st.centroid, abs=1e-12)
        # the robot stays on its start face: every face message names it, as robot_state
        assert {s.face for s in client.robot} == set(typed.faces) == {"TC-6"}
    finally:
        client.close()
        stop_process(proc)


@pytest.mark.ros
def test_the_hw_node_publishes_its_robot_state_as_typed_messages(hw):
    client, _, _ = hw
    typed = Typed(client)
    assert client.spin(lambda: len(typed.common(client)) >= 5 and len(typed.faces) >= 5, 30)
    for st, arr, c in typed.common(client):
        assert st.source == "hw" and st.nodes is None and st.centroid is None
        assert arr.poses == [] and arr.header.frame_id == "odom"
        assert all(math.isnan(v) for v in (c.point.x, c.point.y, c.point.z))
    faces = {s.face for s in client.robot}
    assert set(typed.faces[-3:]) <= faces | {client.latest_robot().face}
