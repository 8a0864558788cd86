"""The study's in-process analyses of the twin, on a worker pool: robustness against the
uncertainty's magnitude, Sobol' indices of success and travel (SALib) beside the
one-at-a-time tornado, the model-form factors' tornado and (grouped) Sobol' indices, and
how many samples a rate's interval needs. Numbers only: :mod:`.study_report` writes them.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import TrialOutcome

from tensegrity_eval.analysis.stats import wilson_interval
from tensegrity_eval.analysis.study_config import (PARAMETERS, StudyConfig, StudyConfigError,
                                                   load_study_config)
from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.campaigns.sampling import (ANALYSIS_FACTORS, MODEL_FORM_FACTORS, buildable,
                                                default_marginals, for_engine, percentile_values,
                                                samples_from_unit)
from tensegrity_eval.runtime.pool import Pool
from tensegrity_eval.trial.gait import Gait
from tensegrity_eval.trial.probe import evaluate, probe_trial, uncertainty_samples


# ---- 3. uncertainty magnitude -------------------------------------------------------------
def magnitude_sweep(cfg: StudyConfig, pool, per_sample: dict | None = None) -> list[dict]:
    """Success rate of every base gait for each std factor (in-process twin). The
    per-sample outcomes go to ``per_sample[(std_factor, gait_id)]`` when given."""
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


def needed_n(n: int, width: float, target: float) -> int:
    """N at which a CI of ``width`` at ``n`` shrinks to ``target`` (width ~ 1/sqrt(N)),
    rounded up to SALib's power of 2."""
    if width <= target:
        return n
    need = n * (width / target) ** 2
    return 2 ** math.ceil(math.log2(need))


# ---- 5. sample count ----------------------------------------------------------------------
def samples_needed(rate: float, halfwidth: float, limit: int = 10000) -> int:
    """Smallest n whose Wilson 95 % CI at ``rate`` is at most +-``halfwidth``."""
    for n in range(1, limit + 1):
        lo, hi = wilson_interval(round(rate * n), n)
        if (hi - lo) / 2 <= halfwidth:
            return n
    return limit


def run_model_form(gait: Gait, samples: Sequence[Mapping[str, float]], factors: Sequence[str],
                   marginals: Mapping[str, Any], workers: int, sobol: int = 0, groups: int = 0,
                   progress: bool = True) -> tuple[dict, dict | None, dict | None]:
    """``tensegrity-eval model-form``'s analyses of ``gait`` on a pool of ``workers``:
    (the model-form tornado on ``samples``, its Sobol' indices with a design of
    ``sobol`` base samples or None, the grouped indices with ``groups`` or None), each
    factor drawn from ``marginals`` where given (the factors' defaults else)."""
    sob = grp = None
    total = model_form_trials(len(samples), factors, sobol=sobol, groups=groups)
    with tqdm(total=total, desc=f"model-form gait {gait.gait_id}", unit="trial",
              dynamic_ncols=True, disable=not progress) as bar, \
            Pool(workers, executor=gait_executor_settings(), progress=bar.update) as pool:
        tor = model_form_tornado(pool, gait, samples, factors, marginals=marginals)
        if sobol:
            cfg = replace(load_study_config(), sobol_n=sobol, sobol_n_start=sobol)
            sob = model_form_sobol(cfg, pool, gait, factors, say=bar.write, marginals=marginals)
        if groups:
            cfg = replace(load_study_config(), sobol_n=groups, sobol_n_start=groups)
            grp = model_form_group_sobol(cfg, pool, gait, factors, say=bar.write,
                                         marginals=marginals)
    return tor, sob, grp
