"""The transition model of the directional gaits: the robot's pose on the ground (its face
and heading, from the node positions), what one gait measured from its canonical face
does (:class:`GaitResponse`), and how it transfers by the symmetry to any face, heading
and slope direction (:class:`TransitionModel`: the landings and their probabilities).
The model's equations are in :mod:`.planner`'s docstring and docs/navigation.md.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tensegrity_msgs_py.imu import body_rotation
from tensegrity_msgs_py.symmetry import canonical_face, element_mapping
from tensegrity_sim.engine import placement_rotation

from tensegrity_eval.trial.gait import LIBRARIES, Gait, GaitError, model_path


MIRROR = np.diag([1.0, -1.0, 1.0])


MODEL_FORMAT = "tensegrity-transition-model/1"


class PlannerError(ValueError):
    """A goal or model the planner cannot use; the text says why and what to do."""


@lru_cache(maxsize=None)
def placement(face: str) -> np.ndarray:
    """The twin's placement rotation of ``face`` (read-only; raises for an unknown face)."""
    r = placement_rotation(face)
    r.setflags(write=False)
    return r


@lru_cache(maxsize=None)
def _mapping(canon: str, face: str):
    return element_mapping(canon, face)


def rot_z(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def attitude(nodes: np.ndarray) -> np.ndarray:
    """Rotation taking the reference shape onto ``nodes`` (12 x 3), least squares (the
    Kabsch fit the IMU model uses too: tensegrity_msgs_py.imu.body_rotation)."""
    return body_rotation(nodes)


def yaw_of(rel: np.ndarray) -> float:
    """Heading of a rotation that (nearly) fixes the vertical [rad]."""
    return math.atan2(rel[1, 0] - rel[0, 1], rel[0, 0] + rel[1, 1])


def heading(face: str, nodes: np.ndarray) -> float:
    """The heading psi of the robot resting on ``face`` with these node positions."""
    return yaw_of(attitude(nodes) @ placement(face).T)


# ---- the measured response of one directional gait ---------------------------------------
@dataclass(frozen=True)
class GaitResponse:
    """A canonical directional gait measured at several slope directions theta_c [rad]."""

    gait: Gait
    directions: tuple[float, ...]
    p: tuple[float, ...]
    ci: tuple[tuple[float, float], ...]
    displacement: tuple[tuple[float, float], ...]  # mean of successes [m]
    end_yaw: tuple[float, ...]  # heading on the expected face after success, relative to
    #                              the start heading [rad]
    failures: tuple[dict[str, int], ...]  # where failures ended (face -> count)
    trials: tuple[int, ...]
    #: per direction: where failures ended (face -> (dx, dy, end yaw)), the mean motion of
    #: the failures that ended there, relative to the start heading [m, rad]; empty in
    #: models measured before it was recorded (a failure then counts as staying put)
    failure_motion: tuple[dict[str, tuple[float, float, float]], ...] = ()

    def _neighbours(self, theta_c: float) -> tuple[int, int, float]:
        """The measured directions either side of ``theta_c`` and the weight of the
        second (periodic linear interpolation)."""
        th = np.array([wrap_angle(d) for d in self.directions])  # e.g. 270 deg is -90 deg
        order = np.argsort(th)
        th = th[order]
        x = wrap_angle(theta_c)
        ext = np.concatenate((th[-1:] - 2 * math.pi, th, th[:1] + 2 * math.pi))
        idx = np.concatenate((order[-1:], order, order[:1]))
        k = int(np.searchsorted(ext, x, side="right")) - 1
        k = min(max(k, 0), len(ext) - 2)
        w = (x - ext[k]) / (ext[k + 1] - ext[k]) if ext[k + 1] > ext[k] else 0.0
        return int(idx[k]), int(idx[k + 1]), float(w)

    def at(self, theta_c: float) -> tuple[float, np.ndarray, float]:
        """(p, displacement (2,), end yaw) at slope direction ``theta_c``, periodic
        linear interpolation between the measured directions."""
        i, j, w = self._neighbours(theta_c)
        p = (1 - w) * self.p[i] + w * self.p[j]
        d = (1 - w) * np.array(self.displacement[i]) + w * np.array(self.displacement[j])
        yi, yj = self.end_yaw[i], self.end_yaw[j]
        yaw = yi + w * wrap_angle(yj - yi)
        return float(p), d, float(wrap_angle(yaw))

    def failures_at(self, theta_c: float) -> list[tuple[str, float, np.ndarray, float]]:
        """Where a failure at slope direction ``theta_c`` ends: (face, share of the
        failures, mean displacement (2,), mean end yaw), the two neighbouring measured
        directions mixed by their interpolation weights. Empty when nothing failed."""
        i, j, w = self._neighbours(theta_c)
        mixed: dict[str, list] = {}
        for k, wk in ((i, 1.0 - w), (j, w)):
            n = sum(self.failures[k].values())
            if wk <= 0 or n == 0:
                continue
            motion = self.failure_motion[k] if self.failure_motion else {}
            for face, count in self.failures[k].items():
                dx, dy, yaw = motion.get(face, (0.0, 0.0, 0.0))
                m = mixed.setdefault(face, [0.0, np.zeros(2), 0.0, 0.0])
                share = wk * count / n
                m[0] += share
                m[1] = m[1] + share * np.array((dx, dy))
                m[2] += share * math.sin(yaw)
                m[3] += share * math.cos(yaw)
        total = sum(m[0] for m in mixed.values())
        return [(face, m[0] / total, m[1] / m[0], math.atan2(m[2], m[3]))
                for face, m in sorted(mixed.items())] if total > 0 else []

    def as_dict(self) -> dict[str, Any]:
        return {"gait": self.gait.as_dict(), "directions_rad": list(self.directions),
                "p": list(self.p), "ci": [list(c) for c in self.ci],
                "displacement_m": [list(d) for d in self.displacement],
                "end_yaw_rad": list(self.end_yaw), "failures": list(self.failures),
                "trials": list(self.trials),
                "failure_motion": [{f: list(v) for f, v in m.items()}
                                   for m in self.failure_motion]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "GaitResponse":
        return cls(Gait.from_dict(d["gait"]), tuple(d["directions_rad"]), tuple(d["p"]),
                   tuple(tuple(c) for c in d["ci"]),
                   tuple(tuple(x) for x in d["displacement_m"]), tuple(d["end_yaw_rad"]),
                   tuple(dict(f) for f in d["failures"]), tuple(d["trials"]),
                   tuple({f: tuple(v) for f, v in m.items()}
                         for m in d.get("failure_motion", ())))


@dataclass(frozen=True)
class Landing:
    """Where a gait that fails tends to end, as the model predicts it."""

    face: str
    share: float  # of the failures
    heading: float  # [rad]
    displacement: np.ndarray  # world frame [m]


@dataclass(frozen=True)
class Transition:
    """One gait available at a state, as the model predicts it."""

    gait: Gait  # mapped to the current face
    source_id: int  # the directional gait it comes from
    p: float
    next_face: str
    next_heading: float
    displacement: np.ndarray  # world frame [m]
    failures: tuple[Landing, ...] = ()  # where it ends when it fails

    def landing(self, face: str) -> Landing | None:
        """The predicted end of this gait on ``face``: the success or a failure end."""
        if face == self.next_face:
            return Landing(face, self.p, self.next_heading, self.displacement)
        return next((f for f in self.failures if f.face == face), None)


@dataclass
class TransitionModel:
    """Directional gaits with their measured responses, on one slope."""

    responses: list[GaitResponse]
    slope: float  # [rad]
    slope_direction: float = 0.0  # world direction the ground falls towards [rad]
    provenance: dict[str, Any] = field(default_factory=dict)

    def options(self, face: str, psi: float, exclude: frozenset = frozenset(),
                failures: bool = True) -> list[Transition]:
        """Every gait that can run from ``face`` at heading ``psi`` (its kind's gaits);
        ``failures``: with where each tends to end when it fails (the recovery pricing
        and dead reckoning need them; leaving them out makes a plan ~3x cheaper)."""
        canon = canonical_face(face)
        g = _mapping(canon, face)
        m = np.eye(3) if g.proper else MIRROR
        rz = rot_z(psi)

        def mapped(end: str, yaw: float, d) -> tuple[str, float, np.ndarray]:
            """(face, heading, world displacement) of an end on canonical face ``end``."""
            nxt = g.map_face(end)
            after = rz @ m @ rot_z(yaw) @ placement(end) @ g.matrix.T
            return (nxt, yaw_of(after @ placement(nxt).T),
                    (rz @ m @ np.array((d[0], d[1], 0.0)))[:2])

        out = []
        for r in self.responses:
            if r.gait.start_face != canon or r.gait.gait_id in exclude:
                continue
            theta_c = (self.slope_direction - psi) if g.proper else (psi - self.slope_direction)
            p, d, end_yaw = r.at(theta_c)
            nxt, psi2, disp = mapped(r.gait.expected_face, end_yaw, d)
            fails = tuple(Landing(f2, share, h2, d2) for f, share, fd, fy in r.failures_at(theta_c)
                          for f2, h2, d2 in (mapped(f, fy, fd),)) if failures else ()
            out.append(Transition(r.gait.mapped_to(face), r.gait.gait_id, p, nxt, psi2, disp,
                                  fails))
        return out

    def max_step(self) -> float:
        return max(math.hypot(*d) for r in self.responses for d in r.displacement)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps({
            "format": MODEL_FORMAT, "units": {"angles": "rad", "lengths": "m"},
            "slope_rad": self.slope, "slope_direction_rad": self.slope_direction,
            "provenance": self.provenance, "gaits": [r.as_dict() for r in self.responses]},
            indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "TransitionModel":
        """A model from a file, or the one shipped with a named library
        (:data:`tensegrity_eval.trial.gait.LIBRARIES`: ``current``, ``v1-nested``)."""
        try:
            path = model_path(path)
        except GaitError as e:
            raise PlannerError(str(e)) from None
        try:
            d = json.loads(Path(path).read_text())
        except OSError as e:
            raise PlannerError(f"cannot read transition model {path}: {e.strerror}; build one "
                               "with `tensegrity-eval plan-model`, or name one shipped with "
                               f"the package: {', '.join(LIBRARIES)}") from None
        except json.JSONDecodeError as e:
            raise PlannerError(f"transition model {path} is not valid JSON: {e}") from None
        if d.get("format") != MODEL_FORMAT:
            raise PlannerError(f"{path}: unknown format {d.get('format')!r}")
        return cls([GaitResponse.from_dict(x) for x in d["gaits"]], float(d["slope_rad"]),
                   float(d.get("slope_direction_rad", 0.0)), dict(d.get("provenance", {})))
