"""`tensegrity-eval smoke` -- what `make run` prints today."""
from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_smoke_run_tips_the_robot_and_prints_faces_and_travel():
    out = run_cli("smoke", "--actuation", "A1=256,A4=156,A6=156")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    settle = next(line for line in lines if line.startswith("settle at design"))
    actuate = next(line for line in lines if line.startswith("actuate A1=256 mm"))
    assert settle.split()[-4] == "TC-6"
    assert actuate.split()[-4] == "TO-11"
    assert float(actuate.split()[-2]) > 3.0  # cm of centroid travel
    assert "x real time" in out.stdout


def test_smoke_rejects_an_actuation_outside_the_mechanical_range():
    out = run_cli("smoke", "--actuation", "A1=300")
    assert out.returncode == 2
    assert "outside the mechanical range 156-256 mm" in out.stderr


def test_smoke_rejects_an_unknown_actuator():
    out = run_cli("smoke", "--actuation", "A9=200")
    assert out.returncode == 2 and "unknown actuator 'A9'" in out.stderr
