"""Benchmarks (``make bench``). Speed targets live here, never in the test suite.

``python -m tests.bench [sim|campaign|all] [--samples N]``

sim_rtf: simulated seconds per wall second of the full twin (payload box on 24 ropes,
24 tendons, node-ground contacts) running a standard 12 s gait at design parameters:
A1 -> 256 mm, A4, A6 -> 156 mm for 6 s (the robot tips from TC-6 onto TO-11), then
all actuators back to 200 mm for 6 s. One process, one core. Median of 3 runs.
"""
from __future__ import annotations

import os
import statistics
import sys
import time

from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics

GAIT = {"A1": 0.256, "A4": 0.156, "A6": 0.156}
TARGET_RTF = 50.0


def standard_gait_rtf(repeats: int = 3) -> tuple[float, float, str]:
    rtfs = []
    face = ""
    config = SimConfig(payload_mode="body")
    for _ in range(repeats):
        with TensegrityPhysics(config) as sim:
            sim.settle(10.0)
            t_sim0, t0 = sim.time, time.perf_counter()
            sim.set_targets(GAIT)
            sim.run(6.0)
            face = sim.observe().face
            sim.set_targets({n: 0.2 for n in ACTUATOR_NAMES})
            sim.run(6.0)
            rtfs.append((sim.time - t_sim0) / (time.perf_counter() - t0))
    return statistics.median(rtfs), config.time_step, face


def _in_process_worker(args):
    specs, config, out = args
    from tensegrity_eval.backend import TwinBackend
    from tensegrity_eval.campaign import run_trial
    from pathlib import Path

    with TensegrityPhysics(SimConfig()) as ph:
        backend = TwinBackend(ph)
        return [run_trial(s, backend, config, Path(out), log_messages=False).record.success
                for s in specs]


def campaign_benchmark(samples: int, workers: int = 2) -> tuple[float, float, int]:
    """Wall time of the robustness campaign through the ROS graph, and of the same trials
    stepped in-process on the same number of worker processes."""
    import multiprocessing as mp
    import tempfile

    from tensegrity_eval.campaign import load_config, plan
    from tensegrity_eval.eval_node import run_campaign

    config = load_config("robustness", overrides={"samples": samples, "workers": workers})
    specs = plan(config)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_campaign(config, os.path.join(tmp, "ros"), progress=False)
        ros_wall = time.perf_counter() - t0
        chunks = [(specs[i::workers], config, os.path.join(tmp, f"inproc{i}")) for i in range(workers)]
        t0 = time.perf_counter()
        with mp.get_context("forkserver").Pool(workers) as pool:
            pool.map(_in_process_worker, chunks)
        inproc_wall = time.perf_counter() - t0
    return ros_wall, ros_wall / inproc_wall, len(specs)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="make bench")
    ap.add_argument("which", nargs="?", default="all", choices=("sim", "campaign", "all"))
    ap.add_argument("--samples", type=int, default=50, help="campaign samples (default 50)")
    args = ap.parse_args(argv)
    cores = len(os.sched_getaffinity(0))
    if args.which in ("sim", "all"):
        pid = os.fork()
        if pid == 0:  # the twin alone on one core, in a child so the parent keeps both
            try:
                os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
            except (AttributeError, OSError):
                pass
            rtf, dt, face = standard_gait_rtf()
            print(f"sim_rtf: {rtf:.1f}  (one core; time step {dt * 1e3:g} ms, full model: payload "
                  f"body, 48 ropes, contacts; face after actuation {face}; target >= "
                  f"{TARGET_RTF:g})", flush=True)
            os._exit(0)
        os.waitpid(pid, 0)
    if args.which in ("campaign", "all"):
        wall, overhead, n = campaign_benchmark(args.samples)
        print(f"campaign_wall_s: {wall:.0f}  ({n} trials, 18 gaits x {args.samples} samples, "
              f"2 sim workers through the ROS graph, {cores} cores; target <= 300)")
        print(f"ros_overhead: {overhead:.2f}  (ROS-graph wall / in-process wall of the same "
              f"trials on 2 processes; target <= 1.15)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
