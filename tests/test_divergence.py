"""What the twin calls diverged (issue 34, item 3; docs/simulation.md "Divergence: what
the twin calls diverged"), on both engines.

* The runtime check (``Physics.divergence``): a violent but physical event -- the
  99 000 N/m robot snapping onto its payload box at the start of its placement, a robot
  thrown at 17 m/s -- is not a divergence, though it has more than the old fixed 10 J;
  a true blow-up is: a step beyond the cables' stability limit, a NaN in the state, more
  energy than the robot can supply, a body at PyBullet's velocity clamp.
* The a-priori check (``step_stability``): its verdict just inside and just outside
  the limit, and the limit against what the engines do at 0.95 and 1.05 times it.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tensegrity_sim.registry import ENGINE_NAMES
from tensegrity_sim.config import SimConfig
from tensegrity_sim.divergence import (DIVERGED_MARGIN, energy_scale, largest_stable_step,
                                       top_eigenvalue)
from tensegrity_sim.engine import PhysicsError, step_stability
from tensegrity_sim.twin import make_twin

#: The old fixed bound [J], which the attack's physical events exceeded.
OLD_LIMIT = 10.0


@pytest.fixture(params=ENGINE_NAMES)
def physics(request) -> str:
    return request.param


def _forced_step(monkeypatch, factor: float) -> None:
    """Every twin built from now on takes ``factor`` x its cables' stability limit as its
    step (instead of SimConfig.step_size, which keeps below it)."""
    monkeypatch.setattr(SimConfig, "step_size",
                        property(lambda c: factor * largest_stable_step(c)))


# ---- the a-priori check: step_stability ---------------------------------------------------

def test_the_design_robots_limit_is_8_2_ms_set_by_the_payload_box_on_both_engines(physics):
    config = SimConfig(physics=physics)
    assert largest_stable_step(config) == pytest.approx(8.185e-3, rel=2e-3)
    # without the box the nodes set it: twice as long
    assert largest_stable_step(config.with_values({"payload_mode": "lumped"})) == pytest.approx(
        17.58e-3, rel=2e-3)
    assert step_stability(config) is None  # the twin's 4 ms


def test_undamped_cables_are_stable_while_omega_max_times_the_step_is_below_2():
    config = SimConfig(cable_damping_ratio=0.0)
    omega = math.sqrt(top_eigenvalue(config))
    assert largest_stable_step(config) == pytest.approx(2.0 / omega, rel=2e-3)
    # damping shortens it (the explicit damper adds 2 h c/k lambda to lambda h^2)
    assert largest_stable_step(SimConfig()) < 2.0 / math.sqrt(top_eigenvalue(SimConfig()))


@pytest.mark.parametrize("values, limit_ms", [
    ({}, 8.185),
    ({"tendon_stiffness": 99000.0}, 0.2655),
    ({"tendon_stiffness": 2215.0, "initial_prestress": 1.78, "equivalent_node_mass": 0.4339}, 1.815),
])
def test_step_stability_is_none_inside_the_limit_and_names_it_near_and_beyond_it(physics, values,
                                                                                  limit_ms):
    config = SimConfig(physics=physics, **values)
    limit = largest_stable_step(config)
    assert limit == pytest.approx(limit_ms * 1e-3, rel=3e-3)
    # the verdict keeps 5 % from the limit: the limit's accuracy on the engines
    assert step_stability(config, 0.94 * limit) is None
    near = step_stability(config, 0.96 * limit)
    assert near is not None and "within 5 % of the cables' stability limit" in near
    why = step_stability(config, 1.01 * limit)
    assert why is not None and "\n" not in why
    assert f"tendon_stiffness {config.tendon_stiffness:.6g} N/m" in why
    assert f"{1.01 * limit * 1e3:.4g} ms step is beyond the cables' stability limit " \
           f"{limit * 1e3:.3g} ms on {physics}" in why


def test_the_twins_own_step_is_judged_by_default():
    # 99 000 N/m: the twin takes 4 ms / 17 = 0.235 ms, inside the 0.266 ms limit; at 4 ms
    # it would be 15 times beyond it
    stiff = SimConfig(tendon_stiffness=99000.0)
    assert stiff.step_size == pytest.approx(0.004 / 17)
    assert step_stability(stiff) is None
    assert "beyond the cables' stability limit 0.266 ms" in step_stability(stiff, 0.004)
    # a 434 g-node sample on 2215 N/m cables: its nodes keep the twin at 4 ms, its 151.6 g
    # box on 2215 N/m ropes is stable only below 1.8 ms (step_size does not see the box)
    heavy = SimConfig(tendon_stiffness=2215.0, initial_prestress=1.78,
                      equivalent_node_mass=0.4339)
    assert heavy.step_size == 0.004
    assert "the 4 ms step is beyond the cables' stability limit 1.82 ms" in step_stability(heavy)


def test_step_stability_builds_no_world_and_takes_milliseconds(monkeypatch):
    from tensegrity_sim.mujoco_physics import MuJoCoPhysics
    from tensegrity_sim.physics import TensegrityPhysics

    def no_world(*a, **k):
        raise AssertionError("step_stability built a physics world")

    for engine in (TensegrityPhysics, MuJoCoPhysics):
        monkeypatch.setattr(engine, "__init__", no_world)
    config = SimConfig(tendon_stiffness=5000.0)
    t0 = time.perf_counter()
    for _ in range(5):
        step_stability(config)
    assert (time.perf_counter() - t0) / 5 < 0.2  # ~12 ms measured


def test_step_stability_refuses_a_step_that_is_not_a_positive_number():
    with pytest.raises(ValueError, match="positive"):
        step_stability(SimConfig(), 0.0)


@pytest.mark.parametrize("values", [{}, {"payload_mode": "lumped", "tendon_stiffness": 3000.0}],
                         ids=["design (box mode)", "lumped, 3000 N/m (node mode)"])
def test_the_engines_settle_at_095_times_the_limit_and_oscillate_at_105(physics, values,
                                                                        monkeypatch):
    """The limit is the engines' own: at 0.95 x the robot comes to rest, at 1.05 x its
    stiffest mode grows until the tension-only cables saturate it (or MuJoCo blows up)."""
    from tensegrity_sim.engine import Physics

    monkeypatch.setattr(Physics, "_check_diverged", lambda self: None)  # watch, do not stop
    late = {}
    for factor in (0.95, 1.05):
        _forced_step(monkeypatch, factor)
        try:
            with make_twin(SimConfig(physics=physics, **values)) as sim:
                sim.run(3.0)
                peak = 0.0
                for _ in range(10):
                    sim.run(0.1)
                    peak = max(peak, sim.motion_energy())
                late[factor] = peak
        except PhysicsError:  # MuJoCo's reset of a blown-up state
            late[factor] = math.inf
    assert late[0.95] < 1e-6
    assert late[1.05] > 0.05


# ---- the runtime check: violent physical events are not divergences ------------------------

def test_the_energy_scale_of_the_design_robot_is_37_J_and_grows_with_its_mass():
    design = SimConfig()
    # tendons 24 x F0^2 / 2k, ropes 24 x k (78-85 mm - 60 mm)^2 / 2, six actuators 50 N over
    # 100 mm, 565.6 g falling by the 256 mm robot's extent (286 mm) and a node (20 mm)
    assert energy_scale(design) == pytest.approx(4.87 + 0.59 + 30.0 + 1.70, abs=0.02)
    heavy = design.with_values({"equivalent_node_mass": 0.97})  # the attack's 11.8 kg robot
    assert energy_scale(heavy) - energy_scale(design) == pytest.approx(
        12 * (0.97 - 0.0345) * 9.81 * (0.2236 * 1.28 + 0.02), rel=1e-3)


@pytest.mark.slow
def test_the_99000_N_per_m_robot_snapping_at_placement_is_not_a_divergence(physics):
    """Its payload ropes, 20 mm beyond their 60 mm rest length in the reference shape,
    pull 1980 N each: the robot snaps onto its box within a step (475 J stored). More
    than 10 J of motion, all of it physical: the energy comes from the ropes, and it is
    damped out."""
    from tensegrity_sim.engine import Physics

    seen: list[float] = []
    check = Physics._check_diverged

    def watching(self):
        seen.append(self.kinetic_energy())
        check(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Physics, "_check_diverged", watching)
        # built at it: its placement (gravity ramped up over 2 s) starts with the snap
        with make_twin(SimConfig(physics=physics, tendon_stiffness=99000.0)) as sim:
            assert sim.dt == pytest.approx(0.004 / 17)
            sim.run(0.5)
            assert sim.divergence() is None
    snap_energy = max(seen[:50])
    assert snap_energy > OLD_LIMIT  # what the fixed bound called a divergence
    assert snap_energy < DIVERGED_MARGIN * energy_scale(SimConfig(tendon_stiffness=99000.0))
    assert max(seen[-100:]) < 1e-2 * snap_energy  # and it dies away


def test_a_robot_thrown_at_17_m_per_s_is_not_a_divergence(physics):
    with make_twin(SimConfig(physics=physics)) as sim:
        sim.settle(5.0)
        sim.perturb(np.full((12, 3), 10.0))  # 62 J: 6 times the old bound, 0.8 of the scale
        sim.step(1)
        assert sim.kinetic_energy() > 5 * OLD_LIMIT
        assert sim.divergence() is None
        sim.run(1.0)  # it flies, lands and rolls


# ---- the runtime check: true blow-ups are ----------------------------------------------------

def test_a_step_twice_the_stability_limit_raises_within_a_second(physics, monkeypatch):
    _forced_step(monkeypatch, 2.0)
    with pytest.raises(PhysicsError, match="diverged"):
        with make_twin(SimConfig(physics=physics, tendon_stiffness=2000.0, placement_time=0.5)
                       ) as sim:
            sim.run(0.5)


def test_a_nan_in_the_state_raises(physics):
    with make_twin(SimConfig(physics=physics)) as sim:
        sim.settle(2.0)
        v = np.zeros((12, 3))
        v[4] = np.nan
        sim.perturb(v)
        with pytest.raises(PhysicsError, match="diverged .*(non-finite|bad)"):
            sim.step(1)


def test_more_energy_than_the_robot_can_supply_raises(physics):
    with make_twin(SimConfig(physics=physics)) as sim:
        sim.settle(2.0)
        sim.perturb(np.full((12, 3), 20.0))  # 248 J: 6.7 x the 37 J it can supply
        with pytest.raises(PhysicsError, match="diverged .*kinetic energy"):
            sim.step(1)


def test_a_box_at_bullets_velocity_clamp_raises(monkeypatch):
    """At 1.05 x the limit PyBullet's box mode saturates at Bullet's 100 rad/s clamp with
    under 1 J of motion: no energy bound sees it, the clamp does."""
    _forced_step(monkeypatch, 1.05)
    with pytest.raises(PhysicsError, match="box turns at .* Bullet's clamp"):
        with make_twin(SimConfig(physics="pybullet")) as sim:
            sim.run(4.0)


def test_a_campaign_says_before_it_runs_which_trials_put_the_step_beyond_the_limit():
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.campaign import warn_unstable

    said: list[str] = []
    wide = load_config("robustness", overrides={
        "std_factor": 10, "actuation": "per_actuator", "stroke_end": "uncertain",
        "samples": 10, "gaits": [1]})
    warn_unstable(wide, said.append)
    assert len(said) == 1 and said[0].startswith("WARNING: "), said
    flagged = int(said[0].split()[1])
    assert 0 < flagged <= 10 and "of 10 planned trial(s)" in said[0], said
    assert "beyond the cables' stability limit" in said[0]


def test_a_campaign_at_the_shipped_uncertainty_says_nothing_of_its_step():
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.campaign import warn_unstable

    said: list[str] = []
    warn_unstable(load_config("robustness", overrides={"samples": 10, "gaits": [1]}),
                  said.append)
    assert said == []
