"""Campaigns through the ROS graph cannot corrupt each other, leave no orphans, and a
worker that dies is restarted with its trial run again (real sim nodes over DDS)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tensegrity_eval.logs.mcaplog import iter_messages, trial_files, validate_trial_file

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CLI = [sys.executable, "-m", "tensegrity_eval.cli"]


def _campaign(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(CLI + ["campaign", "robustness", "--samples", "2", "--gaits", "1,10",
                                   "--out", str(out), "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _children(pid: int) -> list[int]:
    """The sim worker processes started by ``pid``."""
    out = subprocess.run(["pgrep", "-P", str(pid), "-f", "tensegrity_sim.sim_node"],
                         capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def _commands_per_trial(out: Path) -> dict[str, int]:
    counts = {}
    for p in trial_files(out / "trials"):
        validate_trial_file(p)
        counts[p.stem] = sum(1 for topic, *_ in iter_messages(p)
                             if topic.endswith("actuator_command"))
    return counts


@pytest.fixture(scope="module")
def solo(tmp_path_factory):
    out = tmp_path_factory.mktemp("solo")
    p = _campaign(out)
    text, _ = p.communicate(timeout=300)
    assert p.returncode == 0, text
    return out, text


def test_two_campaigns_side_by_side_keep_to_their_own_workers(tmp_path, solo):
    solo_out, _ = solo
    a = _campaign(tmp_path / "A")
    time.sleep(3.0)  # the audit's repro: the second one started 3 s later
    b = _campaign(tmp_path / "B")
    for p in (a, b):
        text, _ = p.communicate(timeout=300)
        assert p.returncode == 0, text
    for out in (tmp_path / "A", tmp_path / "B"):
        counts = _commands_per_trial(out)
        # each trial holds exactly its own two commands (actuate, return) -- or none when
        # the sample is infeasible -- never the other campaign's
        assert sorted(counts) == ["g01-s000", "g01-s001", "g10-s000", "g10-s001"]
        assert all(n in (0, 2) for n in counts.values()), counts
        # the same plan as the solo run, trial by trial. (Outcomes are not compared: through
        # the free-running graph a borderline sample may land differently from run to run
        # -- docs/campaign.md, "Reproducibility" -- which is not an isolation fault. Here
        # both tables equalled the solo run in every run we made.)
        for p in trial_files(out / "trials"):
            mine = validate_trial_file(p)[0]
            solo_rec = validate_trial_file(solo_out / "trials" / p.name)[0]
            assert mine.parameters == solo_rec.parameters and mine.seed == solo_rec.seed


def test_killing_the_campaign_kills_its_sim_workers(tmp_path):
    p = subprocess.Popen(CLI + ["campaign", "robustness", "--samples", "20", "--gaits", "1",
                                "--out", str(tmp_path), "--no-progress"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = _children(p.pid)
        time.sleep(0.2)
    assert len(workers) == 2, "the campaign did not start its two workers"
    time.sleep(2.0)
    p.send_signal(signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 30  # a bound, not a tolerance: they go within ~1 s
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), "sim workers outlived their campaign"


def test_a_killed_worker_is_restarted_and_every_planned_trial_is_logged(tmp_path):
    p = subprocess.Popen(CLI + ["campaign", "robustness", "--samples", "3", "--gaits", "1,10",
                                "--workers", "1", "--out", str(tmp_path), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not trial_files(tmp_path / "trials"):
        time.sleep(0.2)  # the first trial is done: the worker is mid-campaign
    worker, = _children(p.pid)
    os.kill(worker, signal.SIGKILL)
    text, _ = p.communicate(timeout=300)
    assert p.returncode == 0, text
    assert "1 worker restart(s)" in text and "INCOMPLETE" not in text
    assert "was killed by SIGKILL" in text  # the reason of the abort is reported
    assert len(trial_files(tmp_path / "trials")) == 6
