"""The emulator's hidden robot (issue 35, item 3): a robot whose truth only the emulator
knows, drawing each trial's actuation factor and slope when it is placed, reproducibly
for its seed, and applied to the twin (its settled pose moves with the drawn slope)."""
from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from tensegrity_hw import emulator
from tensegrity_hw.hidden_robot import HiddenRobot, HiddenRobotError

TRUTH = {"tendon_stiffness": 120.0, "initial_prestress": 6.0, "equivalent_node_mass": 0.036,
         "actuation_mean": 0.9, "actuation_sd": 0.1, "slope_mean": math.radians(4.0),
         "slope_sd": math.radians(1.5), "seed": 7}


def _file(tmp_path, **over):
    import yaml

    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump({**TRUTH, **over}))
    return p


def test_each_placement_draws_a_trial_of_the_hidden_robot_the_same_for_its_seed(tmp_path):
    robot = HiddenRobot.load(_file(tmp_path))
    a, b = robot.trials(), HiddenRobot.load(_file(tmp_path)).trials()
    first = [next(a) for _ in range(200)]
    assert first[:5] == [next(b) for _ in range(5)]  # deterministic for its seed
    assert {t["tendon_stiffness"] for t in first} == {120.0}  # fixed for the robot
    f = np.array([t["actuation_factor"] for t in first])
    s = np.array([t["slope"] for t in first])
    assert len(set(f)) == 200 and f.mean() == pytest.approx(0.9, abs=0.02)
    assert f.std() == pytest.approx(0.1, rel=0.15)
    assert s.std() == pytest.approx(math.radians(1.5), rel=0.15)
    assert np.all(s >= 0)  # a slope is never negative: truncated to its range
    other = [next(HiddenRobot.load(_file(tmp_path, seed=8)).trials())]
    assert other[0] != first[0]


@pytest.mark.parametrize("over, match", [({"tendon_stiffness": -1.0}, "tendon_stiffness -1.0 is outside"),
                                         ({"actuation_sd": -0.1}, "actuation_sd must be a spread"),
                                         ({"colour": "red"}, "a mapping of")])
def test_a_bad_hidden_robot_file_is_refused_naming_the_field(tmp_path, over, match):
    with pytest.raises(HiddenRobotError, match=match):
        HiddenRobot.load(_file(tmp_path, **over))


def test_the_hidden_robot_needs_the_twin(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        emulator.main(["--hidden-robot", str(_file(tmp_path))])
    assert e.value.code == 2 and "--hidden-robot needs --twin" in capsys.readouterr().err


@pytest.mark.slow
def test_the_twin_is_the_hidden_robot_and_each_placement_its_next_trial(tmp_path):
    args = argparse.Namespace(twin=True, imu=True, hidden_robot=str(_file(tmp_path)),
                              physics="pybullet", start_face="TC-6", state_rate=50.0,
                              broken_sensor=0, seed=0, deaf_to=[], lose_first=[], wobble=False)
    physics, plant, fw = emulator._build(args)
    try:
        draws = HiddenRobot.load(args.hidden_robot).trials()
        poses = []
        for k in range(3):
            if k:
                emulator._place(args, physics, plant, fw)
            trial = next(draws)
            assert physics.config.tendon_stiffness == 120.0
            assert physics.config.slope == trial["slope"]
            assert physics.config.actuation_factor == trial["actuation_factor"]
            poses.append(physics.P.copy())
        # the drawn slopes differ, so does the settled robot on them
        assert not np.allclose(poses[0], poses[1], atol=1e-6)
    finally:
        physics.close()


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.85, 1.15])
def test_the_twins_actuators_report_what_their_position_feedback_reads(factor):
    """docs/parameters.md: an actuation factor is an error of the actuator's position
    feedback. Gait 1's command (A1 to its 256 mm stroke end, A4 and A6 to 156 mm): an
    under-delivering robot's actuators stop short and read as arrived; an over-delivering
    one's hit their end stops early and read short of the command (200 mm + 56 / 1.15
    for A1), so the firmware sees them stalled, as a real servo at its stop. A STOP then
    holds every actuator where it is (the reading is the firmware's command space)."""
    from tensegrity_hw.firmware import TwinPlant
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.twin import make_twin

    physics = make_twin(SimConfig(start_face="TC-6", actuation_factor=factor))
    try:
        plant = TwinPlant(physics)
        plant.set_targets({0: (0.256, 0.014), 3: (0.156, 0.014), 5: (0.156, 0.014)})
        plant.advance(7.0)
        read, true = np.array(plant.lengths()), np.array(physics.actuator_lengths())
        commanded = np.array([56.0, 0.0, 0.0, -44.0, 0.0, -44.0]) * 1e-3
        reached = np.clip(factor * commanded, -0.044, 0.056)  # the end stops: 156-256 mm
        assert true - 0.2 == pytest.approx(reached, abs=5e-4)
        assert read - 0.2 == pytest.approx(reached / factor, abs=6e-4)
        if factor < 1:
            assert read - 0.2 == pytest.approx(commanded, abs=6e-4)  # reads as arrived
        else:
            assert read[0] - 0.2 == pytest.approx(0.056 / factor, abs=6e-4)  # short: stalled
        held = plant.lengths()
        plant.set_targets({i: (L, 0.014) for i, L in enumerate(held)})  # STOP: hold here
        plant.advance(2.0)
        assert np.array(physics.actuator_lengths()) == pytest.approx(true, abs=5e-4)
    finally:
        physics.close()
