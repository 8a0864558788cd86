"""The linter (ruff, pinned in requirements.txt) passes on the whole repository at the rule
set of ruff.toml -- what `make lint` runs -- and that rule set catches what it is there for."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    ruff = pytest.importorskip("ruff", reason="ruff is pinned in requirements.txt: make venv")
    return subprocess.run([ruff.find_ruff_bin(), "check", "--no-cache", "--config",
                           str(ROOT / "ruff.toml"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def test_ruff_finds_nothing_in_the_repository():
    r = _ruff(".")
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_the_rule_set_catches_an_unchecked_zip_an_unused_import_and_a_blind_except(tmp_path):
    """The control: a file with one finding of each kind the rule set is chosen for."""
    src = tmp_path / "sample.py"
    src.write_text("import os\n\n\ndef f(a, b):\n    try:\n        return list(zip(a, b))\n"
                   "    except Exception:\n        return []\n")
    r = _ruff(str(src), "--output-format", "concise", cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    for code in ("F401", "B905", "BLE001"):
        assert code in r.stdout, (code, r.stdout)
