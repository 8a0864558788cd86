"""mypy passes on the four packages at the level of mypy.ini (what `make typecheck` runs)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw", "tensegrity_eval")


def test_mypy_finds_no_type_error_in_the_packages(tmp_path):
    pytest.importorskip("mypy", reason="mypy is pinned in requirements.txt: make venv")
    args = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "mypy.ini"),
            "--cache-dir", str(tmp_path / "cache")]
    for p in PACKAGES:
        args += ["-p", p]
    r = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "Success: no issues found" in r.stdout
