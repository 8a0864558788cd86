"""Which face the robot rests on, sensed as the robot senses it (``face_sensor``).

The twin names a face by contact (the triangle whose three nodes alone touch the
ground); the hardware node names it from its IMU (the face closest to gravity in the body
frame). A soft robot sags onto five nodes: no triangle rests, so the twin calls it
infeasible, while the IMU reads its start face 13 deg off the normal and the hardware
rig runs the gait. The sim-to-sim robot 5 (k 21 N/m) showed it: its rig trials and the
bank it was calibrated against named its start face differently (docs/calibration.md).
With ``face_sensor: imu`` the twin names the face by the rule the hardware node applies,
one function for both (tensegrity_msgs_py.imu).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from conftest import run_robustness

from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.campaigns.config import CampaignConfigError, CampaignError
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files
from tensegrity_hw.firmware import TwinPlant
from tensegrity_hw.imu import face_from_accel
from tensegrity_msgs_py.imu import FACE_SENSORS, sensed_face
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.registry import ENGINE_NAMES
from tensegrity_sim.twin import make_twin

#: The sim-to-sim hidden robot 5's first trial (k 21 N/m, F0 0.73 N, m 14 g).
SOFT = {"tendon_stiffness": 20.985, "initial_prestress": 0.7278, "equivalent_node_mass": 0.01431,
        "actuation_factor": 1.008, "slope": 0.079}


@pytest.fixture(params=ENGINE_NAMES)
def physics(request) -> str:
    return request.param


def test_a_sagging_soft_robot_rests_on_no_face_by_contact_and_on_its_start_face_by_imu(physics):
    placed = {}
    for sensor in FACE_SENSORS:
        with make_twin(SimConfig(physics=physics, start_face="TC-6", face_sensor=sensor,
                                 **SOFT)) as sim:
            placed[sensor] = sim.place("TC-6")
            touching = sim.touching_nodes()
    assert placed == {"contact": (True, "none"), "imu": (True, "TC-6")}
    assert len(touching) == 5  # TC-6's nodes and two more: no single triangle rests


def test_a_robot_at_its_design_point_rests_on_the_same_face_by_either_sensor(physics):
    faces = set()
    for sensor in FACE_SENSORS:
        with make_twin(SimConfig(physics=physics, start_face="TO-5", face_sensor=sensor)) as sim:
            faces.add(sim.place("TO-5"))
    assert faces == {(True, "TO-5")}


def test_the_twins_imu_face_is_the_face_the_emulated_board_reports():
    for values in ({}, SOFT, {"slope": 0.2}):
        with make_twin(SimConfig(start_face="TC-6", face_sensor="imu", **values)) as sim:
            sim.place("TC-6")
            board = face_from_accel(TwinPlant(sim).accel())
            assert sim.observe().face == board == sensed_face(sim.P, sim.config.gravity_vector)


def test_an_unknown_face_sensor_is_refused_naming_the_choices():
    with pytest.raises(SimConfigError, match="face_sensor = .camera.: use one of contact, imu"):
        SimConfig().with_values({"face_sensor": "camera"})


@pytest.mark.parametrize("overrides, match", [
    ({"face_sensor": "camera"}, "'face_sensor'.*use one of contact, imu"),
    ({"backend": "hw", "face_sensor": "imu"},
     "'face_sensor'.*the hardware backend senses its face itself"),
])
def test_a_bad_face_sensor_in_a_campaign_config_is_refused_naming_the_field(overrides, match):
    with pytest.raises(CampaignConfigError, match=match):
        load_config("robustness", overrides=overrides)


# ---- campaigns: the sensor decides who stands, is logged, and a resume keeps to it ---------

#: Robots around the soft one: every placement on TC-6 sags onto five nodes.
SOFT_CAMPAIGN = {"samples": 3, "gaits": [1], "workers": 1, "parameters": {
    "tendon_stiffness": {"mean": 21.0, "std": 1.0},
    "initial_prestress": {"mean": 0.73, "std": 0.03},
    "equivalent_node_mass": {"mean": 0.0143, "std": 0.0005},
    "actuation_factor": {"mean": 1.0, "std": 0.05},
    "slope": {"mean": 0.079, "std": 0.002}}}


def _run(out: Path, engine: str = "local", **overrides) -> Path:
    return run_robustness(out, engine, {**SOFT_CAMPAIGN, **overrides})


@pytest.fixture(scope="module")
def soft_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("face_sensor")
    return {s: _run(base / s, face_sensor=s) for s in FACE_SENSORS}


def _outcomes(out: Path) -> dict[str, str]:
    return {o.record.trial_id: o.record.outcome for o in load_outcomes(out / "trials")}


@pytest.mark.slow
def test_the_soft_robots_are_infeasible_by_contact_and_run_their_gait_by_imu(soft_runs):
    contact, imu = (_outcomes(soft_runs[s]) for s in FACE_SENSORS)
    assert sorted(contact) == sorted(imu) and len(contact) == 3
    assert set(contact.values()) == {"infeasible"}
    assert "infeasible" not in set(imu.values())


@pytest.mark.slow
def test_every_twin_trial_log_records_its_face_sensor(soft_runs):
    for sensor, out in soft_runs.items():
        for p in trial_files(out / "trials"):
            assert read_trial_metadata(p)[1]["face_sensor"] == sensor


@pytest.mark.slow
def test_a_resume_with_another_face_sensor_is_refused_and_keeps_the_logs(soft_runs, tmp_path):
    import shutil

    out = tmp_path / "resume"
    shutil.copytree(soft_runs["imu"], out)
    with pytest.raises(CampaignError, match="named its faces by imu, not contact: use another --out"):
        _run(out, face_sensor="contact")
    assert len(trial_files(out / "trials")) == 3


@pytest.mark.ros
@pytest.mark.slow
def test_the_imu_face_sensor_reaches_the_sim_node_through_the_graph(soft_runs, tmp_path):
    graph = _run(tmp_path / "graph", "graph", face_sensor="imu")
    assert (graph / "results.csv").read_bytes() == (soft_runs["imu"] / "results.csv").read_bytes()
    assert _outcomes(graph) == _outcomes(soft_runs["imu"])


# ---- calibration: the bank names its faces as the robot does ---------------------------------

def _trials(backend: str, sensor: str | None, n: int = 2) -> list:
    from types import SimpleNamespace

    extra = {} if sensor is None else {"face_sensor": sensor}
    return [SimpleNamespace(record=SimpleNamespace(backend=backend), extra=extra)] * n


def test_a_robots_trials_against_a_contact_bank_are_flagged_and_against_an_imu_bank_are_not():
    from tensegrity_eval.calibration.run import face_sensing

    sensor, note = face_sensing(_trials("hw", None), _trials("sim", None))  # logs before the option
    assert sensor == "contact" and "run the bank with `face_sensor: imu`" in note
    assert face_sensing(_trials("hw", None), _trials("sim", "imu")) == ("imu", None)


@pytest.mark.parametrize("experiment, bank, match", [
    (("hw", None), [("sim", "imu"), ("sim", "contact")], "name their faces by contact and imu"),
    (("sim", "contact"), [("sim", "imu")], "twin trials name their faces by contact, the bank's by imu"),
])
def test_a_calibration_that_would_compare_two_face_sensors_is_refused(experiment, bank, match):
    from tensegrity_eval.calibration.model import CalibrationError
    from tensegrity_eval.calibration.run import face_sensing

    with pytest.raises(CalibrationError, match=match):
        face_sensing(_trials(*experiment), [t for b in bank for t in _trials(*b)])
