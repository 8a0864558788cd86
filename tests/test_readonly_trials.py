"""A read-only ``trials/`` holding one bad log (issue 21, item 10): before, creating
``trials/corrupt/`` raised a raw ``OSError [Errno 30]`` traceback and ``report`` exited 2
without reporting the good trials. The folder is made read-only for real: a read-only
bind mount in a private mount namespace (``unshare -m``), so even root gets EROFS."""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.runtime.runner import CampaignRunner
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _can_mount_read_only(tmp: Path) -> bool:
    d = tmp / "probe"
    d.mkdir()
    p = subprocess.run(["unshare", "-m", "sh", "-c",
                        f"mount --bind {d} {d} && mount -o remount,bind,ro {d} && "
                        f"! touch {d}/x 2>/dev/null"], capture_output=True)
    return p.returncode == 0


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished two-trial campaign (gait 10, two samples) on the twin."""
    out = tmp_path_factory.mktemp("finished")
    config = load_config("robustness", overrides={"samples": 2, "gaits": [10], "workers": 1})
    with TensegrityPhysics(SimConfig()) as ph:
        CampaignRunner(config, out, [TwinBackend(ph)], progress=False).run()
    return out


@pytest.fixture
def read_only_trials(tmp_path, finished):
    """(out dir, its trials/ with g10-s000.mcap truncated to nothing) and a function that
    runs a tensegrity-eval command with trials/ mounted read-only."""
    if shutil.which("unshare") is None or not _can_mount_read_only(tmp_path):
        pytest.skip("needs unshare -m and mount (root) for a read-only bind mount")
    out = tmp_path / "out"
    shutil.copytree(finished / "trials", out / "trials")
    (out / "trials" / "g10-s000.mcap").write_bytes(b"")
    trials = out / "trials"

    def run(*args: str) -> subprocess.CompletedProcess:
        cmd = " ".join(shlex.quote(a) for a in (sys.executable, "-m", "tensegrity_eval.cli",
                                                *args))
        script = (f"mount --bind {trials} {trials} && mount -o remount,bind,ro {trials} && "
                  f"exec {cmd}")
        return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True,
                              text=True, timeout=300, cwd=ROOT,
                              env={**os.environ, "PYTHONWARNINGS": "ignore::UserWarning"})  # plots

    return out, trials, run


def test_report_on_a_read_only_trials_folder_reports_the_good_trials_and_names_the_bad_log(
        read_only_trials):
    out, trials, run = read_only_trials
    p = run("report", str(out))
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 1
    err = p.stderr.strip().splitlines()
    assert err[0].startswith(f"tensegrity-eval report: left out a bad trial log: "
                             f"{trials / 'g10-s000.mcap'}: ")
    assert f"it cannot be moved to {trials / 'corrupt'}: Read-only file system" in err[0]
    assert err[-1] == (f"1 bad trial log(s) left out (1 could not be moved to corrupt/); "
                       f"make {trials} writable and resume the campaign to run them again")
    assert len(err) == 2
    assert p.stdout.strip().startswith("1 trials; report: ")
    assert (out / "report.md").exists()
    assert (trials / "g10-s000.mcap").exists() and not (trials / "corrupt").exists()


def test_a_campaign_resumed_into_a_read_only_trials_folder_is_one_line_naming_the_bad_log(
        read_only_trials):
    out, trials, run = read_only_trials
    p = run("campaign", "robustness", "--executor", "local", "--samples", "2", "--gaits", "10",
            "--workers", "1", "--no-progress", "--out", str(out))
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 1
    err = p.stderr.strip().splitlines()
    assert len(err) == 1, p.stderr
    assert err[0].startswith(f"tensegrity-eval campaign: {trials / 'g10-s000.mcap'}: ")
    assert "cannot be moved to" in err[0] and "Read-only file system" in err[0]
    assert (trials / "g10-s000.mcap").stat().st_size == 0  # kept, not written over
