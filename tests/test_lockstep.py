"""Lock-step: a sim node whose time moves only on ~/step requests, each served once every
command the client sent before it has arrived."""
from __future__ import annotations

import os

import pytest

from simclient import SimClient, start_sim, stop_process

pytestmark = pytest.mark.ros

NS = f"/lockstep_{os.getpid()}"


@pytest.fixture(scope="module")
def sim(ros):
    from std_msgs.msg import Float64MultiArray

    from tensegrity_msgs_py import interfaces as I

    proc = start_sim(NS, "real_time_factor:=0.0", "publish_rate:=25.0")
    client = SimClient(ros, NS)
    try:
        if not client.wait_ready(60):
            pytest.fail("sim node did not come up:\n" + stop_process(proc))
        client.step_pub = client.node.create_publisher(
            Float64MultiArray, I.service_of(f"{NS}/sim_node", I.STEP_TOPIC), I.STEP_QOS.to_rclpy())
        assert client.reset().success
        client.set_params(lockstep=True)
        yield client
    finally:
        client.close()
        stop_process(proc)


def _step(sim, duration: float, commands: int) -> None:
    from std_msgs.msg import Float64MultiArray

    sim.step_pub.publish(Float64MultiArray(data=[duration, float(commands)]))


def test_in_lock_step_time_stands_still_without_a_step_request(sim):
    sim.spin_for(0.5)
    t = sim.states[-1].stamp_ns
    sim.spin_for(1.0)
    assert sim.states[-1].stamp_ns == t


def test_a_step_advances_by_exactly_its_duration(sim):
    sim.spin_for(0.3)
    t = sim.states[-1].stamp_ns
    _step(sim, 0.2, 0)
    assert sim.spin(lambda: sim.states[-1].stamp_ns > t, 20)
    assert sim.states[-1].stamp_ns - t == 200_000_000
    sim.spin_for(0.5)
    assert sim.states[-1].stamp_ns - t == 200_000_000  # and no further


def test_a_step_waits_for_the_command_sent_before_it_even_if_it_arrives_later(sim):
    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)  # the sim counts this client's commands from 0
    sim.spin_for(0.3)
    t, a1 = sim.states[-1].stamp_ns, sim.states[-1].lengths[0]
    _step(sim, 0.5, 1)  # "I sent 1 command": it has not been sent yet
    sim.spin_for(1.0)
    assert sim.states[-1].stamp_ns == t  # the sim waits for it
    sim.command({"A1": 0.256})
    assert sim.spin(lambda: sim.states[-1].stamp_ns > t, 20)
    s = sim.states[-1]
    assert s.stamp_ns - t == 500_000_000
    # the command was applied at the step's start: 0.5 s of slewing at 14 mm/s (minus the
    # servo's first period)
    assert 0.005 < s.lengths[0] - a1 <= 0.0071


def test_a_malformed_step_request_is_refused_and_the_node_stays_alive(sim):
    from std_msgs.msg import Float64MultiArray

    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)
    sim.step_pub.publish(Float64MultiArray(data=[float("nan"), 0.0]))
    sim.step_pub.publish(Float64MultiArray(data=[0.1]))
    sim.spin_for(0.5)
    t = sim.states[-1].stamp_ns
    _step(sim, 0.1, 0)
    assert sim.spin(lambda: sim.states[-1].stamp_ns - t == 100_000_000, 20)
