"""A robot whose truth is known, for the emulator to stand in for one (docs/calibration.md):
its fixed tendon stiffness, prestress and node mass, and the mean and spread of its
trial-level actuation factor and slope. Each time the robot is placed for a trial it draws
that trial's actuation factor and slope (normal, truncated to the parameter's validity
range), from its own seed, so a run is reproducible. Only the emulator reads the file.

File (YAML, SI): ``tendon_stiffness``, ``initial_prestress``, ``equivalent_node_mass``,
``actuation_mean``, ``actuation_sd``, ``slope_mean``, ``slope_sd``, ``seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml
from scipy import stats

from tensegrity_msgs_py.parameters import UNCERTAIN


class HiddenRobotError(ValueError):
    """A hidden-robot file that cannot be read, or a value out of its range."""


@dataclass(frozen=True)
class HiddenRobot:
    """The hidden truth [SI]."""

    tendon_stiffness: float
    initial_prestress: float
    equivalent_node_mass: float
    actuation_mean: float
    actuation_sd: float
    slope_mean: float
    slope_sd: float
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("tendon_stiffness", "initial_prestress", "equivalent_node_mass"):
            _in_range(name, getattr(self, name))
        _in_range("actuation_factor", self.actuation_mean, "actuation_mean")
        _in_range("slope", self.slope_mean, "slope_mean")
        for name in ("actuation_sd", "slope_sd"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise HiddenRobotError(f"hidden robot: {name} must be a spread >= 0, got {v!r}")

    @classmethod
    def load(cls, path: str | Path) -> "HiddenRobot":
        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as e:
            raise HiddenRobotError(f"hidden robot {path}: {e}") from None
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known or not set(data) >= known - {"seed"}:
            raise HiddenRobotError(f"hidden robot {path}: a mapping of {', '.join(sorted(known))} "
                                   "(seed optional)")
        return cls(**data)

    def trials(self) -> Iterator[dict[str, float]]:
        """Each placement's parameters (SimConfig values), one trial after the other."""
        rng = np.random.default_rng(self.seed)
        fixed = {"tendon_stiffness": float(self.tendon_stiffness),
                 "initial_prestress": float(self.initial_prestress),
                 "equivalent_node_mass": float(self.equivalent_node_mass)}
        while True:
            yield {**fixed,
                   "actuation_factor": _draw("actuation_factor", self.actuation_mean,
                                             self.actuation_sd, rng),
                   "slope": _draw("slope", self.slope_mean, self.slope_sd, rng)}


def _in_range(parameter: str, v: float, name: str | None = None) -> None:
    lo, hi = UNCERTAIN[parameter].bounds
    if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
        raise HiddenRobotError(f"hidden robot: {name or parameter} {v!r} is outside "
                               f"{UNCERTAIN[parameter].range_text()}")


def _draw(parameter: str, mean: float, sd: float, rng: np.random.Generator) -> float:
    lo, hi = UNCERTAIN[parameter].bounds
    if sd == 0:
        return float(mean)
    return float(stats.truncnorm.rvs((lo - mean) / sd, (hi - mean) / sd, loc=mean, scale=sd,
                                     random_state=rng))
