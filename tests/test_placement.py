"""Resets at the settled equilibrium: a twin keeps the settled placement of each
configuration and face, and a reused placement is the same start for the trial that
follows as a computed one (bit-identical), on a fresh twin or on one that ran before."""
from __future__ import annotations

import numpy as np
import pytest

from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import PLACEMENT_CACHE, TensegrityPhysics

SAMPLE = {"tendon_stiffness": 95.0, "equivalent_node_mass": 0.032, "slope": 0.06}
#: What the issue asks of a placed state against a long settle: node positions [m] and
#: ground forces [N].
POSITION_TOLERANCE, FORCE_TOLERANCE = 0.5e-3, 0.05


def _stroke(sim: TensegrityPhysics) -> tuple[np.ndarray, np.ndarray, float, str]:
    """A short actuation after the placement: the nodes, ground forces, travel, face."""
    sim.set_targets({ACTUATOR_NAMES[0]: ACTUATOR_REST_LENGTH + 0.02,
                     ACTUATOR_NAMES[3]: ACTUATOR_REST_LENGTH - 0.015})
    sim.run(1.0)
    return sim.P.copy(), sim.ground_forces(), sim.travel(), sim.observe().face


@pytest.mark.slow
def test_a_reused_placement_gives_the_trial_that_follows_bit_identically():
    with TensegrityPhysics(SimConfig(**SAMPLE)) as fresh:
        t = fresh.time
        fresh.place("TO-5")
        t_fresh = fresh.time - t
        want = _stroke(fresh)
    with TensegrityPhysics(SimConfig()) as reused:
        reused.run(0.3)  # it has lived: another configuration, another face, a stroke
        reused.place("TC-6")
        _stroke(reused)
        reused.reconfigure(SAMPLE)
        reused.place("TO-5")  # computed
        _stroke(reused)
        reused.place("TC-6")  # another face in between
        t0 = reused.time
        reused.reconfigure({"tendon_stiffness": 90.0})
        reused.reconfigure(SAMPLE)
        settled, face = reused.place("TO-5")  # reused
        assert reused.placements_reused == 1
        assert settled and face == "TO-5"
        assert reused.time - t0 == pytest.approx(t_fresh, abs=1e-9)  # the clock as if settled
        got = _stroke(reused)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert got[2:] == want[2:]


@pytest.mark.slow
def test_a_placement_is_reused_only_for_equal_parameters_and_the_same_face():
    with TensegrityPhysics(SimConfig()) as sim:
        sim.place("TC-6")
        sim.place("TO-5")
        sim.reconfigure({"tendon_stiffness": 101.0})
        sim.place("TC-6")
        assert sim.placements_reused == 0
        sim.place("TC-6")
        assert sim.placements_reused == 1
        sim.place("TC-6", settle_timeout=9.0)  # another settle budget: computed again
        assert sim.placements_reused == 1


@pytest.mark.slow
def test_a_placed_state_equals_a_long_settle_and_keeps_its_ground_forces():
    """The placed state, stood in a new world, is the settled equilibrium: after 1 s of
    holding still it agrees with the same twin settled 1 s longer, within 0.5 mm and
    0.05 N (the contacts are found again in the new world)."""
    with TensegrityPhysics(SimConfig(**SAMPLE)) as longer:
        longer.reset("TC-6")
        assert longer.settle(10.0)
        longer.run(1.0)
        want_p, want_f = longer.P.copy(), longer.ground_forces()
    with TensegrityPhysics(SimConfig()) as sim:
        sim.reconfigure(SAMPLE)
        sim.place("TC-6")
        sim.place("TC-6")  # the reused placement
        sim.run(1.0)
        assert sim.placements_reused == 1
        assert np.abs(sim.P - want_p).max() < POSITION_TOLERANCE
        assert np.abs(sim.ground_forces() - want_f).max() < FORCE_TOLERANCE
        assert (sim.ground_forces() > 0).sum() == 3  # standing on the face's three nodes
        assert sim.is_settled()


def test_the_twin_keeps_a_bounded_number_of_placements():
    with TensegrityPhysics(SimConfig(placement_time=0.1, settle_hold=0.05)) as sim:
        for k in range(PLACEMENT_CACHE + 1):
            sim.reconfigure({"tendon_stiffness": 90.0 + k})
            sim.place("TC-6", settle_timeout=0.2)
        assert len(sim._placements) == PLACEMENT_CACHE
        sim.reconfigure({"tendon_stiffness": 90.0})  # the oldest: gone
        sim.place("TC-6", settle_timeout=0.2)
        assert sim.placements_reused == 0
