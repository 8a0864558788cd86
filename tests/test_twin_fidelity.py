"""The twin is physically honest: every sampled parameter reaches the physics, contacts
are what the docs say, and "settled" cannot stop a tip half-way.

Each test looks at a *physical effect* (the weight on the ground, where a node lifts,
whether a robot falls), never at the config that holds a value.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from tensegrity_msgs_py.parameters import UNCERTAIN
from tensegrity_msgs_py.robot import robot_description
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.physics import TensegrityPhysics, ground_dynamics, node_dynamics, strut_urdf
from tipping import TIPPED_FACE, TIPPING_TARGETS, support_edge_distance

D = robot_description()

#: One non-design value per uncertain parameter (SI), each far enough from design that a
#: twin which ignored it would settle somewhere else.
OTHER_VALUES = {
    "tendon_stiffness": 150.0,
    "initial_prestress": 4.0,
    "equivalent_node_mass": 0.012,
    "actuation_factor": 0.7,
    "slope": math.radians(9.0),
}


def _settled_nodes(sim: TensegrityPhysics) -> np.ndarray:
    """Node positions after a fixed settle and 3.5 s of the tipping actuation (long enough
    for a scaled actuation to end before the full one, so the actuation factor shows) [m]."""
    assert sim.settle(10.0)
    sim.set_targets(TIPPING_TARGETS)
    sim.run(3.5)
    return sim.P.copy()


@pytest.mark.parametrize("name", list(UNCERTAIN))
@pytest.mark.slow
def test_a_reconfigured_reused_twin_equals_a_fresh_twin_for_each_sampled_parameter(name):
    values = {name: OTHER_VALUES[name]}
    with TensegrityPhysics(SimConfig()) as reused:
        reused.run(0.5)  # it has lived: time, URDFs and servo state from an earlier build
        reused.reconfigure(values)
        reused.reset("TC-6")
        got = _settled_nodes(reused)
    with TensegrityPhysics(SimConfig(**values)) as fresh:
        want = _settled_nodes(fresh)
    with TensegrityPhysics(SimConfig()) as design:
        at_design = _settled_nodes(design)
    assert np.max(np.abs(got - want)) < 1e-9
    assert np.max(np.abs(want - at_design)) > 1e-4  # the parameter changes the physics


@pytest.mark.parametrize("node_mass", [0.010, 0.0345, 0.060])
def test_the_ground_carries_the_whole_weight_for_every_node_mass(node_mass):
    with TensegrityPhysics(SimConfig()) as sim:  # one reused twin, reconfigured
        sim.reconfigure({"equivalent_node_mass": node_mass})
        sim.reset("TC-6")
        assert sim.settle(10.0)
        c = sim.config
        weight = (12 * node_mass + c.payload_mass) * c.gravity * math.cos(c.slope)
        assert sim.ground_forces().sum() == pytest.approx(weight, rel=0.01)
        # and every place that uses a mass reads the same one
        assert c.total_mass == pytest.approx(12 * node_mass + c.payload_mass)
        assert np.all(sim._masses == node_mass)
        for body in sim._struts:
            for link in (-1, 0):
                assert pb.getDynamicsInfo(body, link, physicsClientId=sim._client)[0] == node_mass


def _slides(tan_theta: float, config: SimConfig) -> float:
    """Slide of one strut lying on a plane tilted to atan(tan_theta), its axis along the
    slope so it cannot roll, built with the twin's own URDF and contact values [m]."""
    import tempfile

    cid = pb.connect(pb.DIRECT)
    try:
        th = math.atan(tan_theta)
        pb.setGravity(config.gravity * math.sin(th), 0.0, -config.gravity * math.cos(th),
                      physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=config.time_step, frictionERP=0.0,
                                     physicsClientId=cid)
        plane = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid),
                                   physicsClientId=cid)
        pb.changeDynamics(plane, -1, **ground_dynamics(config), physicsClientId=cid)
        with tempfile.NamedTemporaryFile("w", suffix=".urdf") as fh:
            fh.write(strut_urdf(config))
            fh.flush()
            body = pb.loadURDF(fh.name, basePosition=(0, 0, config.node_radius),
                               flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        for link in (-1, 0):
            pb.changeDynamics(body, link, **node_dynamics(config), physicsClientId=cid)
        pb.setJointMotorControl2(body, 0, pb.VELOCITY_CONTROL, targetVelocity=0.0,
                                 force=config.actuator_force, physicsClientId=cid)
        for _ in range(round(0.3 / config.time_step)):  # land
            pb.stepSimulation(physicsClientId=cid)
        x0 = pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0][0]
        for _ in range(round(1.0 / config.time_step)):
            pb.stepSimulation(physicsClientId=cid)
        return pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0][0] - x0
    finally:
        pb.disconnect(cid)


def test_sliding_starts_at_the_documented_friction_coefficient():
    config = SimConfig()
    mu = config.friction
    # measured: < 1e-7 m up to tan 0.7, a solver creep of ~0.13 mm/s at 0.76-0.80,
    # 61 mm/s at 0.81 (Bullet alone, with mu 0.8 on both bodies, slid at ~0.64)
    assert abs(_slides(mu - 0.02, config)) < 1e-3  # holds just below mu
    assert _slides(mu + 0.02, config) > 0.03  # slides just above


def _tip_until_lift(sim: TensegrityPhysics):
    """Run the tipping actuation until TC-6's third node loses ground contact; returns the
    signed distance of the centre of mass to the support edge then [m] (> 0 inside)."""
    edge = D.shared_edge("TC-6", TIPPED_FACE)
    third = next(i for i in D.face("TC-6").nodes if i not in edge)
    sim.set_targets(TIPPING_TARGETS)
    t0 = sim.time
    start = support_edge_distance(sim, edge, third)
    assert start > 0.01  # starts well inside the support triangle
    while sim.time - t0 < 8.0:
        sim.step(1)
        if sim.ground_forces()[third] == 0.0:
            return support_edge_distance(sim, edge, third)
    raise AssertionError("the third node never lifted")


def test_the_third_node_lifts_when_the_centre_of_mass_crosses_the_support_edge():
    with TensegrityPhysics(SimConfig()) as sim:
        assert sim.settle(10.0)
        d = _tip_until_lift(sim)
        assert abs(d) < 1e-3, f"lift-off with the centre of mass {d * 1e3:.2f} mm from the edge"


def test_a_robot_on_two_nodes_with_its_centre_of_mass_off_the_support_line_falls():
    with TensegrityPhysics(SimConfig()) as sim:
        assert sim.settle(10.0)
        _tip_until_lift(sim)
        sim.stop()  # freeze the shape: now it rests on the two edge nodes, or it falls
        assert sim.settle(10.0)
        obs = sim.observe()
        assert len(obs.touching) == 3 and obs.face == TIPPED_FACE


@pytest.mark.slow
def test_settled_waits_for_a_slow_tip_of_gait_1():
    """The audit's case (gait 1 at actuation factor 0.85 returned at 2.86 s while a free
    run tipped at 3.64 s) on the current twin: at factor 0.87 the actuators stop at 2.76 s
    and the robot tips over a second later, at 3.84 s (a scan of 0.865-0.95: 0.865 does
    not tip, 0.95 tips while still actuating). The return phase must not start before."""
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.trial.executor import ExecutorSettings, GaitExecutor
    from tensegrity_msgs_py.phase import STOPPED_RATE
    from tensegrity_eval.trial.gait import Gait

    # the audit-era library's gait 1 (the robustness search replaced it): the case is
    # about the settle rule, not about the library
    gait = Gait(1, "TC-6", "TO-11", (0.0415, 0.0, 0.0, -0.0208, 0.0, -0.0291))
    values = {"actuation_factor": 0.87, "start_face": gait.start_face}
    # free run: actuate and never return; when do the actuators stop, when does it tip?
    with TensegrityPhysics(SimConfig(**values)) as free:
        assert free.settle(10.0)
        t0 = free.time
        free.set_targets(gait.targets())
        t_tip = t_stop = None
        while free.time - t0 < 20.0:
            free.run(0.02)
            if t_stop is None and free.time - t0 > 0.5 and np.all(
                    np.abs(free.actuator_rates()) < STOPPED_RATE):
                t_stop = free.time - t0
            if t_tip is None and set(D.face(gait.start_face).nodes) - set(free.touching_nodes()):
                t_tip = free.time - t0
        assert free.observe().face == gait.expected_face
    assert t_tip is not None and t_stop is not None and t_tip > t_stop + 0.5  # a slow tip
    with TensegrityPhysics(SimConfig(**values)) as sim:
        backend = TwinBackend(sim)
        backend.reset()
        result = GaitExecutor(backend, ExecutorSettings()).run(gait)
    (name, t_cmd, t_end), = [p for p in result.phases if p[0] == "actuate"]
    assert t_end - t_cmd > t_tip  # the return waited for the tip ...
    assert result.outcome == "success"  # ... so the gait rolls, as the free run does


def test_a_physically_impossible_parameter_set_is_refused_with_the_reason():
    with pytest.raises(SimConfigError, match="non-positive tendon rest length"):
        SimConfig(tendon_stiffness=40.0, initial_prestress=6.0).validated()
    with TensegrityPhysics(SimConfig()) as sim:
        with pytest.raises(SimConfigError, match="rest length"):
            sim.reconfigure({"tendon_stiffness": 40.0, "initial_prestress": 6.0})
        assert sim.config.tendon_stiffness == UNCERTAIN["tendon_stiffness"].value  # unchanged


@pytest.mark.slow
def test_servo_updates_at_its_own_period_whatever_the_time_step():
    from tensegrity_sim.physics import SERVO_PERIOD

    for dt in (0.004, 0.0025, 0.002, 0.001, 0.0005):
        with TensegrityPhysics(SimConfig(time_step=dt)) as sim:
            n = round(10.0 / dt)  # 10 s of steps
            due = np.flatnonzero([sim.servo_due(k) for k in range(n)])
            assert len(due) == round(10.0 / SERVO_PERIOD)  # 100 Hz on average
            times = due * dt  # each update at the first step of its period
            periods = np.floor(times / SERVO_PERIOD + 1e-9)
            assert np.array_equal(periods, np.arange(len(due)))
            assert np.all(times - periods * SERVO_PERIOD < dt - 1e-12)


def test_light_nodes_on_stiff_cables_get_a_stable_fraction_of_the_step():
    """The audit-era campaign sample 44 (5.3 g nodes, 144 N/m) blew up at 4 ms and came
    out "infeasible"; the twin now takes 4/3 ms steps there and the robot stands."""
    values = {"tendon_stiffness": 144.24, "initial_prestress": 9.013,
              "equivalent_node_mass": 0.00529, "slope": math.radians(5.78)}
    config = SimConfig(**values)
    assert config.time_step == 0.004 and config.step_size == pytest.approx(0.004 / 3)
    assert SimConfig().step_size == SimConfig().time_step  # design: one full step
    with TensegrityPhysics(config) as sim:
        assert sim.settle(10.0)
        assert sim.observe().face == "TC-6"


def test_a_blown_up_simulation_raises_instead_of_reporting_a_face():
    from tensegrity_sim.physics import PhysicsError

    with TensegrityPhysics(SimConfig()) as sim:
        sim.settle(5.0)
        # 20 m/s along each axis: 248 J, 6.7 x all the robot can supply (a 10 m/s kick, 62 J,
        # is a thrown robot: tests/test_divergence.py)
        sim.perturb(np.full((12, 3), 20.0))
        with pytest.raises(PhysicsError, match="diverged"):
            sim.step(1)
