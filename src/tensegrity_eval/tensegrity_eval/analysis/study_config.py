"""A study's config: the YAML (``src/tensegrity_eval/config/study.yaml``), every field
checked before any trial runs (:func:`load_study_config`, each refusal naming its
field), into a :class:`StudyConfig`; the folder of each of its campaigns.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from tensegrity_msgs_py import parameters as P
from tensegrity_sim.config import ACTUATION_MODES
from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE, ENGINE_NAMES

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.runtime.executors import EXECUTORS
from tensegrity_eval.trial.gait import (Gait, GaitError, GaitLibrary, LIBRARIES,
                                        default_library_path, library_path)


PARAMETERS = tuple(P.UNCERTAIN)


class StudyConfigError(ValueError):
    """A study config field that cannot be run; the message names the field."""


@dataclass(frozen=True)
class StudyConfig:
    library: GaitLibrary
    library_path: str
    gait_ids: list[int]
    samples: int = 50
    seed: int = seeds.CAMPAIGN
    workers: int = 2
    std_factors: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)
    magnitude_samples: int = 50
    sobol_gaits: tuple[int, ...] = ()
    sobol_n: int = 256
    sobol_n_start: int = 64
    sobol_max_ci_width: float = 0.1
    sobol_seed: int = seeds.SOBOL
    ci_halfwidth: float = 0.10
    raw: dict = field(default_factory=dict)
    #: the engines the campaign runs on, the first also the in-process parts' (magnitude,
    #: Sobol'); two: the campaign on each, compared trial by trial (engines.md)
    physics: tuple[str, ...] = (DEFAULT_ENGINE,)
    #: the actuation designs the campaign runs under (docs/parameters.md), the first the
    #: primary (its tables fill findings.md); per_actuator at ``actuation_correlation``
    designs: tuple[str, ...] = ("shared",)
    actuation_correlation: float = 0.0
    #: where the campaigns run: through the ROS graph (the default: the sim nodes and
    #: their logs, as ``tensegrity-eval campaign``) or in-process (``local``/``dask``:
    #: the same trials bit for bit, tests/test_executors.py, at a fraction of the wall)
    executor: str = "graph"
    #: the YAML the config was read from (None: the packaged defaults), for provenance
    source: str | None = None
    #: folders of F1-per-direction studies (``python -m tests.f1_directions``) whose
    #: verdict per direction findings.md sets beside the study set's F1 (make study:
    #: docs/study/f1_directions and docs/study/f1_scales); none: no such section
    f1_directions: tuple[str, ...] = ()

    @property
    def library_name(self) -> str:
        """The library as findings.csv names it: its shipped name, else its file name."""
        for name in LIBRARIES:
            if Path(library_path(name)).resolve() == Path(self.library_path).resolve():
                return name
        return Path(self.library_path).name

    def design_label(self, design: str) -> str:
        return design if design == "shared" else f"{design} rho {self.actuation_correlation:g}"

    def base_gaits(self) -> list[Gait]:
        return [g for g in self.library.select(self.gait_ids) if g.scale == 1.0]


_DEFAULTS: dict[str, Any] = {
    "library": None, "gaits": "all", "samples": 50, "seed": seeds.CAMPAIGN, "workers": 2,
    "magnitude": {"std_factors": [0.1, 0.2, 0.3, 0.4, 0.5], "samples": 50},
    "sobol": {"gaits": "auto", "n": 256, "n_start": 64, "max_ci_width": 0.1,
              "seed": seeds.SOBOL},
    "ci_halfwidth": 0.10,
    "physics": DEFAULT_ENGINE,
    "actuation": "shared",
    "actuation_correlation": 0.0,
    "executor": "graph",
    "f1_directions": [],
}


#: ``physics: both``: the two compared engines, the design's first (the in-process parts
#: run on it).
BOTH = COMPARED_ENGINES


def _need(ok: bool, name: str, msg: str) -> None:
    if not ok:
        raise StudyConfigError(f"study config field '{name}': {msg}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _read_study_yaml(path: str | Path | None) -> dict[str, Any]:
    """The study file's fields (none without a file)."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            loaded = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except OSError as e:
            raise StudyConfigError(f"cannot read study config {path}: {e.strerror}") from None
        except yaml.YAMLError as e:
            raise StudyConfigError(f"study config {path} is not valid YAML: {e}") from None
        _need(isinstance(loaded, dict) or loaded is None, "(top level)", "must be a mapping")
        data = dict(loaded or {})
    return data


def _study_gaits(d: Mapping[str, Any]) -> tuple[GaitLibrary, str, list[int]]:
    """The library and the gait ids the study runs."""
    lib_path = str(library_path(d["library"])) if d["library"] else str(default_library_path())
    try:
        lib = GaitLibrary.load(lib_path)
    except GaitError as e:
        raise StudyConfigError(f"study config field 'library': {e}") from None
    ids = [g.gait_id for g in lib.gaits]
    if d["gaits"] == "all":
        gait_ids = ids
    else:
        _need(isinstance(d["gaits"], list) and bool(d["gaits"])
              and all(_is_int(g) for g in d["gaits"]),
              "gaits", "'all' or a non-empty list of gait ids")
        gait_ids = list(d["gaits"])
        unknown_g = [g for g in gait_ids if g not in ids]
        _need(not unknown_g, "gaits", f"unknown gait id(s) {unknown_g} (library has "
              f"{min(ids)}..{max(ids)})")
    return lib, lib_path, gait_ids


def _magnitude_section(m: Mapping[str, Any]) -> Mapping[str, Any]:
    """The checked ``magnitude`` section."""
    _need(isinstance(m["std_factors"], list) and bool(m["std_factors"]), "magnitude.std_factors",
          "a non-empty list of factors")
    for f in m["std_factors"]:
        _need(isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f)
              and f > 0, "magnitude.std_factors", f"every std factor must be > 0, got {f!r}")
    _need(_is_int(m["samples"]) and m["samples"] >= 2, "magnitude.samples",
          f"an integer >= 2, got {m['samples']!r}")
    return m


def _sobol_section(s: Mapping[str, Any], lib: GaitLibrary, gait_ids: Sequence[int]) -> list[int]:
    """Check the ``sobol`` section; returns the gaits to analyse."""
    ids = [g.gait_id for g in lib.gaits]
    for k in ("n", "n_start"):
        v = s[k]
        _need(_is_int(v) and v >= 16 and v & (v - 1) == 0, f"sobol.{k}",
              f"SALib's Sobol' design needs a power of 2 >= 16, got {v!r}")
    _need(s["n_start"] <= s["n"], "sobol.n_start", "must not exceed sobol.n")
    _need(isinstance(s["max_ci_width"], (int, float)) and 0 < s["max_ci_width"] <= 1,
          "sobol.max_ci_width", "a width in (0, 1]")
    if s["gaits"] == "auto":
        # one gait per type: the middle actuator count of each type's base gaits
        sob: list[int] = []
        for t in ("TC-TO", "TO-TC"):
            bs = sorted((g for g in lib.select(gait_ids) if g.scale == 1.0 and g.gait_type == t),
                        key=lambda g: g.n_actuators)
            if bs:
                sob.append(bs[len(bs) // 2].gait_id)
    else:
        _need(isinstance(s["gaits"], list) and all(_is_int(g) for g in s["gaits"]),
              "sobol.gaits", "'auto' or a list of gait ids")
        sob = list(s["gaits"])
        unknown_s = [g for g in sob if g not in ids]
        _need(not unknown_s, "sobol.gaits", f"unknown gait id(s) {unknown_s}")
    return sob


def load_study_config(path: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None) -> StudyConfig:
    """Read and check a study config (YAML); every problem fails here, before any trial."""
    data = _read_study_yaml(path)
    for k, v in (overrides or {}).items():
        if v is not None:
            data[k] = v
    if "engine" in data:  # the old name of executor
        _need("executor" not in data, "engine", "the old name of executor: give one of them")
        warnings.warn("study config: 'engine' is the old name of 'executor' (where the "
                      "campaigns run; the physics engine is 'physics'): read as executor",
                      UserWarning, stacklevel=2)
        data["executor"] = data.pop("engine")
    unknown = set(data) - set(_DEFAULTS)
    _need(not unknown, ", ".join(sorted(unknown)) or "?", "unknown field (known: "
          + ", ".join(_DEFAULTS) + ")")
    d = {**_DEFAULTS, **data}
    for sect in ("magnitude", "sobol"):
        _need(isinstance(d[sect], dict), sect, "must be a mapping")
        bad = set(d[sect]) - set(_DEFAULTS[sect])
        _need(not bad, f"{sect}.{sorted(bad)[0] if bad else ''}",
              f"unknown field (known: {', '.join(_DEFAULTS[sect])})")
        d[sect] = {**_DEFAULTS[sect], **d[sect]}
    lib, lib_path, gait_ids = _study_gaits(d)
    for k, lo in (("samples", 2), ("workers", 1)):
        _need(_is_int(d[k]) and d[k] >= lo, k, f"an integer >= {lo}, got {d[k]!r}")
    _need(_is_int(d["seed"]), "seed", f"an integer, got {d['seed']!r}")
    m = _magnitude_section(d["magnitude"])
    s = d["sobol"]
    sob = _sobol_section(s, lib, gait_ids)
    base_ids = [g.gait_id for g in lib.select(gait_ids) if g.scale == 1.0]
    _need(isinstance(d["ci_halfwidth"], (int, float)) and 0 < d["ci_halfwidth"] < 0.5,
          "ci_halfwidth", "a half-width in (0, 0.5)")
    _need(bool(base_ids), "gaits", "the study needs at least one base gait (scale 1.0)")
    return StudyConfig(lib, lib_path, gait_ids, d["samples"], d["seed"], d["workers"],
                       tuple(float(f) for f in m["std_factors"]), m["samples"], tuple(sob),
                       s["n"], s["n_start"], float(s["max_ci_width"]), int(s["seed"]),
                       float(d["ci_halfwidth"]), d, _physics(d["physics"]),
                       *_designs(d["actuation"], d["actuation_correlation"]),
                       _campaign_executor(d["executor"]), None if path is None else str(path),
                       _f1_directions(d["f1_directions"]))


def _f1_directions(v: Any) -> tuple[str, ...]:
    """The ``f1_directions`` field: folders (a list, or one comma-separated string), each
    holding at least one F1 direction study, checked here, before any trial."""
    dirs = [x for x in v.split(",") if x] if isinstance(v, str) else v
    _need(isinstance(dirs, (list, tuple)) and all(isinstance(x, str) for x in dirs),
          "f1_directions", f"a list of folders, got {v!r}")
    for x in dirs:
        _need(any(Path(x).glob("*/*/f1_run.json")), "f1_directions",
              f"{x} holds no F1 direction study (<search>/<direction>/f1_run.json; "
              "python -m tests.f1_directions writes them)")
    return tuple(dirs)


def _campaign_executor(v: Any) -> str:
    _need(v in EXECUTORS, "executor", f"one of {', '.join(EXECUTORS)}, got {v!r}")
    return str(v)


def _designs(v: Any, corr: Any) -> tuple[tuple[str, ...], float]:
    """The ``actuation`` field (a design or a list of them) and its correlation."""
    designs = (v,) if isinstance(v, str) else v
    _need(isinstance(designs, (list, tuple)) and bool(designs)
          and len(set(designs)) == len(designs) and all(x in ACTUATION_MODES for x in designs),
          "actuation", f"one of {', '.join(ACTUATION_MODES)} or a list of them; got {v!r}")
    _need(isinstance(corr, (int, float)) and not isinstance(corr, bool) and 0 <= corr <= 1,
          "actuation_correlation", f"a correlation in [0, 1], got {corr!r}")
    return tuple(designs), float(corr)


def _physics(v: Any) -> tuple[str, ...]:
    """The ``physics`` field: an engine, ``both``, or a list of two engines."""
    engines = BOTH if v == "both" else (v,) if isinstance(v, str) else v
    _need(isinstance(engines, (list, tuple)) and 1 <= len(engines) <= 2
          and len(set(engines)) == len(engines) and all(e in ENGINE_NAMES for e in engines),
          "physics", f"one of {', '.join(ENGINE_NAMES)}, 'both', or a list of two engines; "
          f"got {v!r}")
    return tuple(engines)


def campaign_dir(cfg: StudyConfig, physics: str, design: str | None = None) -> str:
    """The campaign's folder under the study's ``--out``: ``robustness`` for the first
    engine (as a one-engine study has it), ``robustness-<engine>`` for the second; a
    design after the first adds ``-<design>``."""
    return campaign_folder(cfg.physics, cfg.designs, physics, design)


def campaign_folder(engines: Sequence[str], designs: Sequence[str], physics: str,
                    design: str | None = None) -> str:
    """:func:`campaign_dir` of a study that ran on ``engines`` under ``designs`` (each
    list's first the primary), for a reader that has those lists but no StudyConfig."""
    name = "robustness" if physics == engines[0] else f"robustness-{physics}"
    return name if design in (None, designs[0]) else f"{name}-{design}"


def physics_arg(engines: Sequence[str]) -> str:
    return "both" if tuple(engines) == BOTH else ",".join(engines)
