"""Each node stops cleanly on SIGINT (twice in quick succession, as Ctrl-C often arrives)
and on SIGTERM: within a bound, without a traceback, with its documented exit code, and
leaving no temporary directory behind (each test gives the node its own TMPDIR).

No test asserts a duration beyond generous upper bounds.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hwtools import Output, start_emulator

pytestmark = pytest.mark.ros

#: Upper bound on a stop [s] (the nodes react within ~0.1 s; the eval node also stops
#: its trial threads and sim workers). Loaded 2-core machines are slow.
STOP_BOUND = 30.0


def _env(tmp: Path) -> dict:
    return {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}


def _start(module: str, tmp: Path, *ros_args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, "--ros-args", *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(tmp))


def _signal_and_wait(proc: subprocess.Popen, signals, err: "_Err") -> tuple[int, str]:
    """Send ``signals``, wait for the exit; returns (exit code, all of its output). Each
    pipe has one reader thread (``err``'s for stderr, one here for stdout), joined once
    the process is gone, so neither pipe is closed under its reader."""
    out = Output(proc)
    for s in signals:
        proc.send_signal(s)
        time.sleep(0.02)
    try:
        proc.wait(timeout=STOP_BOUND)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        err.join()
        out.join()
        pytest.fail(f"did not stop within {STOP_BOUND:g} s after {signals}:\n"
                    f"{err.text[-3000:]}")
    err.join()
    out.join()
    return proc.returncode, err.text + out.text


def _leftovers(tmp: Path) -> list[str]:
    return sorted(p.name for p in tmp.iterdir() if p.name.startswith("tensegrity_sim_"))


class _Err(Output):
    """Output, reading stderr (the nodes log there)."""

    def _read(self, proc):
        for line in proc.stderr:
            self.lines.append(line)


def _wait_for(proc: subprocess.Popen, text: str, timeout: float = 60.0) -> _Err:
    err = _Err(proc)
    assert err.wait_for(text, timeout), f"{text!r} never came:\n{err.text[-3000:]}"
    return err


def _children_of(pid: int) -> list[int]:
    """Live processes started with TENSEGRITY_PARENT_PID=pid (the eval node's workers)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
            state = (d / "stat").read_text().split(") ", 1)[1][0]
        except OSError:
            continue
        if f"TENSEGRITY_PARENT_PID={pid}".encode() in env and state != "Z":
            out.append(int(d.name))
    return out


@pytest.mark.parametrize("signals", [(signal.SIGINT, signal.SIGINT), (signal.SIGTERM,),
                                     (signal.SIGTERM, signal.SIGINT, signal.SIGTERM)],
                         ids=["sigint-twice", "sigterm", "mixed-thrice"])
def test_sim_node_stops_cleanly_and_removes_its_temporary_directory(tmp_path, signals):
    proc = _start("tensegrity_sim.sim_node", tmp_path, "-r", f"__ns:=/stop_sim_{os.getpid()}",
                  "-p", "real_time_factor:=1.0")
    err = _wait_for(proc, "twin ready")
    assert _leftovers(tmp_path), "the twin made no temporary directory in TMPDIR"
    time.sleep(0.5)  # running: stepping and publishing
    code, text = _signal_and_wait(proc, signals, err)
    assert code == 0, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    assert _leftovers(tmp_path) == []


def test_sim_node_stops_cleanly_while_it_steps_as_fast_as_possible(tmp_path):
    proc = _start("tensegrity_sim.sim_node", tmp_path, "-r", f"__ns:=/stop_fast_{os.getpid()}",
                  "-p", "real_time_factor:=0.0", "-p", "publish_rate:=5.0")
    err = _wait_for(proc, "twin ready")
    time.sleep(0.5)
    code, text = _signal_and_wait(proc, (signal.SIGINT, signal.SIGINT), err)
    assert code == 0 and "Traceback" not in text, text[-3000:]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("signals", [(signal.SIGINT, signal.SIGINT), (signal.SIGTERM,)],
                         ids=["sigint-twice", "sigterm"])
def test_hw_node_stops_cleanly(tmp_path, signals):
    emulator, port = start_emulator()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "tensegrity_hw.hw_node", "--ros-args",
                                 "-r", f"__ns:=/stop_hw_{os.getpid()}", "-p", f"port:={port}"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=_env(tmp_path))
        err = _wait_for(proc, "firmware 1.1.0")
        time.sleep(0.5)
        code, text = _signal_and_wait(proc, signals, err)
        assert code == 0, text[-3000:]
        assert "Traceback" not in text, text[-3000:]
        # no callback ran on (or failed against) the executor or node being destroyed
        assert "never retrieved" not in text and "Destroyable" not in text, text[-3000:]
        assert list(tmp_path.iterdir()) == []
    finally:
        emulator.terminate()
        emulator.wait(5)


@pytest.mark.parametrize("signals,code", [((signal.SIGINT, signal.SIGINT), 130),
                                          ((signal.SIGTERM,), 143)],
                         ids=["sigint-twice", "sigterm"])
def test_eval_node_stops_a_running_campaign_cleanly(tmp_path, signals, code):
    out_dir = tmp_path / "out"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = _start("tensegrity_eval.nodes.eval_node", tmp, "-p", "analysis:=robustness",
                  "-p", "workers:=1", "-p", "samples:=3", "-p", "gaits:=[1]",
                  "-p", f"out:={out_dir}")
    err = _Err(proc)
    deadline = time.monotonic() + 120
    # a trial is running once its log is being written
    while not list((out_dir / "trials").glob("*.part")) if (out_dir / "trials").exists() else True:
        assert proc.poll() is None, err.text[-3000:]
        assert time.monotonic() < deadline, f"no trial started:\n{err.text[-3000:]}"
        time.sleep(0.1)
    workers = _children_of(proc.pid)
    assert workers, "the eval node started no sim worker"
    rc, text = _signal_and_wait(proc, signals, err)
    assert rc == code, text[-3000:]
    assert "Traceback" not in text and "Segmentation" not in text, text[-3000:]
    assert "resume" in text
    assert _children_of(proc.pid) == [], "sim workers outlived the eval node"
    assert _leftovers(tmp) == []
    assert list((out_dir / "trials").glob("*.part")) == [], text[-3000:]
