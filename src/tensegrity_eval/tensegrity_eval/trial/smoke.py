"""A short run of the embedded twin (``tensegrity-eval smoke``): settle on a start face
at design parameters, slew some actuators to target lengths, return them all to the
rest length, and see which face the robot rests on after each phase."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_sim.twin import make_twin


@dataclass(frozen=True)
class SmokeRun:
    """What a smoke run saw: per phase (label, the twin's observation, whether it
    settled), the simulated time [s] and the wall time it took [s]."""

    rows: list[tuple[str, Any, bool]]
    sim_time: float
    wall: float


def smoke_run(config, targets: Mapping[str, float], hold: float,
              settle_timeout: float = 10.0) -> SmokeRun:
    """Run the three phases on a twin of ``config`` (tensegrity_sim.config.SimConfig):
    settle at design parameters, slew to ``targets`` (actuator -> length [m]) for
    ``hold`` s of sim time and settle, slew all actuators back to the rest length and
    settle (each settle at most ``settle_timeout`` s of sim time)."""
    rows = []
    wall0 = time.perf_counter()
    with make_twin(config) as sim:
        settled = sim.settle(settle_timeout)
        sim.mark_origin()
        rows.append(("settle at design parameters", sim.observe(), settled))
        sim.set_targets(dict(targets))
        sim.run(hold)
        settled = sim.settle(settle_timeout)
        rows.append(("actuate " + ", ".join(f"{k}={v * 1e3:.0f} mm" for k, v in targets.items()),
                     sim.observe(), settled))
        sim.set_targets({n: ACTUATOR_REST_LENGTH for n in ACTUATOR_NAMES})
        sim.run(hold)
        settled = sim.settle(settle_timeout)
        rows.append((f"return all actuators to {ACTUATOR_REST_LENGTH * 1e3:.0f} mm",
                     sim.observe(), settled))
        sim_time = sim.time
    return SmokeRun(rows, sim_time, time.perf_counter() - wall0)
