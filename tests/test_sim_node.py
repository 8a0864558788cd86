"""The sim node over real DDS: a client sees what a robot would show it."""
from __future__ import annotations

import numpy as np
import pytest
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
