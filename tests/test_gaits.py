"""The gait library (searched in the twin) and the gait executor."""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from tensegrity_msgs_py.robot import robot_description
from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_eval.trial.executor import ExecutorSettings, GaitExecutor
from tensegrity_eval.trial.gait import Gait, GaitError, GaitLibrary, default_library_path
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics

D = robot_description()
LIB = GaitLibrary.load(default_library_path())


@pytest.fixture(scope="module")
def twin():
    with TensegrityPhysics(SimConfig()) as ph:
        yield TwinBackend(ph)


def run(twin: TwinBackend, gait: Gait, **params):
    twin.configure({"start_face": gait.start_face, **params})
    twin.reset()
    return GaitExecutor(twin, ExecutorSettings()).run(gait)


def test_library_keeps_the_papers_18_ids_and_says_which_it_lacks():
    missing = [i for m in LIB.provenance.get("missing", []) for i in m["gait_ids"]]
    assert sorted([g.gait_id for g in LIB.gaits] + missing) == list(range(1, 19))
    for g in LIB.gaits:
        canonical = "TC-6" if g.gait_id <= 9 else "TO-5"
        assert g.start_face == canonical
        assert g.expected_face in D.neighbours(canonical)
        assert g.expected_face[:2] == ("TO" if g.gait_id <= 9 else "TC")
        family = (g.gait_id - 1) % 9 // 3  # 0, 1, 2 -> 3, 4, 5 actuators
        assert g.n_actuators == 3 + family
        assert g.scale == pytest.approx((1.0, 0.8, 0.6)[(g.gait_id - 1) % 3])


def test_each_scaled_gait_is_exactly_the_scaled_base():
    for g in LIB.gaits:
        base = LIB.get(g.base_id)
        assert base.scale == 1.0 and base.base_id == base.gait_id
        assert g.delta == tuple(d * g.scale for d in base.delta)
        assert g.expected_face == base.expected_face


def test_library_records_its_provenance():
    p = LIB.provenance
    assert p["settings"]["seed"] and p["code_version"] and p["method"].startswith("racing")
    assert len(p["base_gaits"]) + len(p.get("missing", [])) == 6
    for b in p["base_gaits"]:  # searched and independently evaluated
        assert b["search_samples"] >= 24 and b["evaluation"]["trials"] >= 40
        # every used actuator matters (the necessity rule), as checked by the search
        assert b["necessity"] and "inert" not in b["necessity"]


BASES = [g for g in LIB.gaits if g.scale == 1.0]


@pytest.mark.parametrize("gait", BASES, ids=lambda g: f"gait{g.gait_id}")
@pytest.mark.slow
def test_base_gait_succeeds_from_its_canonical_face_and_two_symmetric_faces(twin, gait):
    kind = gait.start_face[:2]
    others = [f for f in D.face_names(kind) if f != gait.start_face]
    for face in [gait.start_face, others[0], others[-1]]:
        g = gait.mapped_to(face) if face != gait.start_face else gait
        r = run(twin, g)
        assert r.outcome == "success", f"from {face}: {r.reason}"
        assert r.final_face == g.expected_face and r.travel > 0.02


def test_a_phase_timeout_ends_the_trial_with_its_reason(twin):
    g = BASES[0]
    twin.configure({"start_face": g.start_face})
    twin.reset()
    r = GaitExecutor(twin, ExecutorSettings(settle_timeout=0.05)).run(g)
    assert r.outcome == "timeout" and not r.success
    assert "phase actuate timed out" in r.reason


def test_an_invalid_command_is_rejected_before_it_reaches_the_robot(twin):
    bad = object.__new__(Gait)  # bypasses Gait validation, as a corrupted library entry would
    for f, v in dataclasses.asdict(BASES[0]).items():
        object.__setattr__(bad, f, v)
    object.__setattr__(bad, "delta", (0.1, 0, 0, 0, 0, 0))  # 300 mm
    lengths_before = twin.actuator_state().lengths
    r = GaitExecutor(twin, ExecutorSettings()).run(bad)
    assert r.outcome == "rejected" and "outside the mechanical range" in r.reason
    assert twin.actuator_state().lengths == lengths_before


def test_gait_validation_names_the_problem():
    with pytest.raises(GaitError, match="not adjacent"):
        Gait(1, "TC-6", "TO-5", (0.0,) * 6)
    with pytest.raises(GaitError, match="outside 156-256 mm"):
        Gait(1, "TC-6", "TO-11", (0.06, 0, 0, 0, 0, 0))


@pytest.mark.slow
def test_gaits_list_prints_the_table():
    out = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "gaits", "list"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if line[:3].strip().isdigit()]
    assert len(rows) == len(LIB.gaits) == 15  # ids 16-18: no 5-actuator TO->TC gait
    assert "A1 [mm]" in out.stdout and "TC-TO" in out.stdout and "TO-TC" in out.stdout
