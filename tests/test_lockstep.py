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


# ---- phase requests: the node runs the executor's settle rule on its own looks ----------
@pytest.fixture
def replies(sim):
    from std_msgs.msg import String

    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py import phase as PH

    got: list = []
    sub = sim.node.create_subscription(
        String, I.service_of(f"{NS}/sim_node", I.PHASE_TOPIC),
        lambda m: got.append(PH.PhaseReply.parse(m.data)), I.PHASE_QOS.to_rclpy())
    sim.spin_for(0.5)  # matched
    yield got
    sim.node.destroy_subscription(sub)


def _phase(sim, *, commands: int, t_cmd: float, limit: float, looks: int, rid: int,
           resume: bool = False, poll: float = 0.2) -> None:
    from std_msgs.msg import Float64MultiArray

    from tensegrity_msgs_py import phase as PH

    sim.step_pub.publish(Float64MultiArray(data=PH.PhaseRequest(
        poll, commands, t_cmd, limit, looks, rid, resume).data()))


def test_a_phase_request_runs_looks_until_the_settle_rule_ends_the_phase(sim, replies):
    """Each look is a step of the poll's duration with its state published; the node stops
    at the look where the executor's rule, fed the very states it published, says done --
    the rule run here on the received states ends at the same look."""
    from tensegrity_msgs_py import phase as PH

    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)
    assert sim.reset().success
    sim.spin_for(0.3)
    t0 = sim.states[-1].stamp_ns
    n0 = len(sim.states)
    sim.command({"A1": 0.215})
    _phase(sim, commands=1, t_cmd=t0 * 1e-9, limit=20.0, looks=400, rid=1)
    assert sim.spin(lambda: bool(replies), 60)
    reply = replies[-1]
    assert (reply.id, reply.verdict) == (1, PH.DONE)
    assert sim.spin(lambda: sim.states[-1].stamp_ns == reply.end_ns
                    and sim.robot and sim.robot[-1].stamp_ns == reply.end_ns, 20)
    looks = [s for s in sim.states[n0:] if s.stamp_ns > t0]
    assert len(looks) == reply.looks > 5  # ~1.1 s of slewing, then the settling
    assert [s.stamp_ns - t0 for s in looks] == [200_000_000 * k for k in range(1, reply.looks + 1)]
    robot = {r.stamp_ns: r for r in sim.robot}
    rule = PH.PhaseRule(t0 * 1e-9, 20.0)
    here = [rule.look(s.stamp_ns * 1e-9, s.stamp_ns, s.rates, robot[s.stamp_ns].settled,
                      s.stamp_ns) for s in looks]
    assert here == [None] * (reply.looks - 1) + [PH.DONE]


def test_a_phase_runs_in_windows_that_resume_where_the_last_one_ended(sim, replies):
    from tensegrity_msgs_py import phase as PH

    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)
    assert sim.reset().success
    sim.spin_for(0.3)
    t0 = sim.states[-1].stamp_ns
    sim.command({"A1": 0.215})
    _phase(sim, commands=1, t_cmd=t0 * 1e-9, limit=20.0, looks=2, rid=10)
    _phase(sim, commands=1, t_cmd=t0 * 1e-9, limit=20.0, looks=2, rid=11, resume=True)
    assert sim.spin(lambda: len(replies) >= 2, 60)
    assert [(r.id, r.verdict, r.looks) for r in replies[-2:]] == \
        [(10, PH.CONTINUE, 2), (11, PH.CONTINUE, 2)]
    assert replies[-1].end_ns - t0 == 800_000_000  # four looks, no more


def test_a_phase_that_is_not_in_progress_cannot_be_resumed(sim, replies):
    from tensegrity_msgs_py import phase as PH

    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)  # no phase in progress from here
    sim.spin_for(0.3)
    t = sim.states[-1].stamp_ns
    _phase(sim, commands=0, t_cmd=t * 1e-9, limit=5.0, looks=3, rid=20, resume=True)
    assert sim.spin(lambda: bool(replies) and replies[-1].id == 20, 20)
    assert replies[-1].verdict == PH.REFUSED and "no phase in progress" in replies[-1].reason
    sim.spin_for(0.3)
    assert sim.states[-1].stamp_ns == t  # nothing was stepped


def test_a_malformed_phase_request_is_refused_and_the_node_stays_alive(sim, replies):
    from std_msgs.msg import Float64MultiArray

    sim.set_params(lockstep=False)
    sim.set_params(lockstep=True)
    sim.spin_for(0.3)
    t = sim.states[-1].stamp_ns
    sim.step_pub.publish(Float64MultiArray(data=[0.2, 0.0, 0.0, 5.0, 0.0, 1.0, 0.0]))  # 0 looks
    sim.spin_for(0.5)
    assert sim.states[-1].stamp_ns == t and not replies
    _step(sim, 0.1, 0)
    assert sim.spin(lambda: sim.states[-1].stamp_ns - t == 100_000_000, 20)
