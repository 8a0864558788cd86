"""Where a trial's time goes (``make bench BENCH=profile``): py-spy samples every process
of a standard campaign and each sample is put in one part of a trial.

``python -m tests.trial_profile [--samples N] [--physics pybullet,mujoco]
[--executor local,graph] [--keep DIR]``

The campaign is the robustness campaign (its gaits x ``--samples``), run on one worker
so a worker is busy all the time and no two processes share a core; py-spy (a sampling
profiler of the running interpreter: no tracing cost in the profiled process) records
each process with its stacks, idle samples included. A sample's *part* is decided by
its stack (:func:`part_of`): outer parts first (resets and placement, logging), then the
innermost frame the rules name (stepping, state reads, divergence check, settle checks,
executor looks); what no rule names is the rest of the harness. The shares are of the
samples of the process that runs trials (the local worker; in the graph, the sim node
and the eval process side by side, and the eval's idle samples are its waits for the sim
node: the ROS round trips).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

#: Parts of a trial, in the order they are printed.
PARTS = ("stepping", "state reads", "divergence check", "settle checks", "executor looks",
         "resets and placement", "logging", "ROS round trips", "ROS messaging",
         "harness (other)", "start-up (imports)")

#: (function, file suffix) -> part; matched from the outermost frame in (OUTER) or the
#: innermost one out (INNER). A file suffix of "" matches any file.
OUTER = (
    ("place", "tensegrity_sim/engine.py", "resets and placement"),
    ("configure", "trial/backend.py", "resets and placement"),
    ("reset", "trial/backend.py", "resets and placement"),
    ("reset", "trial/ros_backend.py", "resets and placement"),
    ("configure", "trial/ros_backend.py", "resets and placement"),
    ("_on_reset", "tensegrity_sim/sim_node.py", "resets and placement"),
    ("_on_set_parameters", "tensegrity_sim/sim_node.py", "resets and placement"),
    ("_emit", "trial/backend.py", "logging"),
    ("_write", "trial/backend.py", "logging"),
    ("commit", "logs/mcaplog.py", "logging"),
    ("write", "logs/mcaplog.py", "logging"),
    ("__exit__", "logs/mcaplog.py", "logging"),
    ("__enter__", "logs/mcaplog.py", "logging"),
    ("publish_log_bytes", "logs/mcaplog.py", "logging"),
    ("_publish_all", "tensegrity_sim/sim_node.py", "ROS messaging"),
    ("_publish_diagnostics", "tensegrity_sim/sim_node.py", "ROS messaging"),
)
INNER = (
    ("_read_state", "", "state reads"),
    ("_read_distributed", "", "state reads"),
    ("_check_diverged", "", "divergence check"),
    ("_update_quiet", "", "settle checks"),
    ("is_settled", "", "settle checks"),
    ("actuator_state", "trial/backend.py", "executor looks"),
    ("robot_state", "trial/backend.py", "executor looks"),
    ("look", "tensegrity_msgs_py/phase.py", "executor looks"),
    ("step", "tensegrity_sim/physics.py", "stepping"),
    ("step", "tensegrity_sim/mujoco_physics.py", "stepping"),
    ("wait", "trial/ros_backend.py", "ROS round trips"),
    ("_wait_for", "trial/ros_backend.py", "ROS round trips"),
    ("run_phase", "trial/ros_backend.py", "ROS round trips"),
    ("_call", "trial/ros_backend.py", "ROS round trips"),
    ("cb", "trial/ros_backend.py", "ROS messaging"),
    ("_on_step", "tensegrity_sim/sim_node.py", "stepping"),
    ("_on_command", "tensegrity_sim/sim_node.py", "ROS messaging"),
)


def _match(frame: tuple[str, str], rules) -> str | None:
    name, file = frame[:2]
    for fn, suffix, part in rules:
        if name == fn and file.endswith(suffix):
            if part == "stepping" and len(frame) > 2 and "mj_forward" in _source(file, frame[2]):
                return "state reads"  # MuJoCo's state read is mj_forward and the velocities
            return part
    return None


@lru_cache(maxsize=None)
def _source(file: str, line: int) -> str:
    """The source text of ``file``:``line`` ('' when it cannot be read)."""
    import linecache

    return linecache.getline(file, int(line or 0))


def part_of(stack: list[tuple]) -> str:
    """The part of a trial a sample's ``stack`` [(function, file[, line]), outermost
    first] is in."""
    # an import: the import machinery, or a module's body run inside another's (the
    # outermost ``<module>`` is the entry script, which calls a node's spin too)
    if (sum(f[0] == "<module>" for f in stack) > 1
            or any(f[1].startswith("<frozen importlib") for f in stack)):
        return "start-up (imports)"
    for frame in stack:
        part = _match(frame, OUTER)
        if part is not None:
            return part
    for frame in reversed(stack):
        part = _match(frame, INNER)
        if part is not None:
            return part
    return "harness (other)"


@dataclass
class ProcessProfile:
    """The samples of one process: per part, and how many were idle."""

    name: str
    parts: Counter = field(default_factory=Counter)
    idle: int = 0

    @property
    def total(self) -> int:
        return sum(self.parts.values()) + self.idle

    def shares(self) -> dict[str, float]:
        n = max(self.total, 1)
        out = {p: self.parts[p] / n for p in PARTS if self.parts[p]}
        if self.idle:
            out["idle"] = self.idle / n
        return out


def _is_idle(stack: list[tuple]) -> bool:
    """py-spy marks no idle frame in speedscope output; a process is idle when its
    innermost frame is a known blocking call (a wait on a lock, a selector, a sleep)."""
    if not stack:
        return True
    name, file = stack[-1][:2]
    return (name in ("wait", "select", "poll", "_wait_for_tstate_lock", "sleep", "accept",
                     "recv", "recv_into", "_recv", "read", "spin_once", "spin_until_future_complete",
                     "_wait_for_ready_callbacks", "wait_for_ready_callbacks")
            and (file.endswith(("threading.py", "selectors.py", "connection.py", "queues.py",
                                "socket.py", "executors.py", "time", "popen_fork.py",
                                "subprocess.py", "synchronize.py"))
                 or "rclpy" in file))


def read_speedscope(path: Path) -> list[ProcessProfile]:
    """The threads of one py-spy speedscope file (``Process P Thread T "name"``), each
    with its samples (one per sampling interval, whatever the weight's unit)."""
    doc = json.loads(Path(path).read_text())
    # py-spy 0.4.1 and later name a method by its qualified name (``Class.method``);
    # the rules name functions, so a frame keeps the function's own name
    frames = [(f["name"].rsplit(".", 1)[-1], f.get("file", ""), f.get("line", 0))
              for f in doc["shared"]["frames"]]
    threads = []
    for prof in doc["profiles"]:
        pp = ProcessProfile(prof["name"])
        for sample in prof["samples"]:
            stack = [frames[i] for i in sample]
            if _is_idle(stack):
                pp.idle += 1
            else:
                pp.parts[part_of(stack)] += 1
        threads.append(pp)
    return threads


def _pyspy() -> str:
    exe = shutil.which("py-spy") or os.path.join(os.path.dirname(sys.executable), "py-spy")
    if not os.path.exists(exe):
        raise SystemExit("make bench: py-spy is not installed (requirements.txt pins it)")
    return exe


def profile_campaign(executor: str, physics: str, samples: int, out: Path,
                     rate: int = 200, checkout: str | None = None
                     ) -> tuple[list[ProcessProfile], float]:
    """Run the robustness campaign (``samples`` samples, one worker) under py-spy;
    (its processes' profiles, its wall [s]). ``checkout``: another checkout's code (a
    git worktree of an older commit), with this venv."""
    import time

    env = dict(os.environ)
    label = f"{executor}-{physics}"
    if checkout:
        src = os.path.join(checkout, "src")
        env["PYTHONPATH"] = os.pathsep.join(os.path.join(src, p) for p in (
            "tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw", "tensegrity_eval"))
        label += "-baseline"
    flame = out / f"{label}.speedscope.json"
    cmd = [_pyspy(), "record", "-s", "--idle", "-r", str(rate), "-f", "speedscope",
           "-o", str(flame), "--", sys.executable, "-m", "tensegrity_eval.cli", "campaign",
           "robustness", "--samples", str(samples), "--workers", "1", "--physics", physics,
           "--executor", executor, "--no-progress", "--out", str(out / label)]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=checkout)
    wall = time.perf_counter() - t0
    # py-spy's own exit status can report its lost child ("No child process") after a
    # complete run: the campaign's results and the profile are what count
    if not flame.exists() or "INCOMPLETE" in run.stdout or not (
            out / label / "results.csv").exists():
        raise SystemExit(f"make bench: the profiled campaign failed ({run.returncode}):\n"
                         f"{run.stdout[-2000:]}\n{run.stderr[-2000:]}")
    return read_speedscope(flame), wall


def _trial_process(profiles: list[ProcessProfile]) -> ProcessProfile:
    """The process that stepped the physics (most stepping samples)."""
    return max(profiles, key=lambda p: p.parts["stepping"])


def report(executor: str, physics: str, profiles: list[ProcessProfile], wall: float) -> str:
    trial = _trial_process(profiles)
    busy = sum(trial.parts.values())
    lines = [f"profile {executor} {physics}: {wall:.0f} s wall; trial process "
             f"{trial.name}: {trial.total} samples, {busy / max(trial.total, 1):.0%} busy"]
    shares = trial.shares()
    lines.append("  shares of the trial process's samples: " + ", ".join(
        f"{p} {s:.1%}" for p, s in shares.items()))
    if executor == "graph":
        others = [p for p in profiles if p is not trial and p.total > 0.2 * trial.total]
        for p in others:
            lines.append(f"  {p.name}: " + ", ".join(f"{k} {s:.1%}"
                                                      for k, s in p.shares().items()))
    return "\n".join(lines)


#: The parts of a trial that are the engine's own step (what its ``sim_rtf`` measures).
STEP_PARTS = ("stepping", "state reads")


def split(trial: ProcessProfile) -> tuple[int, int]:
    """(the engine's step, the harness around it) of a trial process, in busy samples
    (start-up excluded: a one-off cost, not a trial's)."""
    step = sum(trial.parts[p] for p in STEP_PARTS)
    harness = sum(n for p, n in trial.parts.items()
                  if p not in STEP_PARTS and p != "start-up (imports)")
    return step, harness


def floor_text(pybullet: ProcessProfile, mujoco: ProcessProfile, goal: float = 0.40) -> str:
    """What the in-process profiles of the two engines say of ``campaign_wall mujoco /
    pybullet`` (issue 37's goal ``goal``): the ratio now, the step's own ratio (the
    ratio with no harness at all) and the harness the goal leaves MuJoCo's trials."""
    (sp, hp), (sm, hm) = split(pybullet), split(mujoco)
    # the harness does not depend on the engine: (sm + h) / (sp + h) <= goal for h below
    allowed = (goal * sp - sm) / (1.0 - goal)
    return (f"floor (local, start-up excluded): pybullet step {sp} + harness {hp} samples, "
            f"mujoco step {sm} + harness {hm}; mujoco / pybullet = "
            f"{(sm + hm) / max(sp + hp, 1):.2f} (the steps alone: {sm / max(sp, 1):.2f}); "
            f"<= {goal:.2f} needs both harnesses at most "
            f"{max(allowed, 0.0):.0f} samples ({max(allowed, 0.0) / max(hm, 1):.2f} x MuJoCo's)")


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="make bench BENCH=profile")
    ap.add_argument("--samples", type=int, default=5)
    ap.add_argument("--physics", default="pybullet,mujoco")
    ap.add_argument("--executor", default="local,graph")
    ap.add_argument("--baseline", help="another checkout (a git worktree of an older commit): "
                                       "profile it too, interleaved, for the shares before")
    ap.add_argument("--keep", help="keep the campaigns and the speedscope profiles here "
                                   "(open them in https://www.speedscope.app)")
    args = ap.parse_args(argv)
    local: dict[str, ProcessProfile] = {}
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(args.keep or scratch)
        out.mkdir(parents=True, exist_ok=True)
        for executor in args.executor.split(","):
            for physics in args.physics.split(","):
                for checkout in ([args.baseline] if args.baseline else []) + [None]:
                    profiles, wall = profile_campaign(executor, physics, args.samples, out,
                                                      checkout=checkout)
                    print(report(executor + (f" ({checkout})" if checkout else ""), physics,
                                 profiles, wall), flush=True)
                    if executor == "local" and checkout is None:
                        local[physics] = _trial_process(profiles)
        if {"pybullet", "mujoco"} <= set(local):
            print(floor_text(local["pybullet"], local["mujoco"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
