"""The physics checks that every engine behind the seam must pass (issue 23, item 3).

Each test builds its twin with :func:`tensegrity_sim.engine.make_twin` and runs once per
engine (PyBullet, the default, and MuJoCo), asserting the same physical effect; where an
engine needs another tolerance the constant says why. The PyBullet-only internals (its
URDF, its contact combination rules) are tested in test_physics.py / test_twin_fidelity.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tensegrity_msgs_py.robot import robot_description
from tensegrity_sim.registry import ENGINE_NAMES
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.engine import PhysicsError, placement_rotation
from tensegrity_sim.twin import make_twin
from tensegrity_sim.statics import solve_equilibrium
from tipping import TIPPED_FACE, TIPPING_TARGETS, support_edge_distance

D = robot_description()

#: Tendon force agreement with the pinned-support static solve [N]. PyBullet: 0.1 N
#: (rolling-resistance moments at the contacts, which the solve leaves out). MuJoCo:
#: the same bound; its soft contacts let the supports sink ~0.3 mm, which the solve
#: takes from the twin's own node positions.
STATIC_TOLERANCE_N = {"pybullet": 0.1, "mujoco": 0.1}
#: Distance of the centre of mass from the support edge when the third node lifts [m].
#: PyBullet's rigid contact releases the node at the edge (measured 0.9 mm past it).
#: MuJoCo's soft contact carries the node sunk ~0.3 mm into the ground; its force falls
#: to 0 as the structure starts to turn, a little before the edge (measured 1.2 mm).
LIFT_TOLERANCE_M = {"pybullet": 1e-3, "mujoco": 2e-3}


@pytest.fixture(params=ENGINE_NAMES)
def physics(request) -> str:
    return request.param


def _twin(physics: str, **values):
    return make_twin(SimConfig(physics=physics, **values))


@pytest.mark.slow
def test_at_design_parameters_each_engine_rests_on_tc6_with_tendon_forces_of_the_static_solve(physics):
    with _twin(physics) as sim:
        assert sim.settle(10.0)
        obs = sim.observe()
        assert obs.face == "TC-6" and obs.touching == D.face("TC-6").nodes and obs.settled
        touching = obs.touching
        supports = {i: sim.P[i].copy() for i in touching}
        guess = D.nodes @ placement_rotation("TC-6").T
        guess += sim.P[list(touching)].mean(axis=0) - guess[list(touching)].mean(axis=0)
        eq = solve_equilibrium(sim.config, supports, sim.actuator_lengths(), guess,
                               guess.mean(axis=0), (sim._rope_nodes, sim._rope_corners,
                                                    sim._corners))
        tol = STATIC_TOLERANCE_N[physics]
        assert np.max(np.abs(sim.tendon_forces() - eq.tendon_forces)) < tol
        assert np.max(np.abs(sim.rope_forces() - eq.rope_forces)) < tol
        assert np.ptp(eq.tendon_forces) > 0.5  # gravity spreads them: not a trivial check


@pytest.mark.parametrize("node_mass", [0.010, 0.060])
def test_the_ground_carries_the_whole_weight_on_each_engine(physics, node_mass):
    with _twin(physics) as sim:  # one reused twin, reconfigured
        sim.reconfigure({"equivalent_node_mass": node_mass})
        sim.reset("TC-6")
        assert sim.settle(10.0)
        sim.step(1)
        c = sim.config
        weight = (12 * node_mass + c.payload_mass) * c.gravity * math.cos(c.slope)
        assert sim.ground_forces().sum() == pytest.approx(weight, rel=0.01)


def test_the_third_node_lifts_when_the_centre_of_mass_crosses_the_support_edge(physics):
    edge = D.shared_edge("TC-6", TIPPED_FACE)
    third = next(i for i in D.face("TC-6").nodes if i not in edge)
    with _twin(physics) as sim:
        assert sim.settle(10.0)
        sim.set_targets(TIPPING_TARGETS)
        t0 = sim.time
        assert support_edge_distance(sim, edge, third) > 0.01
        d = None
        while sim.time - t0 < 8.0:
            sim.step(1)
            if sim.ground_forces()[third] == 0.0:
                d = support_edge_distance(sim, edge, third)
                break
        assert d is not None, "the third node never lifted"
        assert abs(d) < LIFT_TOLERANCE_M[physics], f"lift with the COM {d * 1e3:.2f} mm off"
        assert sim.settle(10.0)
        assert sim.observe().face == TIPPED_FACE


@pytest.mark.slow
def test_a_reused_placement_gives_the_next_actuation_bit_identically(physics):
    sample = {"tendon_stiffness": 80.0, "slope": math.radians(4.0)}
    with _twin(physics, **sample) as fresh:
        fresh.place("TC-6")
        fresh.set_targets(TIPPING_TARGETS)
        fresh.run(1.0)
        want = fresh.P.copy()
    with _twin(physics) as reused:
        reused.place("TO-5")  # it has run other configurations and faces
        reused.reconfigure(sample)
        reused.place("TC-6")
        reused.reconfigure({"tendon_stiffness": 100.0})
        reused.place("TC-6")
        reused.reconfigure(sample)
        reused.place("TC-6")  # from the cache
        assert reused.placements_reused == 1
        reused.set_targets(TIPPING_TARGETS)
        reused.run(1.0)
        assert np.array_equal(reused.P, want)


def test_a_blown_up_simulation_raises_instead_of_reporting_a_face(physics):
    with _twin(physics) as sim:
        sim.settle(5.0)
        # 20 m/s along each axis: 248 J, 6.7 x all the robot can supply (a 10 m/s kick, 62 J,
        # is a thrown robot: tests/test_divergence.py)
        sim.perturb(np.full((12, 3), 20.0))
        with pytest.raises(PhysicsError, match="diverged"):
            sim.step(1)


def test_a_settled_robot_is_quiet_and_a_kicked_one_is_not(physics):
    with _twin(physics) as sim:
        assert sim.settle(10.0)
        assert sim.is_settled()
        sim.perturb(np.random.default_rng(2).normal(scale=0.05, size=(12, 3)))
        sim.step(1)
        assert not sim.is_settled()
        assert sim.settle(10.0)


def test_the_engine_is_chosen_at_start(physics):
    other = next(e for e in ENGINE_NAMES if e != physics)
    with _twin(physics) as sim:
        assert sim.config.physics == physics
        with pytest.raises(SimConfigError, match="physics is chosen at start"):
            sim.reconfigure({"physics": other})


def test_an_unknown_engine_is_refused_with_the_choices():
    with pytest.raises(SimConfigError, match="physics.*pybullet.*mujoco"):
        make_twin(SimConfig(physics="ode"))


def test_mujoco_sliding_starts_at_the_documented_friction_coefficient():
    """One strut on a plane tilted to atan(mu -+ 0.02), its axis along the slope so it
    cannot roll, with the MuJoCo model's own contact attributes."""
    import mujoco

    from tensegrity_sim.mujoco_physics import contact_attributes, option_attributes

    config = SimConfig(physics="mujoco")

    def slides(tan_theta: float) -> float:
        th = math.atan(tan_theta)
        g = config.gravity
        r, m = config.node_radius, config.node_body_mass
        xml = f"""<mujoco><option {option_attributes(config)}/>
          <worldbody><geom type="plane" size="0 0 1" {contact_attributes(config)}/>
          <body pos="0 0 {r}"><freejoint/><geom type="sphere" size="{r}" mass="{m}"
          {contact_attributes(config)}/><body pos="0.2 0 0"><geom type="sphere" size="{r}"
          mass="{m}" {contact_attributes(config)}/></body></body></worldbody></mujoco>"""
        model = mujoco.MjModel.from_xml_string(xml)
        model.opt.gravity[:] = (g * math.sin(th), 0.0, -g * math.cos(th))
        data = mujoco.MjData(model)
        mujoco.mj_step(model, data, round(0.3 / model.opt.timestep))
        x0 = data.qpos[0]
        mujoco.mj_step(model, data, round(1.0 / model.opt.timestep))
        return float(data.qpos[0] - x0)

    mu = config.friction
    assert abs(slides(mu - 0.02)) < 1e-3
    assert slides(mu + 0.02) > 0.03


# ---- conservation, slack cables, damping, the servo's limits, placing -----------------------
#: Relative momentum drift over 2 s at 4 ms without gravity and ground (integrator error
#: only: it must shrink with the step). Both engines integrate with semi-implicit Euler:
#: < 5e-3. (MuJoCo's ``implicitfast`` drifted 0.23: it treats the cables' damping
#: implicitly, which does not conserve momentum; mujoco_physics.INTEGRATOR.)
MOMENTUM_DRIFT = {"pybullet": 5e-3, "mujoco": 5e-3}
#: Force a slack cable may carry [N]. PyBullet: exactly 0 (the twin's cable law). MuJoCo
#: has no tension-only damper: a slack tendon's damping c dL/dt still acts (a few mN at
#: the cable speeds of a settling robot; docs/simulation.md, "The MuJoCo engine").
SLACK_FORCE_N = {"pybullet": 0.0, "mujoco": 0.02}
#: Servo speed overshoot allowed. PyBullet's velocity motor is a constraint solved
#: iteratively with a 50 N force limit: when four actuators start at once the structure's
#: reaction overdrives it by up to 1.2 % for ~60 ms. MuJoCo's servo follows its reference
#: through a stiff equality constraint (0.02 mm lag): the same bound holds.
SPEED_OVERSHOOT = {"pybullet": 1.015, "mujoco": 1.015}


def _kicked(sim, speed: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    sim.perturb(rng.normal(scale=speed, size=(12, 3)))


def _momentum_drift(physics: str, payload: str, dt: float) -> tuple[float, float, float]:
    """Relative drift of linear and angular momentum over 2 s of a spinning, drifting
    robot whose actuators reshape it, without gravity and ground; and the peak tension."""
    step = {"mujoco_time_step": dt} if physics == "mujoco" else {"time_step": dt}
    with make_twin(SimConfig(physics=physics, payload_mode=payload, **step),
                   ground=False) as sim:
        c = sim.center_of_mass()
        sim.perturb(np.array([0.02, 0.01, -0.03]) + np.cross([0.3, -0.5, 0.8], sim.P - c))
        sim.set_targets({"A1": 0.25, "A4": 0.16, "A5": 0.22})  # actuators are internal too
        sim.step(1)  # PyBullet reports the kicked link velocities after one step
        p0, l0 = sim.momentum()
        peak = 0.0
        for _ in range(20):
            sim.run(0.1)
            peak = max(peak, float(sim.tendon_forces().max()))
        p, l = sim.momentum()
        return (float(np.linalg.norm(p - p0) / np.linalg.norm(p0)),
                float(np.linalg.norm(l - l0) / np.linalg.norm(l0)), peak)


@pytest.mark.parametrize("payload", ["body", "lumped"])
def test_without_gravity_and_ground_momentum_is_conserved_while_cables_act(physics, payload):
    """Cable and actuator forces are internal: momentum changes only by the integrator's
    error, which shrinks with the time step (a missing or unbalanced force would not)."""
    dp, dl, peak = _momentum_drift(physics, payload, 0.004)
    assert peak > 5.0  # the cables really act
    assert dp < MOMENTUM_DRIFT[physics] and dl < MOMENTUM_DRIFT[physics]
    dp2, dl2, _ = _momentum_drift(physics, payload, 0.002)
    assert dp2 <= max(0.6 * dp, 1e-9) and dl2 <= max(0.6 * dl, 1e-9)


def test_at_rest_without_gravity_momentum_stays_zero_while_actuators_reshape_the_robot(physics):
    with make_twin(SimConfig(physics=physics), ground=False) as sim:
        sim.set_targets({"A2": 0.25, "A3": 0.16, "A6": 0.23})
        sim.run(2.0)
        p, l = sim.momentum()
        assert np.abs(sim.actuator_rates()).max() > 0.013  # it is moving
        assert np.linalg.norm(p) < 1e-6 and np.linalg.norm(l) < 1e-7


def test_a_slack_tendon_carries_no_spring_force(physics):
    # nearly no prestress: the lower tendons go slack under the structure's weight
    with _twin(physics, initial_prestress=0.05, slope=0.0) as sim:
        sim.run(1.5)
        L0 = sim.config.tendon_rest_length
        lengths, forces = sim.tendon_lengths(), sim.tendon_forces()
        slack = lengths <= L0
        assert slack.any(), "expected at least one slack tendon"
        assert np.all(np.abs(forces[slack]) <= SLACK_FORCE_N[physics])
        assert np.all(forces >= -SLACK_FORCE_N[physics])
        assert np.any(forces[~slack] > 0.0)


def test_a_perturbed_released_structure_comes_to_rest(physics):
    with _twin(physics) as sim:
        assert sim.settle(10.0)
        _kicked(sim, 0.15, seed=2)
        energies = []
        for _ in range(60):
            sim.run(0.1)
            energies.append(sim.kinetic_energy())
        energies = np.array(energies)
        assert energies[:3].max() > 2e-4  # the kick was real
        assert energies[-10:].max() < 0.01 * energies[:3].max()
        # the envelope decays: each second's peak is below the previous second's until
        # it reaches the numerical noise floor, far below the "settled" bound
        peaks = energies.reshape(6, 10).max(axis=1)
        moving = peaks[:-1] > 1e-2 * sim.settle_energy()
        assert moving[0] and np.all(np.diff(peaks)[moving] < 0)
        assert peaks[-1] < sim.settle_energy()
        assert sim.settle(5.0)


def test_actuators_stay_in_156_256_mm_and_never_exceed_14_mm_per_s(physics):
    from tensegrity_msgs_py.parameters import ACTUATOR_MAX_SPEED

    # actuation factor 1.5 pushes the effective targets beyond the limits
    with _twin(physics, actuation_factor=1.5) as sim:
        assert sim.settle(10.0)
        eff = sim.set_targets({"A1": 0.256, "A2": 0.156, "A3": 0.25, "A5": 0.17})
        assert eff.max() == 0.256 and eff.min() == 0.156
        lengths, rates = [], []
        t0 = sim.time
        reached = None
        while sim.time - t0 < 6.0:
            sim.step(1)
            lengths.append(sim.actuator_lengths())
            rates.append(sim.actuator_rates())
            if reached is None and lengths[-1][0] >= 0.256 - 1e-4:
                reached = sim.time - t0
        lengths, rates = np.array(lengths), np.array(rates)
        assert lengths.min() >= 0.156 - 1e-5 and lengths.max() <= 0.256 + 1e-5
        assert np.abs(rates).max() <= ACTUATOR_MAX_SPEED * SPEED_OVERSHOOT[physics]
        # 56 mm at 14 mm/s takes 4 s: the speed is really the servo's, not slower
        assert reached is not None and 3.9 <= reached <= 4.3


def test_reset_places_the_robot_on_the_requested_face_and_it_stays(physics):
    with _twin(physics, slope=0.0) as sim:
        for face in ("TC-1", "TO-5", "TO-12"):
            sim.reset(face)
            assert sim.settle(10.0)
            assert sim.observe().face == face


def test_sim_time_runs_forward_across_resets(physics):
    with _twin(physics) as sim:
        sim.run(0.5)
        t = sim.time
        sim.reset("TC-6")
        assert sim.time >= t
        sim.run(0.1)
        assert sim.time > t
