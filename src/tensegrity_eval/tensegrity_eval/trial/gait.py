"""Rolling gaits and the gait library.

A rolling gait is (start face, expected final face, actuation dL of A1..A6 with unused
actuators at 0). Executing it: move the used actuators together to 200 mm + dL, wait
until settled, move all actuators back to 200 mm, wait until settled, read the face.

Through the symmetry group a gait defined from its canonical face (TC-6 or TO-5) runs
from any face of the same kind: :meth:`Gait.mapped_to` carries the actuation and the
expected face along the group element that takes the start face there.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH,
                                           ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_msgs_py.symmetry import element_mapping

import tensegrity_eval


GAIT_TYPES = ("TC-TO", "TO-TC")
#: Scale factors of the library: base gait, then 0.8 and 0.6 of its actuation.
SCALES = (1.0, 0.8, 0.6)
#: Actuator counts of the library's three families per type.
ACTUATOR_COUNTS = (3, 4, 5)


class GaitError(ValueError):
    """A gait or gait library that breaks the rules; the text says what to fix."""


@dataclass(frozen=True)
class Gait:
    """One rolling gait.

    Attributes:
        gait_id: library number (1..18).
        start_face / expected_face: face names; expected is adjacent to start.
        delta: actuation of A1..A6 [m] (0 = unused); 0.2 + delta must lie in 0.156-0.256 m.
        scale: 1.0 for a searched base gait, else the factor applied to ``base_id``.
        base_id: the searched gait this one is scaled from (itself for a base gait).
    """

    gait_id: int
    start_face: str
    expected_face: str
    delta: tuple[float, ...]
    scale: float = 1.0
    base_id: int | None = None

    def __post_init__(self):
        desc = robot_description()
        for f in (self.start_face, self.expected_face):
            desc.face(f)  # raises on unknown names
        if self.expected_face not in desc.neighbours(self.start_face):
            raise GaitError(f"gait {self.gait_id}: {self.expected_face} is not adjacent to "
                            f"{self.start_face}")
        if len(self.delta) != len(ACTUATOR_NAMES):
            raise GaitError(f"gait {self.gait_id}: delta needs 6 values (A1..A6), "
                            f"got {len(self.delta)}")
        for name, d in zip(ACTUATOR_NAMES, self.delta, strict=True):
            if not math.isfinite(d):
                raise GaitError(f"gait {self.gait_id}: actuation of {name} is {d!r}")
            L = ACTUATOR_REST_LENGTH + d
            if not ACTUATOR_MIN_LENGTH - 1e-12 <= L <= ACTUATOR_MAX_LENGTH + 1e-12:
                raise GaitError(f"gait {self.gait_id}: {name} at {L * 1e3:.1f} mm is outside "
                                "156-256 mm")

    @property
    def gait_type(self) -> str:
        return "TC-TO" if self.start_face.startswith("TC") else "TO-TC"

    @property
    def used(self) -> tuple[str, ...]:
        return tuple(n for n, d in zip(ACTUATOR_NAMES, self.delta, strict=True) if d != 0.0)

    @property
    def n_actuators(self) -> int:
        return len(self.used)

    def targets(self) -> dict[str, float]:
        """Target lengths of the used actuators [m]."""
        return {n: ACTUATOR_REST_LENGTH + d for n, d in zip(ACTUATOR_NAMES, self.delta, strict=True)
                if d != 0.0}

    def scaled(self, factor: float, gait_id: int) -> "Gait":
        """The same gait with every actuation multiplied by ``factor``."""
        return Gait(gait_id=gait_id, start_face=self.start_face, expected_face=self.expected_face,
                    delta=tuple(d * factor for d in self.delta), scale=self.scale * factor,
                    base_id=self.base_id if self.base_id is not None else self.gait_id)

    def mapped_to(self, face: str) -> "Gait":
        """The gait run from ``face`` (same kind as the start face) via the symmetry group."""
        g = element_mapping(self.start_face, face)
        return replace(self, start_face=face, expected_face=g.map_face(self.expected_face),
                       delta=g.map_actuation(self.delta))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready; ``delta_m`` in metres (JSON floats round-trip exactly)."""
        d = asdict(self)
        d["delta_m"] = list(d.pop("delta"))
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Gait":
        try:
            return cls(gait_id=int(d["gait_id"]), start_face=str(d["start_face"]),
                       expected_face=str(d["expected_face"]),
                       delta=tuple(float(x) for x in d["delta_m"]),
                       scale=float(d.get("scale", 1.0)),
                       base_id=None if d.get("base_id") is None else int(d["base_id"]))
        except KeyError as e:
            raise GaitError(f"gait entry lacks {e.args[0]!r}: {dict(d)}") from None
        except (TypeError, ValueError) as e:
            raise GaitError(f"gait entry {dict(d)}: {e}") from None


@dataclass
class GaitLibrary:
    """An ordered set of gaits with the provenance of their search."""

    gaits: list[Gait]
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        ids = [g.gait_id for g in self.gaits]
        if len(set(ids)) != len(ids):
            raise GaitError(f"duplicate gait ids in library: {ids}")

    def get(self, gait_id: int) -> Gait:
        for g in self.gaits:
            if g.gait_id == gait_id:
                return g
        raise GaitError(f"no gait {gait_id} in the library (ids "
                        f"{', '.join(str(g.gait_id) for g in self.gaits)})")

    def select(self, ids: Iterable[int] | None) -> list[Gait]:
        return list(self.gaits) if ids is None else [self.get(i) for i in ids]

    def save(self, path: str | Path) -> None:
        data = {"format": "tensegrity-gait-library/1", "units": {"delta_m": "m"},
                "provenance": self.provenance, "gaits": [g.as_dict() for g in self.gaits]}
        Path(path).write_text(json.dumps(data, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "GaitLibrary":
        """A library from a file, or a named library shipped with the package
        (:data:`LIBRARIES`: ``current``, ``v1-nested``, ...; its study set)."""
        path = library_path(path)
        try:
            data = json.loads(Path(path).read_text())
        except OSError as e:
            raise GaitError(f"cannot read gait library {path}: {e.strerror} (or name one "
                            f"shipped with the package: {', '.join(LIBRARIES)})") from None
        except json.JSONDecodeError as e:
            raise GaitError(f"gait library {path} is not valid JSON: {e}") from None
        if data.get("format") != "tensegrity-gait-library/1":
            raise GaitError(f"{path}: unknown format {data.get('format')!r}")
        return cls([Gait.from_dict(d) for d in data["gaits"]], dict(data.get("provenance", {})))


#: Named libraries shipped with the package: name -> (study set, directional library,
#: the navigator's transition model measured on that directional library) files in
#: config/. ``current`` is the one every command uses by default; ``v1-nested`` is the
#: first library (searched at a1fa2a8 without the necessity rule: its
#: 4-actuator gaits are its 3-actuator ones plus an inert actuator), kept so that the
#: verdicts it gave can be reproduced (docs/gaits.md "Library variants"). The
#: ``rule-*`` libraries are issue 39's arms: one search per necessity rule (none,
#: outcome, design) at an equal budget per cell, each start face searched on its own and
#: merged (``gaits merge``); no transition model was measured on them (None).
LIBRARIES: dict[str, tuple[str, str, str | None]] = {
    "current": ("gaits.json", "directional_gaits.json", "transition_model.json"),
    "v1-nested": ("gaits-v1-nested.json", "directional_gaits-v1-nested.json",
                  "transition_model-v1-nested.json"),
    "rule-none": ("gaits-rule-none.json", "directional_gaits-rule-none.json", None),
    "rule-outcome": ("gaits-rule-outcome.json", "directional_gaits-rule-outcome.json", None),
    "rule-design": ("gaits-rule-design.json", "directional_gaits-rule-design.json", None),
}


def library_path(spec: str | Path, directional: bool = False) -> Path:
    """The file of a library given by path or by name (:data:`LIBRARIES`)."""
    if isinstance(spec, str) and spec in LIBRARIES:
        study, directional_file, _ = LIBRARIES[spec]
        return default_library_path(directional_file if directional else study)
    return Path(spec)


def model_path(spec: str | Path = "current") -> Path:
    """The transition model given by path or by the name of the library it was measured
    on (:data:`LIBRARIES`; ``current`` = the packaged one)."""
    if isinstance(spec, str) and spec in LIBRARIES:
        name = LIBRARIES[spec][2]
        if name is None:
            raise GaitError(f"no transition model was measured on the library {spec}; "
                            f"measure one with `tensegrity-eval plan-model --library {spec}`")
        return default_library_path(name)
    return Path(spec)


def default_library_path(name: str = "gaits.json") -> Path:
    """A library shipped with the package (config/gaits.json: the study set;
    config/directional_gaits.json: the directional library), source or installed."""
    source = Path(tensegrity_eval.__file__).resolve().parent.parent  # src/tensegrity_eval
    candidates = [source / "config" / name]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("tensegrity_eval")) / "config" /
                          name)
    except Exception:  # noqa: BLE001 - not in a sourced ROS workspace (ImportError, or the package not found)
        pass
    for c in candidates:
        if c.exists():
            return c
    raise GaitError(f"no gait library found (config/{name}); run "
                    "`tensegrity-eval gaits search` to make one")


def library_table(lib: GaitLibrary) -> str:
    """A plain-text table: id, type, start, expected final, actuators used, scale, dL [mm]."""
    head = (f"{'id':>3} {'type':<6} {'start':<6} {'final':<6} {'n':>2} {'used':<16} "
            f"{'scale':>5}  " + " ".join(f"{n + ' [mm]':>9}" for n in ACTUATOR_NAMES))
    lines = [head, "-" * len(head)]
    for g in lib.gaits:
        lines.append(f"{g.gait_id:>3} {g.gait_type:<6} {g.start_face:<6} {g.expected_face:<6} "
                     f"{g.n_actuators:>2} {','.join(g.used):<16} {g.scale:>5.2f}  " +
                     " ".join(f"{d * 1e3:>9.1f}" for d in g.delta))
    return "\n".join(lines)


def directional_table(lib: GaitLibrary) -> str:
    """The directional library: per gait its direction on the slope, mean displacement
    and independent robustness (from the provenance the search recorded)."""
    meta = {m["gait_id"]: m for m in lib.provenance.get("gaits", [])}
    head = (f"{'id':>4} {'start':<6} {'final':<6} {'n':>2} {'direction':<9} {'angle':>7} "
            f"{'dist [mm]':>9} {'robust':>7} {'95 % CI':<13} {'search':>6}  dL A1..A6 [mm]")
    lines = [head, "-" * len(head)]
    for g in lib.gaits:
        m = meta.get(g.gait_id, {})
        ev = m.get("evaluation", {})
        rate = f"{ev['successes']}/{ev['trials']}" if ev else "-"
        ci = f"[{ev['ci_low']:.2f}, {ev['ci_high']:.2f}]" if ev else "-"
        srch = (f"{m['search_successes']}/{m['search_samples']}" if m else "-")
        dist = ev.get("distance_m", math.nan) * 1e3 if ev else math.nan
        lines.append(f"{g.gait_id:>4} {g.start_face:<6} {g.expected_face:<6} {g.n_actuators:>2} "
                     f"{ev.get('direction', '-'):<9} {ev.get('angle_deg', math.nan):>6.1f}d "
                     f"{dist:>9.1f} {rate:>7} {ci:<13} {srch:>6}  "
                     + " ".join(f"{d * 1e3:.1f}" for d in g.delta))
    return "\n".join(lines)
