"""Reading a campaign config: the YAML (duplicate keys refused), every field checked
against its setting and against the others (gaits, correlation, marginals, model-form
factors, actuation design), into a :class:`~.config.CampaignConfig`; every refusal
names the field. Config (every field optional, validated before any trial runs):
``gaits`` (``all`` or a list of gait ids), ``correlation`` (``identity`` or a 5x5 target
rank correlation in the paper's order), ``parameters`` (per-parameter overrides
``{name: {mean: x, std: y, distribution: normal|lognormal}}``, SI), ``percentiles``
(sensitivity, must include 50).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.settings import SettingError
from tensegrity_sim.config import MIN_CONTACT_STIFFNESS, SIM_SETTINGS
from tensegrity_sim.registry import engine_spec

from tensegrity_eval.campaigns.analyses import ANALYSES
from tensegrity_eval.campaigns.config import (CAMPAIGN_SETTINGS, CampaignConfig, CampaignConfigError,
                                              default_workers)
from tensegrity_eval.campaigns.sampling import (DISTRIBUTIONS, MODEL_FORM_FACTORS, PARAMETER_NAMES,
                                                Marginal, ModelForm, SamplingError, default_marginals)
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.trial.gait import GaitError, GaitLibrary, default_library_path


def _need(cond: object, field_name: str, msg: str) -> None:
    if not cond:
        raise CampaignConfigError(f"config field '{field_name}': {msg}")


def _field(d: Mapping[str, Any], k: str) -> Any:
    """Field ``k`` checked by its setting (type, range, choices)."""
    try:
        return CAMPAIGN_SETTINGS[k].check(d[k])
    except SettingError as e:
        raise CampaignConfigError(f"config field '{k}': {e}") from None



class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a mapping with the same key twice (PyYAML keeps the last)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise CampaignConfigError(f"config field {key!r} is given twice (line "
                                      f"{key_node.start_mark.line + 1}); give it once")
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_yaml(path: str | Path | None) -> dict[str, Any]:
    """The config file's fields (none without a file); unreadable or malformed files raise."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            loaded = yaml.load(Path(path).read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
        except OSError as e:
            raise CampaignConfigError(f"cannot read config {path}: {e.strerror}") from None
        except UnicodeDecodeError as e:
            raise CampaignConfigError(f"config {path} is not UTF-8 text (byte {e.start}): save "
                                      "it as UTF-8") from None
        except yaml.YAMLError as e:
            raise CampaignConfigError(f"config {path} is not valid YAML: {e}") from None
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise CampaignConfigError(f"config {path} must be a mapping of fields")
        data.update(loaded)
    return data


def _gait_selection(d: Mapping[str, Any]) -> tuple[GaitLibrary, str, list[int]]:
    """The gait library and the ids of the gaits the campaign runs."""
    try:
        lib_path = str(d["library"]) if d["library"] is not None else str(default_library_path())
        library = GaitLibrary.load(lib_path)
    except GaitError as e:
        raise CampaignConfigError(f"config field 'library': {e}") from None
    if d["gaits"] == "all":
        gait_ids = [g.gait_id for g in library.gaits]
    else:
        _need(d["gaits"] != [] and d["gaits"] != "", "gaits",
              "is empty; give gait ids or 'all'")
        _need(isinstance(d["gaits"], list) and d["gaits"] and all(
            isinstance(i, int) and not isinstance(i, bool) for i in d["gaits"]), "gaits",
            f"must be 'all' or a non-empty list of gait ids, got {d['gaits']!r}")
        known = {g.gait_id for g in library.gaits}
        missing = [i for i in d["gaits"] if i not in known]
        _need(not missing, "gaits", f"no gait(s) {missing} in the library {lib_path}")
        _need(len(set(d["gaits"])) == len(d["gaits"]), "gaits", "lists a gait twice")
        gait_ids = list(d["gaits"])
    return library, lib_path, gait_ids


def _correlation(d: Mapping[str, Any]) -> np.ndarray:
    """The target rank correlation matrix ('identity' or a checked 5x5 matrix)."""
    if d["correlation"] == "identity":
        corr = np.eye(len(PARAMETER_NAMES))
    else:
        try:
            corr = np.array(d["correlation"], dtype=float)
        except (TypeError, ValueError):
            raise CampaignConfigError("config field 'correlation': must be 'identity' or a "
                                      "5x5 matrix of numbers") from None
        n = len(PARAMETER_NAMES)
        _need(corr.shape == (n, n), "correlation", f"must be {n}x{n}, got shape {corr.shape}")
        _need(np.all(np.isfinite(corr)) and np.allclose(corr, corr.T)
              and np.allclose(np.diag(corr), 1) and np.all(np.abs(corr) <= 1), "correlation",
              "must be symmetric with a unit diagonal and entries in [-1, 1]")
        _need(np.all(np.linalg.eigvalsh(corr) > 1e-9), "correlation", "is not positive definite")
    _need(d["sampler"] != "random" or np.array_equal(corr, np.eye(len(PARAMETER_NAMES))),
          "correlation", "the 'random' sampler draws independent parameters; a target "
          "correlation needs sampler 'lhs-iman-conover'")
    return corr


def _marginals(d: Mapping[str, Any], std_factor: float) -> dict[str, Marginal]:
    """The parameters' marginals: the defaults at ``std_factor``, with the config's overrides."""
    marginals = default_marginals(std_factor)
    _need(isinstance(d["parameters"], dict), "parameters", "must be a mapping")
    for pname, spec in d["parameters"].items():
        _need(pname in P.UNCERTAIN, "parameters",
              f"unknown parameter {pname!r}; use {', '.join(P.UNCERTAIN)}")
        _need(isinstance(spec, dict) and set(spec) <= {"mean", "std", "distribution"},
              f"parameters.{pname}", "must be a mapping with 'mean', 'std' (SI units) and/or "
              f"'distribution' ({' or '.join(DISTRIBUTIONS)})")
        m = marginals[pname]
        for key in ("mean", "std"):
            v = spec.get(key, 0.0)
            _need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                  f"parameters.{pname}.{key}", f"must be a finite number, got {v!r}"
                  + (" (YAML 1.1 reads 1e20 and 1.0e20 as text: write 1.0e+20)"
                     if isinstance(v, str) and _looks_numeric(v) else ""))
        _need(spec.get("distribution", "normal") in DISTRIBUTIONS, f"parameters.{pname}.distribution",
              f"must be one of {', '.join(DISTRIBUTIONS)}, got {spec.get('distribution')!r}")
        p = P.UNCERTAIN[pname]
        std = spec.get("std", m.std)
        lo, hi = p.bounds
        span = hi - lo
        _need(std > 0 and std <= 10.0 * max(abs(spec.get("mean", m.mean)), span if
                                           math.isfinite(span) else 0.0),
              f"parameters.{pname}.std", f"{std!r} must be > 0 and at most 10 x the mean or the "
              f"valid range ({p.range_text()}): a wider law is a uniform on the range")
        try:
            marginals[pname] = Marginal(pname, float(spec.get("mean", m.mean)),
                                        float(spec.get("std", m.std)), m.low, m.high,
                                        spec.get("distribution", m.distribution))
            P.UNCERTAIN[pname].validate(marginals[pname].mean)
        except (SamplingError, P.ParameterError, TypeError, ValueError) as e:
            raise CampaignConfigError(f"config field 'parameters.{pname}': {e}") from None
    return marginals


def load_config(analysis: str, path: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None) -> CampaignConfig:
    """Read, merge with defaults and validate a campaign config."""
    if analysis not in ANALYSES:
        raise CampaignConfigError(f"analysis must be one of {', '.join(ANALYSES)}")
    kind = ANALYSES[analysis]
    data = _read_yaml(path)
    data.update({k: v for k, v in (overrides or {}).items() if v is not None})
    unknown = sorted(set(data) - set(CAMPAIGN_SETTINGS))
    if unknown:
        raise CampaignConfigError(f"unknown config field(s) {', '.join(map(repr, unknown))}; "
                                  f"known: {', '.join(sorted(CAMPAIGN_SETTINGS))}")
    d = {**CAMPAIGN_SETTINGS.defaults(), **data}
    if d["backend"] == RobotKind.HW and "workers" not in data:
        d["workers"] = 1  # the hardware backend drives one robot unless told otherwise
    name = d["campaign"] if d["campaign"] is not None else analysis
    _need(isinstance(name, str) and name.replace("-", "").replace("_", "").isalnum(), "campaign",
          f"must be a word of letters, digits, - or _, got {name!r}")
    library, lib_path, gait_ids = _gait_selection(d)
    samples = _field(d, "samples")
    _field(d, "sampler")
    corr = _correlation(d)
    seed = _field(d, "seed")
    std_factor = _field(d, "std_factor")
    marginals = _marginals(d, std_factor)
    pct = d["percentiles"]
    _need(isinstance(pct, list) and len(pct) >= 2 and all(
        isinstance(p, (int, float)) and not isinstance(p, bool) and 0 < p < 100 for p in pct)
        and 50 in pct, "percentiles", f"must list percentiles in (0, 100) including 50, got {pct!r}")
    _need(len(set(pct)) == len(pct), "percentiles", f"lists a percentile twice: {pct!r}")
    _field(d, "backend")
    _need(d["backend"] == RobotKind.SIM or kind.on_robot, "backend",
          f"the {analysis} analysis needs the twin (parameters cannot be set on the robot)")
    workers = _field(d, "workers") or default_workers()
    _need(d["backend"] == RobotKind.SIM or workers == 1, "workers", "the hardware backend has one robot")
    actuation, stroke_end, act_corr = _actuation(d, data, analysis)
    model_form = _model_form(d, analysis)
    return CampaignConfig(analysis=analysis, campaign=name, library=library, library_path=lib_path,
                          gait_ids=gait_ids, samples=samples, sampler=d["sampler"],
                          correlation=corr, seed=seed, marginals=marginals,
                          percentiles=[float(p) for p in pct], backend=d["backend"],
                          workers=workers, executor=ExecutorSettings(
                              poll=_field(d, "poll"), settle_timeout=_field(d, "settle_timeout")),
                          physics=_field(d, "physics"),
                          actuation=actuation, actuation_correlation=act_corr,
                          stroke_end=stroke_end, face_sensor=_face_sensor(d), model_form=model_form,
                          raw=d)


def _model_form(d: Mapping[str, Any], analysis: str) -> dict[str, ModelForm]:
    """The config's model-form factors, checked (names, marginals, the twin's ranges,
    where they apply), in MODEL_FORM_FACTORS order."""
    spec = _field(d, "model_form")
    if not spec:
        return {}
    _need(d["backend"] == RobotKind.SIM, "model_form", "the hardware backend is the robot: its "
          "friction, contact and masses are what they are (model-form factors are the twin's)")
    _need(ANALYSES[analysis].model_form, "model_form", f"the {analysis} analysis does not "
          "draw model-form factors (the robustness analysis does; for one-at-a-time runs see "
          "`tensegrity-eval model-form`)")
    out: dict[str, ModelForm] = {}
    for name, given in spec.items():
        _need(name != "engine", "model_form", "a campaign runs on one engine: set physics "
              "(a study compares two with --physics both; `tensegrity-eval model-form "
              "--factors ...,engine` samples it)")
        _need(name in MODEL_FORM_FACTORS, "model_form",
              f"unknown factor {name!r}; use {', '.join(MODEL_FORM_FACTORS)}")
        key = f"model_form.{name}"
        base = MODEL_FORM_FACTORS[name]
        if given == "default" or given is None:
            out[name] = base
            continue
        _need(isinstance(given, dict) and given and set(given) <= {"distribution", "low", "high",
                                                                    "levels"}, key,
              "must be 'default' or a mapping {distribution: uniform|loguniform, low, high} or "
              f"{{levels: [...]}}, got {given!r}")
        if "levels" in given:
            _need(set(given) <= {"levels", "distribution"} and given.get(
                "distribution", "levels") == "levels" and isinstance(given["levels"], list),
                key, "levels: give a list of values (and no low/high)")
            m: dict[str, Any] = dict(distribution="levels", levels=tuple(given["levels"]))
        else:
            dist = given.get("distribution", base.distribution)
            _need(dist in ("uniform", "loguniform"), f"{key}.distribution",
                  f"must be uniform or loguniform (or give levels), got {dist!r}")
            lo, hi = given.get("low", base.low), given.get("high", base.high)
            for k, v in (("low", lo), ("high", hi)):
                _need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                      f"{key}.{k}", f"must be a finite number, got {v!r}")
            m = dict(distribution=dist, low=float(lo), high=float(hi))
        try:
            factor = ModelForm(name, base.fields, unit=base.unit, **m)
        except SamplingError as e:
            raise CampaignConfigError(f"config field '{key}': {e}") from None
        values = factor.levels if factor.distribution == "levels" else factor.extremes()
        for f in factor.fields:  # every value it can take is a valid setting of the twin
            for v in values:
                try:
                    SIM_SETTINGS[f].check(v)
                except SettingError as e:
                    raise CampaignConfigError(f"config field '{key}': {e}") from None
        if name == "contact_stiffness":
            _need(all(v == 0 or v >= MIN_CONTACT_STIFFNESS for v in values), key,
                  f"a contact stiffness is 0 (rigid) or at least {MIN_CONTACT_STIFFNESS:g} N/m")
        out[name] = factor
    for name in engine_spec(d["physics"]).unsupported_factors:  # what the engine has not
        mf = out.get(name)
        default = tuple(SIM_SETTINGS[f].default for f in MODEL_FORM_FACTORS[name].fields)
        _need(mf is None or (mf.distribution == "levels"
                             and all((v,) * len(default) == default for v in mf.levels)),
              f"model_form.{name}", f"is not implemented on the {d['physics']} engine "
              f"({engine_spec(d['physics']).unsupported_settings.get(name, 'not in its model')}): "
              "draw it only on an engine that has it")
    return {k: out[k] for k in MODEL_FORM_FACTORS if k in out}


def _face_sensor(d: Mapping[str, Any]) -> str:
    """The config's face sensor: the twin's choice; the robot senses its face its own way."""
    sensor = _field(d, "face_sensor")
    _need(d["backend"] == RobotKind.SIM or sensor == "contact", "face_sensor",
          "the hardware backend senses its face itself (its IMU, or the operator): the face "
          "sensor is the twin's")
    return sensor


def _actuation(d: Mapping[str, Any], given: Mapping[str, Any], analysis: str
               ) -> tuple[str, str, float]:
    """(actuation, stroke_end, actuation_correlation) of a config, checked together."""
    actuation, stroke_end = _field(d, "actuation"), _field(d, "stroke_end")
    corr = _field(d, "actuation_correlation")
    if actuation == "shared":
        _need("actuation_correlation" not in given or corr == 1.0, "actuation_correlation",
              f"{corr!r} needs actuation per_actuator (shared is one factor for all "
              "actuators: correlation 1)")
        corr = 1.0
    else:
        _need(ANALYSES[analysis].per_actuator, "actuation", "per_actuator applies to the "
              "robustness analysis (the sensitivity analysis varies one shared parameter at a "
              "time)")
    _need(d["backend"] == RobotKind.SIM or (actuation == "shared" and stroke_end == "clipped"),
          "actuation" if actuation != "shared" else "stroke_end",
          "the hardware backend has its own actuators: the actuation design is the twin's")
    return actuation, stroke_end, float(corr)


def gait_executor_settings(name: str = "robustness") -> ExecutorSettings:
    """The executor settings of the shipped ``name`` campaign config: what the gait
    search, the transition model and the studies that serve it run gaits with."""
    return load_config(name).executor
