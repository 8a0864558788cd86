"""The robustness study as one command: the paper's campaign and findings, and what the
paper left open.

``tensegrity-eval study`` (``make study``):

1. the robustness campaign of the study set (18 gaits x ``samples``) **through the ROS
   graph** (sim nodes, MCAP logs: the same code path as ``tensegrity-eval campaign``);
2. F1-F3 tested with statistics (:mod:`tensegrity_eval.analysis.findings`) -> ``findings.csv``,
   ``findings.md``, ``findings.png``, with the failure modes of every gait;
3. robustness vs uncertainty magnitude: every base gait at std = f x design for each
   ``magnitude.std_factors`` (in-process twin, the campaign's sampler and seed) ->
   ``magnitude.csv``, ``magnitude.png``;
4. first-order and total Sobol indices of success and of travel per gait type (SALib,
   Saltelli/Sobol' design in the unit cube mapped through the campaign's marginals, N
   doubled from ``sobol.n_start`` until every 95 % bootstrap CI is at most
   ``sobol.max_ci_width`` wide or N reaches ``sobol.n``), next to the one-at-a-time
   tornado ranking -> ``sobol.csv``, ``sobol.md``;
5. how many samples a user needs: per gait, the sample count at which the Wilson 95 %
   CI of its observed rate is +-``ci_halfwidth``.

Everything is written to ``--out``; the summary files (not the trial logs) are copied to
``--docs`` when given (``make study`` uses ``docs/study``).
"""
from __future__ import annotations

import math
import warnings
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_msgs_py import parameters as P
from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE, ENGINE_NAMES

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.trial.gait import Gait, GaitError, GaitLibrary, default_library_path
from tensegrity_eval.analysis.stats import wilson_interval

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

    @property
    def library_name(self) -> str:
        """The library as findings.csv names it: its shipped name, else its file name."""
        from tensegrity_eval.trial.gait import LIBRARIES, library_path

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
    from tensegrity_eval.trial.gait import library_path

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
                       _campaign_executor(d["executor"]), None if path is None else str(path))


def _campaign_executor(v: Any) -> str:
    from tensegrity_eval.runtime.executors import EXECUTORS

    _need(v in EXECUTORS, "executor", f"one of {', '.join(EXECUTORS)}, got {v!r}")
    return str(v)


def _designs(v: Any, corr: Any) -> tuple[tuple[str, ...], float]:
    """The ``actuation`` field (a design or a list of them) and its correlation."""
    from tensegrity_sim.config import ACTUATION_MODES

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
    name = "robustness" if physics == cfg.physics[0] else f"robustness-{physics}"
    return name if design in (None, cfg.designs[0]) else f"{name}-{design}"


# ---- 3. uncertainty magnitude -------------------------------------------------------------
def magnitude_sweep(cfg: StudyConfig, pool, per_sample: dict | None = None) -> list[dict]:
    """Success rate of every base gait for each std factor (in-process twin). The
    per-sample outcomes go to ``per_sample[(std_factor, gait_id)]`` when given."""
    from tensegrity_eval.search.racing import evaluate, uncertainty_samples

    rows = []
    for f in cfg.std_factors:
        samples = uncertainty_samples(cfg.seed, cfg.magnitude_samples, f)
        for g in cfg.base_gaits():
            probes: list = []
            ev = evaluate(pool, g, samples, probes)
            if per_sample is not None:
                per_sample[(f, g.gait_id)] = [p.outcome for p in probes]
            rows.append({"gait_id": g.gait_id, "type": g.gait_type, "n": g.n_actuators,
                         "std_factor": f, "successes": ev["successes"], "trials": ev["trials"],
                         "infeasible": ev["infeasible"], "rate": round(ev["rate"], 4),
                         "ci_low": ev["ci_low"], "ci_high": ev["ci_high"]})
    return rows


def plot_magnitude(rows: Sequence[Mapping], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4))
    for gid in sorted({r["gait_id"] for r in rows}):
        rs = [r for r in rows if r["gait_id"] == gid]
        x = [r["std_factor"] for r in rs]
        y = [r["rate"] for r in rs]
        err = [[r["rate"] - r["ci_low"] for r in rs], [r["ci_high"] - r["rate"] for r in rs]]
        ax.errorbar(x, y, yerr=err, capsize=3, marker="o" if rs[0]["type"] == "TC-TO" else "s",
                    label=f"gait {gid} ({rs[0]['type']}, n={rs[0]['n']})")
    ax.set_xlabel("parameter std / design value")
    ax.set_ylabel("success rate (95 % Wilson CI)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- 4. Sobol indices ---------------------------------------------------------------------
def sobol_problem(names: Sequence[str] = PARAMETERS,
                  groups: Sequence[str] | None = None) -> dict:
    """SALib's problem over unit-cube inputs ``names``; ``groups`` (one label per input)
    makes the indices those of the groups (SALib's grouped Saltelli design)."""
    problem: dict[str, Any] = {"num_vars": len(names), "names": list(names),
                               "bounds": [[0.0, 1.0]] * len(names)}
    if groups is not None:
        if len(groups) != len(names):
            raise StudyConfigError(f"{len(groups)} group labels for {len(names)} inputs")
        problem["groups"] = list(groups)
    return problem


def twin_outputs(pool, gait: Gait):
    """The study's model for Sobol' indices: run ``gait`` on each parameter set in the
    in-process twin; returns (success 0/1, travel [m], outcome) per set."""
    from tensegrity_eval.search.racing import probe_trial

    def run(params: Sequence[Mapping[str, float]]) -> list[tuple[float, float, str]]:
        probes = pool.map(probe_trial, [(gait.delta, gait.start_face, gait.expected_face, p)
                                        for p in params])
        return [(float(p.outcome == TrialOutcome.SUCCESS),
                 math.hypot(p.dx, p.dy) if math.isfinite(p.dx) else 0.0, p.outcome)
                for p in probes]
    return run


def sobol_indices(cfg: StudyConfig, pool, gait: Gait, say=print, model=None,
                  names: Sequence[str] = PARAMETERS, to_params=None,
                  groups: Sequence[str] | None = None) -> dict[str, Any]:
    """Sobol' indices of success and travel for ``gait``, N doubled until the CIs are
    narrow enough (or N = sobol_n). Inputs are the unit-cube coordinates of the
    campaign's sampler (the prestress coordinate is its quantile *given* the stiffness:
    the only way to keep the inputs independent, as Sobol' indices need). A sample on
    which the robot cannot stand counts as a failure with travel 0 (the design must stay
    complete); how many there were is reported. ``names`` and ``to_params`` (unit-cube
    points (N x len(names)) -> parameter sets) widen the inputs beyond the five
    (:func:`model_form_sobol`); the default is the five through the campaign's sampler.
    With ``groups`` (a label per input) the indices are the groups', ``names`` of the
    result the groups in first-seen order (:func:`model_form_group_sobol`)."""
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    from tensegrity_eval.campaigns.sampling import default_marginals, samples_from_unit

    model = model or twin_outputs(pool, gait)
    problem = sobol_problem(names, groups)
    marg = default_marginals()
    if to_params is None:
        def to_params(X):
            return [s.values for s in samples_from_unit(X, marg)]
    cache: dict[bytes, tuple[float, float, str]] = {}
    n = cfg.sobol_n_start
    while True:
        X = sobol_sample.sample(problem, n, calc_second_order=False, scramble=True,
                                seed=cfg.sobol_seed)
        todo = [x for x in X if x.tobytes() not in cache]
        params = to_params(np.array(todo)) if todo else []
        for x, out in zip(todo, model(params), strict=True):
            cache[x.tobytes()] = out
        Y = np.array([cache[x.tobytes()][:2] for x in X])
        res: dict[str, Any] = {}
        width = 0.0
        for k, name in enumerate(("success", "travel")):
            y = Y[:, k]
            if np.var(y) == 0:
                res[name] = None  # constant output: no variance to apportion
                continue
            si = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=1000,
                                       conf_level=0.95, seed=cfg.sobol_seed)
            res[name] = {key: [float(v) for v in si[key]]
                         for key in ("S1", "S1_conf", "ST", "ST_conf")}
            width = max(width, 2 * max(res[name]["S1_conf"] + res[name]["ST_conf"]))
        outcomes = [cache[x.tobytes()][2] for x in X]
        say(f"sobol gait {gait.gait_id}: N={n} ({len(X)} trials), widest 95 % CI {width:.3f}")
        if width <= cfg.sobol_max_ci_width or n >= cfg.sobol_n:
            return {"gait_id": gait.gait_id, "type": gait.gait_type, "N": n, "trials": len(X),
                    "widest_ci": width, "target_ci": cfg.sobol_max_ci_width,
                    "converged": width <= cfg.sobol_max_ci_width,
                    "infeasible": outcomes.count("infeasible"),
                    "success_rate": float(Y[:, 0].mean()), "indices": res,
                    "names": list(dict.fromkeys(groups)) if groups is not None else list(names)}
        n *= 2


def tornado(pool, gait: Gait) -> dict[str, dict[str, float]]:
    """One-at-a-time p10/p90 runs of ``gait`` (the campaign's sensitivity design):
    per parameter the travel swing |travel(p90) - travel(p10)| [m] and the successes."""
    from tensegrity_eval.campaigns.sampling import buildable, default_marginals, percentile_values
    from tensegrity_eval.search.racing import probe_trial

    pv = percentile_values(default_marginals(), [10, 90])
    tasks, keys = [], []
    for name in PARAMETERS:
        for pct in (10, 90):
            vals, _ = buildable({**P.design_values(), name: pv[name][pct]})
            tasks.append((gait.delta, gait.start_face, gait.expected_face, vals))
            keys.append((name, pct))
    probes = pool.map(probe_trial, tasks)
    out: dict[str, dict[str, float]] = {name: {} for name in PARAMETERS}
    for (name, pct), p in zip(keys, probes, strict=True):
        out[name][f"travel_p{pct}"] = math.hypot(p.dx, p.dy) if math.isfinite(p.dx) else 0.0
        out[name][f"success_p{pct}"] = float(p.outcome == TrialOutcome.SUCCESS)
    for name in PARAMETERS:
        o = out[name]
        o["swing"] = abs(o["travel_p90"] - o["travel_p10"])
    return out


# ---- model-form sensitivity: how much of a gait's robustness is the model ----------------------
def model_form_tornado(pool, gait: Gait, samples: Sequence[Mapping[str, float]],
                       factors: Sequence[str] | None = None,
                       parameters: Sequence[str] = PARAMETERS,
                       marginals: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One-at-a-time sensitivity of ``gait``'s success to the twin's model-form factors
    next to the five parameters (docs/parameters.md "Model-form factors").

    Over ``samples`` (the campaign's parameter sets, SI; the twin's own model: lumped
    masses, rigid contact, friction 0.8, 1 mm rolling resistance -- the baseline), each
    model-form factor of ``factors`` (default: all) at the low and the high end of its
    default marginal (a levels factor: its first and last level) and each parameter of
    ``parameters`` at the p10 and p90 of its marginal (the prestress limited to what the
    stiffness can carry, as the sensitivity campaign does), the rest of each sample as
    drawn. ``marginals``: a factor's marginal where it is not the default (name ->
    :class:`~tensegrity_eval.campaigns.sampling.ModelForm`, as a campaign's
    ``model_form`` gives it). Returns the baseline and, per input, its two values, the success rate at each
    end over the samples, the swing |rate(high) - rate(low)| and the travels [m]; the
    rows in decreasing swing. A sample that cannot stand counts as a failure."""
    from tensegrity_eval.campaigns.sampling import (buildable, default_marginals,
                                                    percentile_values)
    from tensegrity_eval.search.racing import probe_trial

    factors = _analysis_factors(factors)
    marg = factor_marginals(factors, marginals)
    unknown = sorted(set(parameters) - set(PARAMETERS))
    if unknown:
        raise StudyConfigError(f"unknown parameter(s) {unknown}; use {', '.join(PARAMETERS)}")
    pv = percentile_values(default_marginals(), [10, 90])
    inputs: list[tuple[str, str, Any, Any]] = [
        (f, "model_form", *marg[f].extremes()) for f in factors]
    inputs += [(p, "parameter", pv[p][10], pv[p][90]) for p in parameters]
    tasks, keys = [], []
    for k, s in enumerate(samples):
        tasks.append((gait.delta, gait.start_face, gait.expected_face, dict(s)))
        keys.append(("", "", k))
        for name, kind, *ends in inputs:
            for end, v in zip(("low", "high"), ends, strict=True):
                if kind == "parameter":
                    vals, _ = buildable({**s, name: v})
                else:
                    vals = {**s, **{f: v for f in marg[name].fields}}
                tasks.append((gait.delta, gait.start_face, gait.expected_face, vals))
                keys.append((name, end, k))
    probes = pool.map(probe_trial, tasks)
    got: dict[tuple[str, str], list] = {}
    for (name, end, _), p in zip(keys, probes, strict=True):
        got.setdefault((name, end), []).append(p)

    def rate(ps) -> float:
        return sum(p.outcome == TrialOutcome.SUCCESS for p in ps) / len(ps)

    def travels(ps) -> list[float]:
        return [math.hypot(p.dx, p.dy) if math.isfinite(p.dx) else 0.0 for p in ps]
    rows = []
    for name, kind, lo, hi in inputs:
        a, b = got[(name, "low")], got[(name, "high")]
        rows.append({"name": name, "kind": kind, "low": lo, "high": hi, "rate_low": rate(a),
                     "rate_high": rate(b), "swing": abs(rate(b) - rate(a)),
                     "travel_low": travels(a), "travel_high": travels(b),
                     "outcomes_low": [p.outcome for p in a],
                     "outcomes_high": [p.outcome for p in b]})
    rows.sort(key=lambda r: -r["swing"])
    base = got[("", "")]
    return {"gait_id": gait.gait_id, "type": gait.gait_type, "samples": len(samples),
            "trials": len(tasks), "baseline": {"rate": rate(base), "travel": travels(base),
                                               "outcomes": [p.outcome for p in base]},
            "rows": rows}


def _analysis_factors(factors: Sequence[str] | None) -> list[str]:
    """The model-form factors of an analysis, checked (default: the campaign's four)."""
    from tensegrity_eval.campaigns.sampling import ANALYSIS_FACTORS, MODEL_FORM_FACTORS

    factors = list(MODEL_FORM_FACTORS) if factors is None else list(factors)
    unknown = sorted(set(factors) - set(ANALYSIS_FACTORS))
    if unknown or len(set(factors)) != len(factors):
        raise StudyConfigError(f"model-form factors {factors}: distinct names of "
                               f"{', '.join(ANALYSIS_FACTORS)}")
    return factors


def factor_marginals(factors: Sequence[str], given: Mapping[str, Any] | None
                      ) -> dict[str, Any]:
    """Each factor's marginal: the one ``given`` for it, else its default; a given
    factor that is not among ``factors`` is refused (it would be silently unused)."""
    from tensegrity_eval.campaigns.sampling import ANALYSIS_FACTORS

    given = dict(given or {})
    unused = sorted(set(given) - set(factors))
    if unused:
        raise StudyConfigError(f"marginals given for {', '.join(unused)}, which the analysis "
                               f"does not sample (its factors: {', '.join(factors)})")
    return {f: given.get(f, ANALYSIS_FACTORS[f]) for f in factors}


def model_form_inputs(factors: Sequence[str] | None = None,
                      marginals: Mapping[str, Any] | None = None):
    """(names, to_params) of a Sobol' design over the five parameters and the model-form
    ``factors`` (default: the campaign's four; ``engine`` too, of ANALYSIS_FACTORS): the
    first five unit coordinates through the campaign's sampler (:func:`sobol_indices`),
    one more per factor through its marginal (``marginals``, else its default). Where
    the engine is drawn, a
    PyBullet-only field (the contact stiffness) applies on PyBullet's points only
    (:func:`~tensegrity_eval.campaigns.sampling.for_engine`): its index is then that of
    a choice that exists on one engine."""
    from tensegrity_eval.campaigns.sampling import (default_marginals, for_engine,
                                                    samples_from_unit)

    factors = _analysis_factors(factors)
    forms = factor_marginals(factors, marginals)
    marg = default_marginals()

    def to_params(X: np.ndarray) -> list[dict[str, Any]]:
        out = []
        for s, row in zip(samples_from_unit(X[:, :len(PARAMETERS)], marg), X, strict=True):
            vals: dict[str, Any] = dict(s.values)
            for j, f in enumerate(factors):
                v = forms[f].ppf(row[len(PARAMETERS) + j])
                vals.update({field: v for field in forms[f].fields})
            out.append(for_engine(vals))
        return out
    return [*PARAMETERS, *factors], to_params


def model_form_sobol(cfg: StudyConfig, pool, gait: Gait, factors: Sequence[str] | None = None,
                     say=print, model=None, marginals: Mapping[str, Any] | None = None
                     ) -> dict[str, Any]:
    """Sobol' first-order and total indices of ``gait``'s success and travel over the five
    parameters and the model-form ``factors`` (:func:`sobol_indices` with
    :func:`model_form_inputs`; N doubled from ``cfg.sobol_n_start`` as the study's)."""
    names, to_params = model_form_inputs(factors, marginals)
    return sobol_indices(cfg, pool, gait, say=say, model=model, names=names, to_params=to_params)


#: The groups of :func:`model_form_group_sobol`: the robot's five parameters, the twin's
#: modelling choices, the engine.
GROUP_ROBOT, GROUP_MODEL, GROUP_ENGINE = "robot (the five parameters)", \
    "model (the twin's choices)", "engine"


def model_form_group_sobol(cfg: StudyConfig, pool, gait: Gait,
                           factors: Sequence[str] | None = None, say=print,
                           model=None, marginals: Mapping[str, Any] | None = None
                           ) -> dict[str, Any]:
    """How much of ``gait``'s success is the robot and how much the model: Sobol' indices
    of three groups of inputs -- the five parameters, the model-form ``factors`` but the
    engine, and the engine when it is among them (SALib's grouped design, N x (groups
    + 2) trials; the inputs as :func:`model_form_sobol`'s)."""
    names, to_params = model_form_inputs(factors, marginals)
    return sobol_indices(cfg, pool, gait, say=say, model=model, names=names,
                         to_params=to_params, groups=_group_labels(names))


def _group_labels(names: Sequence[str]) -> list[str]:
    """The group of each input of :func:`model_form_group_sobol`."""
    return [GROUP_ROBOT if n in PARAMETERS else GROUP_ENGINE if n == "engine" else GROUP_MODEL
            for n in names]


def model_form_trials(samples: int, factors: Sequence[str] | None = None,
                      parameters: Sequence[str] = PARAMETERS, sobol: int = 0,
                      groups: int = 0) -> int:
    """How many trials ``tensegrity-eval model-form`` runs: the tornado's (a baseline and
    both ends of every input on each sample), the Sobol' design's at base sample ``sobol``
    (N x (inputs + 2)) and the grouped design's at ``groups`` (N x (groups + 2)); 0 = none."""
    factors = _analysis_factors(factors)
    names = [*PARAMETERS, *factors]
    tornado = samples * (1 + 2 * (len(factors) + len(parameters)))
    return (tornado + sobol * (len(names) + 2)
            + groups * (len(set(_group_labels(names))) + 2))


def group_markdown(r: Mapping[str, Any]) -> str:
    """A grouped Sobol' result (:func:`model_form_group_sobol`) as a table of S1 and ST of
    success and of travel per group."""
    md = [f"Groups (Sobol', N = {r['N']}, {r['trials']} trials, widest 95 % CI "
          f"{r['widest_ci']:.3f}; success rate over the design {r['success_rate']:.2f}, "
          f"{r['infeasible']} infeasible counted as failures):", "",
          "| group | S1 success | ST success | S1 travel | ST travel |", "|---|---|---|---|---|"]
    for k, g in enumerate(r["names"]):
        cells = []
        for out in ("success", "travel"):
            ind = r["indices"].get(out)
            cells += (["constant"] * 2 if ind is None else
                      [f"{ind[i][k]:.2f} +- {ind[i + '_conf'][k]:.2f}" for i in ("S1", "ST")])
        md.append(f"| {g} | {' | '.join(cells)} |")
    return "\n".join(md) + "\n"


def model_form_markdown(tornado: Mapping[str, Any], sobol: Mapping[str, Any] | None = None) -> str:
    """The model-form tornado (and the Sobol' total indices of success, when given) as a
    Markdown table, rows in decreasing swing."""
    st = {}
    if sobol is not None and sobol["indices"].get("success") is not None:
        s = sobol["indices"]["success"]
        st = {n: f"{a:.2f} +- {b:.2f}" for n, a, b in zip(sobol["names"], s["ST"], s["ST_conf"],
                                                          strict=True)}
    b = tornado["baseline"]
    md = [f"Gait {tornado['gait_id']} ({tornado['type']}), {tornado['samples']} campaign "
          f"sample(s), {tornado['trials']} trials; baseline (the twin's own model) success "
          f"rate {b['rate']:.2f}.", "",
          "| input | kind | low (SI) | high (SI) | success at low | success at high | swing | "
          "ST success |",
          "|---|---|---|---|---|---|---|---|"]
    for r in tornado["rows"]:
        def show(v):
            return v if isinstance(v, str) else f"{v:.4g}"
        md.append(f"| {r['name']} | {r['kind'].replace('_', '-')} | {show(r['low'])} | "
                  f"{show(r['high'])} | {r['rate_low']:.2f} | {r['rate_high']:.2f} | "
                  f"{r['swing']:.2f} | {st.get(r['name'], '-')} |")
    if sobol is not None:
        md += ["", f"Sobol': N = {sobol['N']} ({sobol['trials']} trials), widest 95 % CI "
               f"{sobol['widest_ci']:.3f}, success rate over the design "
               f"{sobol['success_rate']:.2f}, {sobol['infeasible']} infeasible."]
    return "\n".join(md) + "\n"


def _ranks(values: Sequence[float]) -> list[int]:
    order = sorted(range(len(values)), key=lambda i: -values[i])
    r = [0] * len(values)
    for k, i in enumerate(order):
        r[i] = k + 1
    return r


def sobol_markdown(results: Sequence[Mapping], tornados: Mapping[int, Mapping]) -> str:
    md = ["| gait | parameter | tornado travel swing [mm] | tornado rank | S1 success | "
          "ST success | ST rank (success) | S1 travel | ST travel | ST rank (travel) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for r in results:
        tor = tornados[r["gait_id"]]
        trk = _ranks([tor[p]["swing"] for p in PARAMETERS])
        ind = r["indices"]

        def cols(name, ind=ind):
            if ind.get(name) is None:
                return (["constant"] * len(PARAMETERS),) * 2 + (["-"] * len(PARAMETERS),)
            s = ind[name]
            s1 = [f"{a:.2f} +- {b:.2f}" for a, b in zip(s["S1"], s["S1_conf"], strict=True)]
            st = [f"{a:.2f} +- {b:.2f}" for a, b in zip(s["ST"], s["ST_conf"], strict=True)]
            return s1, st, _ranks(s["ST"])
        s1s, sts, rks = cols("success")
        s1t, stt, rkt = cols("travel")
        for k, p in enumerate(PARAMETERS):
            md.append(f"| {r['gait_id']} ({r['type']}) | {p} | {tor[p]['swing'] * 1e3:.1f} | "
                      f"{trk[k]} | {s1s[k]} | {sts[k]} | {rks[k]} | {s1t[k]} | {stt[k]} | "
                      f"{rkt[k]} |")
        need = needed_n(r["N"], r["widest_ci"], r.get("target_ci", 0.1))
        notes.append(f"gait {r['gait_id']}: N = {r['N']} ({r['trials']} trials), widest 95 % CI "
                     f"{r['widest_ci']:.3f} ({'within' if r['converged'] else 'NOT within'} the "
                     f"{r.get('target_ci', 0.1):g} target"
                     + ("" if r["converged"] else
                        f"; by the 1/sqrt(N) law N ~ {need} ({need * (len(PARAMETERS) + 2)} "
                        "trials) would reach it")
                     + f"), success rate over the design {r['success_rate']:.2f}, "
                     f"{r['infeasible']} infeasible samples counted as failures")
    return "\n".join(md) + "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"


def needed_n(n: int, width: float, target: float) -> int:
    """N at which a CI of ``width`` at ``n`` shrinks to ``target`` (width ~ 1/sqrt(N)),
    rounded up to SALib's power of 2."""
    if width <= target:
        return n
    need = n * (width / target) ** 2
    return 2 ** math.ceil(math.log2(need))


def sobol_csv(results: Sequence[Mapping], tornados: Mapping[int, Mapping]) -> str:
    lines = ["gait_id,type,parameter,tornado_swing_m,output,S1,S1_conf,ST,ST_conf,N"]
    for r in results:
        for name in ("success", "travel"):
            s = r["indices"].get(name)
            for k, p in enumerate(PARAMETERS):
                vals = ("nan",) * 4 if s is None else (s["S1"][k], s["S1_conf"][k], s["ST"][k],
                                                       s["ST_conf"][k])
                lines.append(",".join(str(x) for x in (
                    r["gait_id"], r["type"], p, f"{tornados[r['gait_id']][p]['swing']:.6g}", name,
                    *(v if isinstance(v, str) else f"{v:.6g}" for v in vals), r["N"])))
    return "\n".join(lines) + "\n"


# ---- 5. sample count ----------------------------------------------------------------------
def samples_needed(rate: float, halfwidth: float, limit: int = 10000) -> int:
    """Smallest n whose Wilson 95 % CI at ``rate`` is at most +-``halfwidth``."""
    for n in range(1, limit + 1):
        lo, hi = wilson_interval(round(rate * n), n)
        if (hi - lo) / 2 <= halfwidth:
            return n
    return limit


def csv_text(rows: Sequence[Mapping]) -> str:
    if not rows:
        return ""
    cols = list(rows[0])
    return "\n".join([",".join(cols)] + [",".join(str(r[c]) for c in cols) for r in rows]) + "\n"


# ---- the whole study ----------------------------------------------------------------------
def run_study(cfg: StudyConfig, out: str | Path, docs: str | Path | None = None,
              say=print, progress: bool = True, campaign_only: bool = False) -> dict[str, Any]:
    """Run every part (``campaign_only``: the campaign and what is computed from its
    trials, not the in-process magnitude sweep and Sobol' indices, whose files in
    ``docs`` stay as they are); returns {'complete': bool, 'files': [...], 'wall_s': {...}}."""
    from tensegrity_eval import code_version
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.campaign import warn_unstable
    from tensegrity_eval.runtime.executors import run_executor
    from tensegrity_eval.analysis.findings import (failure_modes, findings, findings_csv, plot_findings,
                           trials_from_outcomes)
    from tensegrity_eval.analysis.report import robustness_rows

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    runs = {}  # (design, engine) -> (outcomes, summary)
    for design in cfg.designs:
        for physics in cfg.physics:
            t1 = time.perf_counter()
            name = "study" if physics == cfg.physics[0] else f"study-{physics}"
            over = {"library": cfg.library_path, "gaits": cfg.gait_ids, "samples": cfg.samples,
                    "seed": cfg.seed, "workers": cfg.workers, "physics": physics,
                    "campaign": name if design == cfg.designs[0] else f"{name}-{design}"}
            if design != "shared":
                over.update(actuation=design,
                            actuation_correlation=cfg.actuation_correlation)
            camp = load_config("robustness", None, over)
            warn_unstable(camp, say)
            summary: list = []
            outs, _files = run_executor(camp, out / campaign_dir(cfg, physics, design),
                                      cfg.executor, progress=progress, summary=summary)
            runs[(design, physics)] = (outs, summary[0] if summary else None)
            what = ", ".join(([physics] if len(cfg.physics) > 1 else [])
                             + ([cfg.design_label(design)] if len(cfg.designs) > 1 else []))
            where = "ROS graph" if cfg.executor == "graph" else f"{cfg.executor} executor"
            wall[f"campaign ({where}{', ' + what if what else ''})"] = \
                time.perf_counter() - t1
    primary = cfg.physics[0]
    first = cfg.designs[0]
    outcomes = runs[(first, primary)][0]
    summaries = [sm for _, sm in runs.values()]
    complete = all(sm is not None and sm.complete for sm in summaries)
    trials = trials_from_outcomes(outcomes)
    engines = (f" on the {primary} twin" if len(cfg.physics) == 1 and primary != DEFAULT_ENGINE
               else f" on each of {' and '.join(cfg.physics)}" if len(cfg.physics) > 1 else "")
    designs = (f", under the actuation designs {' and '.join(cfg.design_label(x) for x in cfg.designs)}"
               if len(cfg.designs) > 1 else "" if first == "shared" else
               f", actuation {cfg.design_label(first)}")
    args = "".join([
        f" --config {cfg.source}" if cfg.source else "",
        f" --physics {_physics_arg(cfg.physics)}" if cfg.physics != (DEFAULT_ENGINE,) else "",
        f" --actuation {','.join(cfg.designs)}" if cfg.designs != ("shared",) else "",
        f" --actuation-correlation {cfg.actuation_correlation:g}"
        if cfg.actuation_correlation else "",
        f" --library {cfg.library_name}" if cfg.library_name != "current" else "",
        f" --executor {cfg.executor}" if cfg.executor != "graph" else "",
        " --campaign-only" if campaign_only else ""])
    header = (f"Produced by `tensegrity-eval study{args}` at commit {code_version()}: "
              f"{len(cfg.gait_ids)} gaits x {cfg.samples} samples (seed {cfg.seed}) "
              + ("through the ROS graph on " if cfg.executor == "graph" else
                 f"in-process ({cfg.executor} executor) on ")
              + f"{cfg.workers} sim workers{engines}{designs}; library "
              f"{cfg.library_name}.")
    engines_header = header
    if len(runs) > 1:
        header += (f" The tables are the {primary} campaign's"
                   f"{' under ' + cfg.design_label(first) if len(cfg.designs) > 1 else ''}; "
                   f"the verdicts on every engine and design follow them.")
    rows = findings(trials, seed=cfg.seed)
    modes = failure_modes(trials)
    both_text, csv_rows = "", []
    lib_name = cfg.library_name
    for design in cfg.designs:
        label = cfg.design_label(design)
        if len(cfg.physics) > 1:
            from tensegrity_eval.analysis import crossengine as X

            second = cfg.physics[1]
            rows_d = X.findings_by_engine(runs[(design, primary)][0], runs[(design, second)][0],
                                          primary, second, seed=cfg.seed)
            if design == first:
                X.write(out / campaign_dir(cfg, primary), out / campaign_dir(cfg, second), out,
                        header=engines_header + " Both campaigns compared by the same "
                        "command; each disagreement class is explained in "
                        "docs/simulation.md, \"Cross-engine verdicts\".", seed=cfg.seed)
                both_text = X.joint_markdown(rows_d, primary, second)
        else:
            rows_d = [{"engine": primary, **r} for r in (
                rows if design == first else
                findings(trials_from_outcomes(runs[(design, primary)][0]), seed=cfg.seed))]
        csv_rows += [{"library": lib_name, "actuation": label, **r} for r in rows_d]
    both_text += designs_markdown(cfg, runs, csv_rows)
    (out / "findings.csv").write_text(findings_csv(csv_rows))
    plot_findings(trials, out / "findings.png")
    rob = robustness_rows(outcomes)
    need = [{"gait_id": r["gait_id"], "type": r["type"], "n": r["n_actuators"],
             "scale": r["scale"], "rate": round(r["success_rate"], 4), "trials": r["trials"],
             "ci_halfwidth": round((r["ci_high"] - r["ci_low"]) / 2, 4),
             "samples_for_halfwidth": samples_needed(r["success_rate"], cfg.ci_halfwidth)}
            for r in rob]
    (out / "samples_needed.csv").write_text(csv_text(need))
    from tensegrity_eval.logs.render import render_examples

    examples = render_examples(outcomes, out)

    if campaign_only:
        mag, sob, tor = [], [], {}
        cross = ("\n## Uncertainty magnitude and Sobol' indices\n\nNot run by this command "
                 "(`--campaign-only`): magnitude.csv/png and sobol.csv/md are those of the "
                 "last full run (their provenance: README.md of this folder).\n")
    else:
        mag, cross, sob, tor = in_process_parts(cfg, trials, camp.marginals, out, wall,
                                                progress)
    wall["total"] = time.perf_counter() - t0
    md = study_markdown(rows, modes, header, examples, mag, cross, need, cfg.ci_halfwidth, sob,
                        tor, wall, None if complete else summaries, both_text)
    (out / "findings.md").write_text(md)
    names = ["findings.md", "findings.csv", "findings.png", "magnitude.csv", "magnitude.png",
             "samples_needed.csv", "sobol.csv", "sobol.md"]
    if len(cfg.physics) > 1:
        names += ["engines.md", "engines.csv"]
    files = [out / n for n in names if (out / n).exists()] + list(examples.values())
    if (out / "robustness" / "results.csv").exists():
        files.append(out / "robustness" / "results.csv")
    if docs:
        publish(files, docs)
    incomplete = next((sm for sm in summaries if sm is None or not sm.complete), None)
    return {"complete": complete, "files": files, "wall_s": wall, "rows": csv_rows,
            "summary": incomplete if not complete else summaries[0]}


def designs_markdown(cfg: StudyConfig, runs: Mapping, csv_rows: Sequence[Mapping]) -> str:
    """findings.md's section of every (actuation design, engine): the pooled verdicts
    (F3 also with feasibility as an outcome and on the samples every engine can start),
    F1's discordant samples between adjacent actuator counts, and which samples cannot
    stand on an open start face."""
    from tensegrity_eval.analysis.findings import (discordance_markdown, f1_discordance,
                                                   trials_from_outcomes)

    cols = [(cfg.design_label(d), e) for d in cfg.designs for e in cfg.physics]
    if len(cfg.physics) > 1:
        cols = [c for d in cfg.designs for c in
                [(cfg.design_label(d), e) for e in cfg.physics] + [(cfg.design_label(d), "both")]]
    per = {(r["actuation"], r["engine"], r["finding"], r["stratum"]): r for r in csv_rows}
    keys = []
    for r in csv_rows:
        k = (r["finding"], r["stratum"])
        if r["stratum"].startswith("pooled") and k not in keys:
            keys.append(k)
    md = ["", f"## Every actuation design and engine (library {cfg.library_name})", "",
          "Pooled verdicts (effect, p); *both*: reproduced only where both engines "
          "reproduce it. F3 is shown three ways: on the samples each engine counts (the "
          "robot stands on both start faces there), with feasibility as an outcome (a "
          "TO->TC trial that cannot start is a failure), and on the samples every engine "
          "can start.", "",
          "| finding | view | " + " | ".join(f"{d}, {e}" for d, e in cols) + " |",
          "|---|---|" + "---|" * len(cols)]
    for f, st in keys:
        cells = []
        for d, e in cols:
            row = per.get((d, e, f, st))
            if row is None:
                cells.append("-")
            elif e == "both":
                cells.append(f"**{row['verdict']}**")
            else:
                cells.append(f"{row['verdict']} ({row['effect']:+.3f}, p {row['p_value']:.3g}, "
                             f"{row['samples']})")
        md.append(f"| {f} | {st} | " + " | ".join(cells) + " |")
    for (design, physics), (outs, _sm) in runs.items():
        trials = trials_from_outcomes(outs)
        md += ["", f"### F1's discordant samples: {cfg.design_label(design)}, {physics}", "",
               discordance_markdown(f1_discordance(trials))]
        cannot = sorted({t.sample for t in trials if t.outcome == TrialOutcome.INFEASIBLE
                         and t.start_face.startswith("TO")})
        closed = {t.sample for t in trials if t.outcome == TrialOutcome.INFEASIBLE
                  and t.start_face.startswith("TC")}
        fails = sorted({t.sample for t in trials if t.gait_type == "TC-TO" and t.counted
                        and not t.success and t.sample in set(cannot)})
        md.append(f"Samples that cannot stand on the open start face: {len(cannot)} "
                  f"({', '.join(map(str, cannot)) or 'none'}), of which {len(closed & set(cannot))} "
                  f"cannot stand on the closed one either; of the others a TC->TO gait fails "
                  f"on {len(fails)}. The campaign's F3 leaves them all out.")
    return "\n".join(md) + "\n"


def _physics_arg(engines: Sequence[str]) -> str:
    return "both" if tuple(engines) == BOTH else ",".join(engines)


def in_process_parts(cfg: StudyConfig, trials, marginals, out: Path, wall: dict[str, float],
                     progress: bool = True):
    """The in-process twin's parts: the magnitude sweep (with its cross-check against
    the graph's trials) and the Sobol' indices with the tornado runs of their gaits;
    writes their files; returns (magnitude rows, cross-check text, Sobol results,
    tornados)."""
    from tqdm import tqdm

    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool

    with tqdm(desc="study (in-process)", unit="trial", dynamic_ncols=True, mininterval=1.0,
              disable=not progress) as bar, \
            Pool(cfg.workers, physics=cfg.physics[0], executor=gait_executor_settings(),
                 progress=bar.update) as pool:
        t1 = time.perf_counter()
        per_sample: dict = {}
        mag = magnitude_sweep(cfg, pool, per_sample)
        wall["uncertainty magnitude"] = time.perf_counter() - t1
        cross = graph_vs_inprocess(trials, per_sample, marginals, cfg)
        (out / "magnitude.csv").write_text(csv_text(mag))
        plot_magnitude(mag, out / "magnitude.png")
        t1 = time.perf_counter()
        sob, tor = [], {}
        for gid in cfg.sobol_gaits:
            g = cfg.library.get(gid)
            tor[gid] = tornado(pool, g)
            sob.append(sobol_indices(cfg, pool, g, say=bar.write))
        wall["Sobol + tornado"] = time.perf_counter() - t1
    if sob:
        (out / "sobol.csv").write_text(sobol_csv(sob, tor))
        (out / "sobol.md").write_text("# Sobol' indices vs the tornado ranking\n\n"
                                      + sobol_markdown(sob, tor))
    return mag, cross, sob, tor


def study_markdown(rows, modes, header, examples, mag, cross, need, halfwidth, sob, tor, wall,
                   incomplete=None, both: str = "") -> str:
    """findings.md: the findings, failure modes, examples, magnitude, cross-check, sample
    counts, Sobol' indices and wall times."""
    from tensegrity_eval.analysis.findings import findings_markdown

    md = findings_markdown(rows, modes, header)
    md += both
    if examples:
        md += ("\n### One trial of each outcome, drawn from its log (`tensegrity-eval render`)\n\n"
               + "\n".join(f"- {k}: ![{k}]({p.name})" for k, p in examples.items()) + "\n")
    md += magnitude_markdown(mag) + cross + need_markdown(need, halfwidth)
    if sob:
        md += "\n## Sobol' indices (per gait type) vs the tornado ranking\n\n" + \
            sobol_markdown(sob, tor)
    md += "\n## Wall time\n\n" + "\n".join(f"- {k}: {v:.0f} s" for k, v in wall.items()) + "\n"
    if incomplete is not None:
        bad = [sm for sm in incomplete if sm is None or not sm.complete]
        md += "".join(f"\n**INCOMPLETE**: {sm.text() if sm else 'no campaign summary'}\n"
                      for sm in bad or [None])
    return md


def publish(files: Sequence[Path], docs: str | Path) -> None:
    """Copy the summary files (not the trial logs) to ``docs``."""
    d = Path(docs)
    d.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copy2(f, d / f.name)


def graph_vs_inprocess(trials, per_sample: Mapping, marginals, cfg: StudyConfig) -> str:
    """Where the sweep repeats the campaign (std factor 0.4, as many samples, same seed),
    the outcomes of the in-process twin against those through the ROS graph."""
    f = next((x for x in cfg.std_factors if abs(x - 0.4) < 1e-12), None)
    if f is None or cfg.magnitude_samples != cfg.samples:
        return ""
    if any(abs(m.std - 0.4 * abs(m.mean)) > 1e-12 for m in marginals.values()):
        return ""
    via_graph = cfg.executor == "graph"
    graph = {(t.gait_id, t.sample): t.outcome for t in trials}
    same = total = 0
    differ = []
    for (sf, gid), outs in per_sample.items():
        if sf != f:
            continue
        for j, o in enumerate(outs):
            if (gid, j) in graph:
                total += 1
                if graph[(gid, j)] == o:
                    same += 1
                else:
                    differ.append(f"gait {gid} sample {j}: {'graph' if via_graph else 'campaign'} "
                                  f"{graph[(gid, j)]}, in-process {o}")
    if not total:
        return ""
    if via_graph:
        title, where = "the ROS graph against the in-process twin", "through the ROS graph"
        why, caveat = "; through the graph a command's timing depends on DDS delivery", ""
    else:
        title = "the campaign against the in-process sweep"
        where = f"in the campaign's run on the {cfg.executor} executor"
        why = ""
        caveat = (" (both in-process: a check of determinism, not of the graph; "
                  "`--executor graph` runs the campaign through the ROS graph)")
    shown = "; ".join(differ[:10]) + (" ..." if len(differ) > 10 else "")
    return (f"\n## Cross-check: {title}\n\n"
            f"At std factor 0.4 the sweep runs the campaign's own samples in-process: {same} of "
            f"{total} base-gait trials end the same way {where}"
            + (f" (differences: {shown}{why})" if differ else "") + f"{caveat}.\n")


def magnitude_markdown(rows: Sequence[Mapping]) -> str:
    if not rows:
        return ""
    fs = sorted({r["std_factor"] for r in rows})
    md = ["", "## Robustness vs uncertainty magnitude (base gaits, std = f x design)", "",
          "| gait | type | n | " + " | ".join(f"f = {f:g}" for f in fs) + " |",
          "|---|---|---|" + "---|" * len(fs)]
    for gid in sorted({r["gait_id"] for r in rows}):
        rs = {r["std_factor"]: r for r in rows if r["gait_id"] == gid}
        r0 = next(iter(rs.values()))
        md.append(f"| {gid} | {r0['type']} | {r0['n']} | " + " | ".join(
            f"{rs[f]['rate']:.2f} [{rs[f]['ci_low']:.2f}, {rs[f]['ci_high']:.2f}]" for f in fs)
            + " |")
    md += ["", "![robustness vs uncertainty magnitude](magnitude.png)", ""]
    return "\n".join(md) + "\n"


def need_markdown(rows: Sequence[Mapping], halfwidth: float) -> str:
    md = ["", f"## Samples needed for a +-{halfwidth * 100:g} pp 95 % CI", "",
          "| gait | type | n | scale | rate | trials | CI half-width now | samples needed |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['gait_id']} | {r['type']} | {r['n']} | {r['scale']:g} | {r['rate']:.2f} | "
                  f"{r['trials']} | {r['ci_halfwidth']:.3f} | {r['samples_for_halfwidth']} |")
    worst = samples_needed(0.5, halfwidth)
    md += ["", f"A rate near 0.5 needs {worst} samples whatever the gait (the worst case).", ""]
    return "\n".join(md) + "\n"
