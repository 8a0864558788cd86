"""Contact softness of the twin (issue 24, item 4): ``contact_stiffness`` 0 is today's
rigid node-ground contact (bit for bit: tests/test_mass_model.py); a positive stiffness
is a spring-damper whose static penetration under a resting node is its normal force
over k, measured on the settled robot. MuJoCo, whose contact is soft by its own time
constant, refuses the setting; a stiffness too soft to stand on is refused.
"""
from __future__ import annotations

import numpy as np
import pytest

from tensegrity_sim.config import CONTACT_REFERENCE_MASS, SimConfig, SimConfigError
from tensegrity_sim.twin import make_twin
from tensegrity_sim.physics import TensegrityPhysics


def _resting(config: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """(penetration [m], normal force [N]) of the three nodes the settled robot rests on."""
    with TensegrityPhysics(config.with_values({"slope": 0.0})) as ph:
        settled, face = ph.place("TC-6")
        assert settled and face == "TC-6"
        ph.step(1)  # a stood world finds its contacts at its first step
        touching = list(ph.observe().touching)
        assert len(touching) == 3
        return ph.config.node_radius - ph.P[touching, 2], ph.ground_forces()[touching]


def test_a_rigid_contact_lets_a_resting_node_sink_by_hundredths_of_a_millimetre():
    pen, force = _resting(SimConfig())
    assert np.all(pen < 0.03e-3)
    assert force.sum() == pytest.approx(SimConfig().total_mass * 9.81, rel=0.02)


@pytest.mark.parametrize("stiffness", [2e3, 2e4])
def test_a_soft_contact_sinks_a_resting_node_by_its_normal_force_over_the_stiffness(stiffness):
    rigid, _ = _resting(SimConfig())
    pen, force = _resting(SimConfig(contact_stiffness=stiffness))
    assert force.sum() == pytest.approx(SimConfig().total_mass * 9.81, rel=0.02)
    # the spring's F/k on top of the rigid solver's own slop
    assert pen - rigid == pytest.approx(force / stiffness, rel=0.05)


def test_the_contact_damping_is_the_ratio_times_the_critical_damping_of_a_third_of_the_robot():
    c = SimConfig(contact_stiffness=1e4, contact_damping_ratio=0.5)
    assert CONTACT_REFERENCE_MASS == pytest.approx(SimConfig().total_mass / 3)
    assert c.contact_damping == pytest.approx(2 * 0.5 * np.sqrt(1e4 * CONTACT_REFERENCE_MASS))
    assert SimConfig().contact_damping == 0.0


@pytest.mark.parametrize("values, match", [
    ({"contact_stiffness": 50.0}, "contact_stiffness 50 N/m: 0 \\(rigid\\) or at least 100"),
    ({"contact_stiffness": -1.0}, "contact_stiffness"),
    ({"contact_stiffness": 1e8}, "contact_stiffness"),
    ({"contact_damping_ratio": -0.1}, "contact_damping_ratio"),
])
def test_a_bad_contact_softness_is_refused_naming_the_field(values, match):
    with pytest.raises(SimConfigError, match=match):
        SimConfig().with_values(values)


def test_mujoco_refuses_a_soft_contact_stiffness_naming_the_option():
    with pytest.raises(SimConfigError, match="contact_stiffness 2000 N/m is not implemented on "
                       r"the mujoco engine \(MuJoCo has its own soft contact"):
        make_twin(SimConfig(physics="mujoco", contact_stiffness=2e3))


def _kicked_overshoot(zeta: float) -> float:
    """Deepest mean sink [m] of the resting face's nodes in the 0.4 s after the settled
    robot is kicked down at 5 cm/s, on a 2000 N/m contact of damping ratio ``zeta``."""
    config = SimConfig(contact_stiffness=2e3, contact_damping_ratio=zeta, slope=0.0)
    with TensegrityPhysics(config) as ph:
        ph.place("TC-6")
        ph.step(1)
        touching = list(ph.observe().touching)
        ph.perturb(np.tile([0.0, 0.0, -0.05], (12, 1)))
        deepest = 0.0
        for _ in range(100):
            ph.step(1)
            deepest = max(deepest, ph.config.node_radius - float(ph.P[touching, 2].mean()))
        return deepest


def test_a_less_damped_soft_contact_lets_a_kicked_robot_sink_deeper():
    shallow, medium, deep = (_kicked_overshoot(z) for z in (3.0, 1.0, 0.05))
    assert shallow < medium < deep
    assert deep - shallow > 0.05e-3  # 1.05 vs 0.98 mm measured
