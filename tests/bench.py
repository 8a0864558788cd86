"""Benchmarks (``make bench``). Speed targets live here, never in the test suite.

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


def main() -> int:
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    except (AttributeError, OSError):
        pass
    rtf, dt, face = standard_gait_rtf()
    print(f"sim_rtf: {rtf:.1f}  (time step {dt * 1e3:g} ms, full model: payload body, "
          f"48 ropes, contacts; face after actuation {face}; target >= {TARGET_RTF:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
