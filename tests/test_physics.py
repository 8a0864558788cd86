"""Physics of the twin, checked against physics (tests that can fail)."""
from __future__ import annotations

import numpy as np
import pytest

from tensegrity_msgs_py.parameters import ACTUATOR_MAX_SPEED
from tensegrity_msgs_py.robot import robot_description
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.physics import TensegrityPhysics, placement_rotation
from tensegrity_sim.statics import solve_equilibrium
from tipping import TIPPED_FACE, TIPPING_TARGETS

D = robot_description()
#: Tendon force agreement between the settled twin and the static solve [N] (1.5 % of
#: F0 = 6.5 N). The twin's node contacts carry rolling-resistance moments (up to
#: rolling_friction x normal force, ~0.02 N m) that the pinned-support solve leaves out.
STATIC_TOLERANCE_N = 0.1


@pytest.fixture(scope="module")
def settled_on_tc6():
    with TensegrityPhysics(SimConfig()) as sim:
        assert sim.settle(10.0)
        yield sim


def test_at_design_parameters_the_robot_rests_on_tc6(settled_on_tc6):
    obs = settled_on_tc6.observe()
    assert obs.face == "TC-6" and obs.contact_face == "TC-6" and obs.normal_face == "TC-6"
    assert obs.touching == D.face("TC-6").nodes
    assert obs.settled


@pytest.mark.slow
def test_settled_tendon_forces_match_an_independent_static_solve(settled_on_tc6):
    sim = settled_on_tc6
    touching = sim.observe().touching
    supports = {i: sim.P[i].copy() for i in touching}
    # start the solve from the reference shape placed on the supports, not from the twin
    guess = D.nodes @ placement_rotation("TC-6").T
    guess += sim.P[list(touching)].mean(axis=0) - guess[list(touching)].mean(axis=0)
    eq = solve_equilibrium(sim.config, supports, sim.actuator_lengths(), guess, guess.mean(axis=0),
                           (sim._rope_nodes, sim._rope_corners, sim._corners))
    twin = sim.tendon_forces()
    assert np.max(np.abs(twin - eq.tendon_forces)) < STATIC_TOLERANCE_N
    assert np.max(np.abs(sim.rope_forces() - eq.rope_forces)) < STATIC_TOLERANCE_N
    # and the loads are not trivial: gravity spreads the tendon forces around F0
    assert np.ptp(eq.tendon_forces) > 0.5
    assert np.max(np.abs(sim.actuator_forces() - eq.strut_forces)) < 0.5


def _kicked(sim: TensegrityPhysics, speed: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    sim.perturb(rng.normal(scale=speed, size=(12, 3)))


def _momentum_drift(payload: str, dt: float) -> tuple[float, float, float]:
    """Relative drift of linear and angular momentum over 2 s of a spinning, drifting
    robot whose actuators reshape it, without gravity and ground; and the peak tension."""
    with TensegrityPhysics(SimConfig(payload_mode=payload, time_step=dt), ground=False) as sim:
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
def test_without_gravity_and_ground_momentum_is_conserved_while_cables_act(payload):
    """Cable and actuator forces are internal: momentum changes only by the integrator's
    first-order error, which halves with the time step (a missing or unbalanced force
    would not)."""
    dp, dl, peak = _momentum_drift(payload, 0.004)
    assert peak > 5.0  # the cables really act
    assert dp < 5e-3 and dl < 5e-3
    dp2, dl2, _ = _momentum_drift(payload, 0.002)
    assert dp2 < 0.6 * dp and dl2 < 0.6 * dl


def test_at_rest_without_gravity_momentum_stays_zero_while_actuators_reshape_the_robot():
    with TensegrityPhysics(SimConfig(), ground=False) as sim:
        sim.set_targets({"A2": 0.25, "A3": 0.16, "A6": 0.23})
        sim.run(2.0)
        p, l = sim.momentum()
        assert np.abs(sim.actuator_rates()).max() > 0.013  # it is moving
        assert np.linalg.norm(p) < 1e-6 and np.linalg.norm(l) < 1e-7


def test_a_slack_tendon_carries_exactly_zero_force():
    # nearly no prestress: the lower tendons go slack under the structure's weight
    with TensegrityPhysics(SimConfig(initial_prestress=0.05, slope=0.0)) as sim:
        sim.run(1.5)
        L0 = sim.config.tendon_rest_length
        lengths, forces = sim.tendon_lengths(), sim.tendon_forces()
        slack = lengths <= L0
        assert slack.any(), "expected at least one slack tendon"
        assert np.all(forces[slack] == 0.0)
        assert np.all(forces >= 0.0)
        assert np.any(forces[~slack] > 0.0)


def test_a_perturbed_released_structure_comes_to_rest():
    with TensegrityPhysics(SimConfig()) as sim:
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
        moving = peaks[:-1] > 1e-2 * sim.settle_energy()  # noise floor ~1e-10 J
        assert moving[0] and np.all(np.diff(peaks)[moving] < 0)
        assert peaks[-1] < sim.settle_energy()
        assert sim.settle(5.0)


def test_actuators_stay_in_156_256_mm_and_never_exceed_14_mm_per_s():
    # actuation factor 1.5 pushes the effective targets beyond the limits
    with TensegrityPhysics(SimConfig(actuation_factor=1.5)) as sim:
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
        # joint limits hold to 0.01 mm; Bullet's velocity motor is a constraint solved
        # iteratively with a 50 N force limit: when four actuators start at once the
        # structure's reaction overdrives it by up to 1.2 % for ~60 ms (measured with the
        # 1 mm rolling resistance, up to 0.8 % later when a node slips); allow 1.5 %
        assert lengths.min() >= 0.156 - 1e-5 and lengths.max() <= 0.256 + 1e-5
        assert np.abs(rates).max() <= ACTUATOR_MAX_SPEED * 1.015
        # 56 mm at 14 mm/s takes 4 s: the speed is really the servo's, not slower
        assert 3.9 <= reached <= 4.3


def test_an_actuation_that_moves_the_centre_of_mass_over_an_edge_tips_onto_that_to():
    tc = D.face("TC-6")
    with TensegrityPhysics(SimConfig()) as sim:
        assert sim.settle(10.0)
        sim.mark_origin()
        sim.set_targets(TIPPING_TARGETS)
        g = np.array(sim.config.gravity_vector)
        history = []  # (time, lifted nodes of TC-6, signed COM distance per TC-6 edge)
        t0 = sim.time
        while sim.time - t0 < 5.0:
            sim.run(0.02)
            touching = set(sim.touching_nodes())
            com = sim.center_of_mass()
            ground_com = com - g * (com[2] / g[2])  # projection along gravity onto z = 0
            dist = {}
            for a, b in tc.edges:
                third = next(i for i in tc.nodes if i not in (a, b))
                pa, pb_ = sim.P[a][:2], sim.P[b][:2]
                e = (pb_ - pa) / np.linalg.norm(pb_ - pa)
                n = np.array([-e[1], e[0]])
                if np.dot(sim.P[third][:2] - pa, n) < 0:
                    n = -n  # n points into the support triangle
                dist[(a, b)] = float(np.dot(ground_com[:2] - pa, n))
            history.append((sim.time, set(tc.nodes) - touching, dist))
        assert sim.settle(10.0)
        obs = sim.observe()
        assert obs.face == TIPPED_FACE and obs.face in D.neighbours("TC-6")
        edge = D.shared_edge("TC-6", obs.face)
        lifted = next(i for i in tc.nodes if i not in edge)
        # the node opposite the tipping edge is the one that lifted off first ...
        t_lift, first_lifted, dist = next(h for h in history if h[1])
        assert first_lifted == {lifted}
        # ... when the centre of mass had reached that edge (within 3 mm), and it
        # was inside the support triangle, beyond every edge, at the start
        assert dist[edge] < 0.003
        assert all(d > 0.0 for d in history[0][2].values())
        assert obs.travel > 0.03


def test_reset_places_the_robot_on_the_requested_face_and_it_stays():
    with TensegrityPhysics(SimConfig(slope=0.0)) as sim:
        for face in ("TC-1", "TO-5", "TO-12"):
            sim.reset(face)
            assert sim.settle(10.0)
            assert sim.observe().face == face


def test_sim_time_runs_forward_across_resets():
    with TensegrityPhysics(SimConfig()) as sim:
        sim.run(0.5)
        t = sim.time
        sim.reset("TC-6")
        assert sim.time >= t
        sim.run(0.1)
        assert sim.time > t


def test_invalid_configuration_names_the_field():
    with pytest.raises(SimConfigError, match="tendon_stiffness"):
        SimConfig(tendon_stiffness=-1.0).validated()
    with pytest.raises(SimConfigError, match="payload_mode"):
        SimConfig(payload_mode="floating").validated()
    with pytest.raises(SimConfigError, match="unknown sim parameter"):
        SimConfig().with_values({"stiffness": 1.0})
    with pytest.raises(SimConfigError, match="time_step"):
        SimConfig(time_step=0.02).validated()
