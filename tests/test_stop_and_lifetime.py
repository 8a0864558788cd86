"""One stop and lifetime policy for every engine (issue 21, items 4-7 and 11).

Each test reproduces an attack of the audit on the real command line, as a user's bad
day goes: SIGTERM (timeout, systemd, docker, SLURM), Ctrl-C twice at a terminal (SIGINT
to the whole process group), kill -9 of the driver, a worker killed mid-run.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tensegrity_eval.logs.mcaplog import trial_files, validate_trial_file

pytestmark = [pytest.mark.slow]

CLI = [sys.executable, "-m", "tensegrity_eval.cli"]
#: A bound for a clean stop, far above what it takes (1-5 s): the audit saw 121 s and
#: "alive after 10 min"; this only tells a stop from a hang.
STOP_BOUND_S = 60.0


def _campaign(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(CLI + ["campaign", "robustness", "--gaits", "1,10", "--out", str(out),
                                   "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_for_trials(out: Path, n: int, proc: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while len(trial_files(out / "trials")) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no trial finished"
        time.sleep(0.1)


def _gone(pids: list[int], timeout: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _pool_workers(pid: int) -> list[int]:
    """The spawned pool worker processes of ``pid`` (not its resource tracker)."""
    return [c for c in _children(pid) if "spawn_main" in _cmdline(c)]


def _stopped(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=STOP_BOUND_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"still running {STOP_BOUND_S:g} s after the stop signal:\n{err[-2000:]}")
    return proc.returncode, out, err


@pytest.mark.ros
def test_sigterm_stops_a_graph_campaign_with_143_the_resume_hint_and_no_worker_left(tmp_path):
    proc = _campaign(tmp_path, "--samples", "3", "--workers", "1")
    _wait_for_trials(tmp_path, 1, proc)
    workers = [c for c in _children(proc.pid) if "tensegrity_sim.sim_node" in _cmdline(c)]
    assert workers
    proc.send_signal(signal.SIGTERM)
    code, _, err = _stopped(proc)
    assert code == 143, err
    assert "stopped by SIGTERM" in err and "run the same command again to resume" in err
    assert "Traceback" not in err and "link lost" not in err
    assert _gone(workers) == []
    kept = trial_files(tmp_path / "trials")
    assert kept and all(validate_trial_file(p) for p in kept)
    assert not list((tmp_path / "trials").glob("*.part"))


def test_ctrl_c_twice_stops_a_local_campaign_with_130_and_kills_its_workers(tmp_path):
    proc = _campaign(tmp_path, "--samples", "6", "--workers", "2", "--executor", "local")
    _wait_for_trials(tmp_path, 1, proc)
    workers = _pool_workers(proc.pid)
    assert len(workers) == 2
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal does: the whole group
    time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    code, _, err = _stopped(proc)
    assert code == 130, err
    assert "stopped by SIGINT" in err and "Traceback" not in err
    assert _gone(workers) == []
    kept = trial_files(tmp_path / "trials")
    assert kept and all(validate_trial_file(p) for p in kept)


def test_sigterm_stops_a_local_campaign_with_143(tmp_path):
    proc = _campaign(tmp_path, "--samples", "6", "--workers", "2", "--executor", "local")
    _wait_for_trials(tmp_path, 1, proc)
    workers = _pool_workers(proc.pid)
    proc.send_signal(signal.SIGTERM)
    code, _, err = _stopped(proc)
    assert code == 143 and "stopped by SIGTERM" in err and "Traceback" not in err, err
    assert _gone(workers) == []


def test_the_local_engines_workers_die_with_a_driver_killed_with_9(tmp_path):
    proc = _campaign(tmp_path, "--samples", "6", "--workers", "2", "--executor", "local")
    _wait_for_trials(tmp_path, 1, proc)
    workers = _pool_workers(proc.pid)
    assert len(workers) == 2
    proc.kill()
    proc.communicate()
    assert _gone(workers) == []  # the audit: alive after 45-97 s, re-parented to PID 1


def test_a_killed_local_worker_is_one_loss_and_charges_no_trial_an_attempt(tmp_path):
    proc = _campaign(tmp_path, "--samples", "4", "--workers", "2", "--executor", "local")
    _wait_for_trials(tmp_path, 1, proc)
    os.kill(_pool_workers(proc.pid)[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert out.count("worker lost: ") == 1, out
    assert "0 aborted attempt(s), 1 worker restart(s)" in out
    assert "faults of the run (aborted, run again; infeasible samples are not faults): " \
           "worker lost 1" in out
    assert "8 planned, 8 logged" in out


def test_a_dask_driver_killed_with_9_leaves_no_worker_and_its_scratch_is_swept(tmp_path):
    from tensegrity_eval.runtime.pool import DASK_SCRATCH_PREFIX, sweep_dask_scratch

    proc = _campaign(tmp_path, "--samples", "3", "--workers", "2", "--executor", "dask")
    _wait_for_trials(tmp_path, 1, proc)
    import tempfile

    scratch = list(Path(tempfile.gettempdir()).glob(f"{DASK_SCRATCH_PREFIX}{proc.pid}-*"))
    assert len(scratch) == 1 and scratch[0].is_dir()
    workers = [c for c in _children(proc.pid) if "resource_tracker" not in _cmdline(c)]
    assert workers
    proc.kill()
    proc.communicate()
    assert _gone(workers, 30.0) == []
    assert scratch[0].is_dir()  # nothing runs in a process killed with -9 ...
    assert scratch[0] in sweep_dask_scratch()  # ... the next Dask run removes it
    assert not scratch[0].exists()


def test_a_full_disk_on_the_local_engine_is_one_line_naming_the_log(small_tmpfs):
    mnt = small_tmpfs
    proc = _campaign(mnt, "--samples", "50", "--workers", "1", "--executor", "local")
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    assert f"tensegrity-eval campaign: cannot write trial log {mnt}/trials/" in err
    assert "No space left on device" in err
    kept = trial_files(mnt / "trials")
    assert kept and all(validate_trial_file(p) for p in kept)


def test_the_stop_handlers_of_an_in_process_command_are_put_back():
    from tensegrity_eval.cli import main

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert main(["gaits", "list"]) == 0
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_lost_dask_worker_leaves_a_trace_in_the_summary(tmp_path):
    proc = _campaign(tmp_path, "--samples", "4", "--workers", "2", "--executor", "dask")
    _wait_for_trials(tmp_path, 1, proc)
    workers = [c for c in _children(proc.pid) if "resource_tracker" not in _cmdline(c)]
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert out.count("left the cluster (its tasks were rescheduled)") == 1, out
    assert "worker lost 1" in out and "8 planned, 8 logged" in out
