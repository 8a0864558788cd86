"""Physics of the twin, checked against physics (tests that can fail). The checks every
engine must pass run on each in test_physics_engines.py; these are the PyBullet twin's."""
from __future__ import annotations

import numpy as np
import pytest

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


def test_invalid_configuration_names_the_field():
    with pytest.raises(SimConfigError, match="tendon_stiffness"):
        SimConfig(tendon_stiffness=-1.0).validated()
    with pytest.raises(SimConfigError, match="payload_mode"):
        SimConfig(payload_mode="floating").validated()
    with pytest.raises(SimConfigError, match="unknown sim parameter"):
        SimConfig().with_values({"stiffness": 1.0})
    with pytest.raises(SimConfigError, match="time_step"):
        SimConfig(time_step=0.02).validated()
