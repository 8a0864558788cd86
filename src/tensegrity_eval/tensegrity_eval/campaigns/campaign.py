"""Campaigns: the paper's sensitivity (tornado) and robustness (correlated sampling) runs.

A campaign is a list of trials -- (gait, parameter sample) pairs -- run on one or more
backends, each trial logged to its own MCAP file (see :mod:`.mcaplog`). Rerunning the
same campaign into the same directory resumes it: trials whose log is complete are
skipped, unfinished ones (``.part``) are discarded and run again.

Config (YAML; every field optional, validated before any trial runs): the fields, their
defaults and valid values are :data:`CAMPAIGN_SETTINGS` (the shipped campaign.yaml and the
table in docs/campaign.md are generated from it). Structured fields:
``gaits`` (``all`` or a list of gait ids), ``correlation`` (``identity`` or a 5x5 target
rank correlation in the paper's order), ``parameters`` (per-parameter overrides
``{name: {mean: x, std: y, distribution: normal|lognormal}}``, SI), ``percentiles``
(sensitivity, must include 50).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import yaml

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import TrialRecord
from tensegrity_msgs_py.settings import Setting, SettingError, Settings
from tensegrity_sim.config import (ACTUATION_MODES, ENGINES, MIN_CONTACT_STIFFNESS, SIM_SETTINGS,
                                   STROKE_ENDS)

from tensegrity_eval import code_version
from tensegrity_eval.campaigns import seeds
from tensegrity_eval.trial.backend import (FAULT_CLASSES, Diverged, ForeignTraffic, RobotChanged,
                                           RobotFault, fault_reason)
from tensegrity_eval.trial.executor import POLL, SETTLE_TIMEOUT, ExecutorSettings, TrialResult
from tensegrity_eval.trial.gait import Gait, GaitError, GaitLibrary, default_library_path
from tensegrity_eval.logs.mcaplog import (NAMESPACE_KEY, LogError, TrialLog, quarantine,
                                          trial_files, validate_trial_file)
from tensegrity_eval.analysis.report import (robustness_section, robustness_summary, sensitivity_section,
                     sensitivity_summary)
from tensegrity_eval.trial.run import Trial, run_trial
from tensegrity_eval.campaigns.sampling import (ACTUATOR_FACTOR_NAMES, DISTRIBUTIONS, MODEL_FORM_FACTORS,
                       PARAMETER_NAMES, Marginal, ModelForm, Sample, SamplingError, buildable,
                       correlated_unit, default_marginals, model_form_draws,
                       per_actuator_factors, percentile_values, random_unit, samples_from_unit)


class CampaignConfigError(ValueError):
    """A campaign config field is missing, unknown, of the wrong type or out of range."""


class CampaignError(RuntimeError):
    """A campaign cannot go on: its output cannot be written, or another run holds it."""


#: The campaign's stepping mode of a sim node: lock-step (the campaign drives its time:
#: reproducible, see engines.py), as fast as possible, markers at CAMPAIGN_PUBLISH_RATE Hz
#: of sim time (a tip takes ~0.5 s: 1 Hz markers in the log could not show it in
#: Foxglove); in lock-step the state goes out at every step (the executor's poll). The
#: workers a campaign starts are started so; a sim node the user started is switched to
#: it for the campaign and back afterwards. The in-process engines log the same.
CAMPAIGN_PUBLISH_RATE = 5.0
CAMPAIGN_SIM_SETTINGS = {"real_time_factor": 0.0, "publish_rate": CAMPAIGN_PUBLISH_RATE,
                         "marker_rate": CAMPAIGN_PUBLISH_RATE, "lockstep": True}

#: The campaign config's fields: the one home of their defaults, types and ranges.
CAMPAIGN_SETTINGS = Settings([
    Setting("campaign", None, "name, recorded with every trial (default: the analysis)",
            value_type=object),
    Setting("library", None, "gait library JSON, or a named one shipped with the package "
            "(current: the default; v1-nested)", value_type=object),
    Setting("gaits", "all", "'all' or a list of gait ids", value_type=object),
    Setting("samples", 50, "robustness: size of the state library (hw: repeats per gait)", "",
            1, 100000),
    Setting("sampler", "lhs-iman-conover", "Latin hypercube with Iman-Conover rank "
            "correlation control, or plain Monte Carlo", choices=("lhs-iman-conover", "random")),
    Setting("correlation", "identity", "target rank correlation: identity (independent: the "
            "paper gives none) or a 5x5 matrix in the paper's order", value_type=object),
    Setting("seed", seeds.CAMPAIGN, "seed of the samples", "", 0, 2**32 - 1),
    Setting("std_factor", 0.4, "std = std_factor x design value (paper: 0.4)", "1", 1e-6, 10.0),
    Setting("parameters", {}, "per-parameter overrides {name: {mean, std, distribution}} (SI)",
            value_type=dict),
    Setting("percentiles", [10, 50, 90], "sensitivity: percentiles of each parameter "
            "(must include 50)", value_type=list),
    Setting("backend", "sim", "the twin (sim nodes) or the robot (hw node)", choices=("sim", "hw")),
    Setting("workers", 0, "parallel sim nodes or worker processes (0 = one per core of this "
            "machine; the trials are the same for any number)", "", 0, 64),
    Setting("settle_timeout", SETTLE_TIMEOUT, "per executor phase, after the slew time (the "
            "gait search, the transition model and the studies run with the campaign's)",
            "s", 1.0, 600.0),
    Setting("physics", "pybullet", "the twin's physics engine (sim backend; recorded with "
            "every trial)", choices=ENGINES),
    Setting("poll", POLL, "the executor looks at the robot every poll s of sim time (the "
            "campaign's state rate; every engine uses it, so they agree trial by trial)", "s",
            0.001, 1.0),
    Setting("actuation", "shared", "the actuation-length error: one factor shared by all "
            "actuators (the paper's), or each actuator's own, drawn with the same marginal "
            "(docs/parameters.md)", choices=ACTUATION_MODES),
    Setting("actuation_correlation", 0.0, "actuation per_actuator: correlation of the six "
            "actuators' errors (of their normal scores; 1 = shared)", "1", 0.0, 1.0),
    Setting("stroke_end", "clipped", "clipped: an actuation is limited to the exact "
            "156-256 mm end stops; uncertain: the factor scales the stroke ends too "
            "(docs/parameters.md)", choices=STROKE_ENDS),
    Setting("model_form", {}, "robustness on the twin: model-form factors drawn per sample "
            "like a parameter, {factor: default | {distribution: uniform|loguniform, low, "
            "high} | {levels: [...]}} (SI; factors: friction, rolling_friction, "
            "contact_stiffness, mass_model; docs/parameters.md)", value_type=dict),
])
#: Valid ``workers`` of a config (inclusive), from the table.
WORKERS_RANGE = tuple(int(b) for b in CAMPAIGN_SETTINGS["workers"].bounds)


def campaign_executor(name: str = "robustness") -> ExecutorSettings:
    """The executor settings of the shipped ``name`` campaign config: what the gait
    search, the transition model and the studies that serve it run gaits with."""
    return load_config(name).executor


def default_workers() -> int:
    """One worker per core this process may use."""
    import os

    return max(1, len(os.sched_getaffinity(0)))


def settings_markdown() -> str:
    return CAMPAIGN_SETTINGS.markdown()


def campaign_yaml() -> str:
    """The shipped campaign.yaml: every field at its default (the name 'robustness')."""
    return CAMPAIGN_SETTINGS.yaml(
        "# The paper's robustness campaign (the defaults; every field is optional).\n"
        "# Units are SI. Generated from tensegrity_eval.campaigns.campaign.CAMPAIGN_SETTINGS; see\n"
        "# docs/campaign.md.", values={"campaign": "robustness"})


@dataclass
class CampaignConfig:
    analysis: str
    campaign: str
    library: GaitLibrary
    library_path: str
    gait_ids: list[int]
    samples: int
    sampler: str
    correlation: np.ndarray
    seed: int
    marginals: dict[str, Marginal]
    percentiles: list[float]
    backend: str
    workers: int
    #: how the executor runs a gait (the config's poll and settle_timeout): what the gait
    #: search, the transition model and the studies run with too
    executor: ExecutorSettings = field(default_factory=ExecutorSettings)
    physics: str = "pybullet"
    actuation: str = "shared"
    actuation_correlation: float = 1.0  # shared: every actuator the same factor
    stroke_end: str = "clipped"
    #: the model-form factors drawn per sample (none: the twin's own settings)
    model_form: dict[str, ModelForm] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)

    def model_form_design(self) -> str:
        """The model-form factors' marginals, as recorded with every trial of the twin
        ("" when none is drawn; a resume with another design is refused)."""
        return "; ".join(m.text() for m in self.model_form.values())

    def actuation_design(self) -> dict[str, str]:
        """How the actuation error is modelled, as recorded with every trial of the twin
        (a resume with another design is refused)."""
        return {"actuation": self.actuation,
                "actuation_correlation": repr(float(self.actuation_correlation)),
                "stroke_end": self.stroke_end}

    @property
    def gaits(self) -> list[Gait]:
        return self.library.select(self.gait_ids)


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
    if d["backend"] == "hw" and "workers" not in data:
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
    _need(d["backend"] == "sim" or kind.on_robot, "backend",
          f"the {analysis} analysis needs the twin (parameters cannot be set on the robot)")
    workers = _field(d, "workers") or default_workers()
    _need(d["backend"] == "sim" or workers == 1, "workers", "the hardware backend has one robot")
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
                          stroke_end=stroke_end, model_form=model_form, raw=d)


def _model_form(d: Mapping[str, Any], analysis: str) -> dict[str, ModelForm]:
    """The config's model-form factors, checked (names, marginals, the twin's ranges,
    where they apply), in MODEL_FORM_FACTORS order."""
    spec = _field(d, "model_form")
    if not spec:
        return {}
    _need(d["backend"] == "sim", "model_form", "the hardware backend is the robot: its "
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
    if d["physics"] != "pybullet":  # what MuJoCo has not
        mf = out.get("contact_stiffness")
        _need(mf is None or (mf.distribution == "levels" and set(mf.levels) == {0.0}),
              "model_form.contact_stiffness", f"is implemented on the pybullet engine only "
              f"(physics {d['physics']!r} has its own soft contact)")
    return {k: out[k] for k in MODEL_FORM_FACTORS if k in out}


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
    _need(d["backend"] == "sim" or (actuation == "shared" and stroke_end == "clipped"),
          "actuation" if actuation != "shared" else "stroke_end",
          "the hardware backend has its own actuators: the actuation design is the twin's")
    return actuation, stroke_end, float(corr)


@dataclass(frozen=True)
class TrialSpec:
    """One planned trial: a gait from its canonical face on one parameter set."""

    trial_id: str
    gait: Gait
    parameters: dict[str, float]
    sample: int = -1  # robustness: sample index
    parameter: str = ""  # sensitivity: varied parameter ("" = design run)
    percentile: float = 50.0
    clipped: bool = False
    correlation: Any = None  # robustness: the target rank correlation of the samples
    marginals: str = ""  # robustness: the marginals the samples came from
    #: robustness: the sample's model-form draws (the twin's SimConfig values; the
    #: numeric ones are in ``parameters`` too, recorded like the five)
    model_form: Mapping[str, Any] = field(default_factory=dict)
    #: how many attempts of this trial diverged earlier in this run: a twin is
    #: deterministic, so one that diverges again on a fresh retry is recorded as
    #: ``diverged`` (never counted), not tried on and on
    diverged_before: int = 0


def plan(config: CampaignConfig) -> list[TrialSpec]:
    """Every trial of the campaign, in a deterministic order (its analysis's plan)."""
    out: list[TrialSpec] = []
    if config.backend == "hw":
        # the physical robot has its own parameters: "samples" are repeated trials
        for g in config.gaits:
            for k in range(config.samples):
                out.append(TrialSpec(f"g{g.gait_id:02d}-r{k:03d}", g, {}, k))
        return out
    return ANALYSES[config.analysis].plan(config)


def plan_robustness(config: CampaignConfig) -> list[TrialSpec]:
    """The robustness campaign's trials: every gait on every sample of the state library
    (the samples drawn from the campaign seed; per-actuator factors when the config
    asks for them), gait-major."""
    out: list[TrialSpec] = []
    if config.sampler == "random":
        u = random_unit(config.samples, config.seed)
    else:
        u = correlated_unit(config.samples, config.seed, config.correlation)
    samples = samples_from_unit(u, config.marginals)
    if config.actuation == "per_actuator":
        # each actuator's own factor, same marginal, from the campaign seed
        k = PARAMETER_NAMES.index("actuation_factor")
        f = per_actuator_factors(u[:, k], config.seed, config.marginals["actuation_factor"],
                                 config.actuation_correlation, config.sampler)
        samples = [Sample(s.index, {**s.values, **dict(zip(ACTUATOR_FACTOR_NAMES,
                                                           map(float, f[s.index]),
                                                           strict=True))},
                          s.clipped) for s in samples]
    # the model-form factors' draws, a stream of their own (none: nothing added)
    forms = model_form_draws(config.samples, config.seed, config.model_form, config.sampler)
    for g in config.gaits:
        for s in samples:
            form = forms[s.index]
            values = {**s.values, **{k: float(v) for k, v in form.items()
                                     if not isinstance(v, str)}}
            out.append(TrialSpec(f"g{g.gait_id:02d}-s{s.index:03d}", g, values, s.index,
                                 clipped=s.clipped, correlation=config.correlation,
                                 marginals=marginals_text(config.marginals),
                                 model_form=dict(form)))
    return out


def plan_sensitivity(config: CampaignConfig) -> list[TrialSpec]:
    """The sensitivity (tornado) campaign's trials: per gait, the design run, then each
    uncertain parameter at each percentile but the 50th (the design run stands for it),
    the others at their design values."""
    design = P.design_values()
    out: list[TrialSpec] = []
    pv = percentile_values(config.marginals, config.percentiles)
    for g in config.gaits:
        out.append(TrialSpec(f"g{g.gait_id:02d}-design", g, dict(design)))
        for pname in PARAMETER_NAMES:
            for pct in config.percentiles:
                if pct == 50:
                    continue  # the design run stands for every 50th percentile
                vals = dict(design)
                vals[pname] = pv[pname][pct]
                # a soft p10 stiffness cannot carry the design F0 with a buildable rest
                # length: the prestress is limited (counted in the report)
                vals, clipped = buildable(vals)
                out.append(TrialSpec(f"g{g.gait_id:02d}-{pname}-p{pct:g}", g, vals,
                                     parameter=pname, percentile=pct, clipped=clipped))
    return out


@dataclass(frozen=True)
class Analysis:
    """A campaign kind: ``tensegrity-eval campaign NAME``, eval_node's ``analysis``.

    Registered in :data:`ANALYSES`, the one place a kind is added: the CLI's choices,
    eval_node's parameter, the campaign launch file and the docs table read it."""

    name: str
    description: str  #: one line for the docs table and the launch argument
    plan: Callable[[CampaignConfig], list[TrialSpec]]  #: its trials on the twin, in order
    summary: Callable[[Sequence["TrialOutcome"]], str]  #: the table a finished run prints
    #: its part of report.md: (outcomes, report dir, files) -> Markdown lines (writing its
    #: CSV and figures into the dir and naming them in files); [] when it has no trials
    report: Callable[[Sequence["TrialOutcome"], Path, dict[str, Path]], list[str]]
    on_robot: bool = False  #: runs on the hardware backend (samples = repeats per gait)
    per_actuator: bool = False  #: takes ``actuation: per_actuator``
    model_form: bool = False  #: draws the config's ``model_form`` factors
    across_engines: bool = False  #: ``--physics both`` compares it trial by trial


#: The campaign kinds, in the order the report shows them.
ANALYSES: dict[str, Analysis] = {a.name: a for a in (
    Analysis("robustness", "success rate of each gait over correlated samples of the "
             "uncertain parameters (the state library)", plan_robustness,
             robustness_summary, robustness_section, on_robot=True, per_actuator=True,
             across_engines=True, model_form=True),
    Analysis("sensitivity", "centroid travel with one parameter at a time at its "
             "percentiles (tornado)", plan_sensitivity, sensitivity_summary,
             sensitivity_section),
)}


def analyses_markdown() -> str:
    """The docs table of the campaign kinds (:data:`ANALYSES`)."""
    lines = ["| analysis | what it measures | on the robot |", "|---|---|---|"]
    lines += [f"| `{a.name}` | {a.description} | {'yes' if a.on_robot else 'no'} |"
              for a in ANALYSES.values()]
    return "\n".join(lines)


def dispatch_order(specs: Sequence[TrialSpec]) -> list[TrialSpec]:
    """The order trials are handed to workers: the trials that share parameters and a
    start face one after another (stable within them), so a worker's twin reuses its
    settled placement (``TensegrityPhysics.place``) instead of settling the same robot
    again. Outcomes do not depend on it: a reused placement is bit-identical to a
    computed one, and results are reported in plan order."""
    def key(s: TrialSpec) -> tuple:
        return (s.gait.start_face, tuple(sorted(s.parameters.items())),
                tuple(sorted(s.model_form.items())))

    first: dict[tuple, int] = {}
    for i, s in enumerate(specs):
        first.setdefault(key(s), i)
    return sorted(specs, key=lambda s: first[key(s)])


def trial_extra(spec: TrialSpec, analysis: str) -> dict[str, str]:
    """Metadata beyond the TrialRecord, so the report needs nothing but the MCAP files."""
    g = spec.gait
    return {"analysis": analysis, "gait_type": g.gait_type, "n_actuators": str(g.n_actuators),
            "scale": repr(g.scale), "base_id": str(g.base_id),
            "delta_mm": " ".join(repr(d * 1e3) for d in g.delta),
            "sample": str(spec.sample), "parameter": spec.parameter,
            "percentile": repr(spec.percentile), "clipped": "true" if spec.clipped else "false",
            **({"correlation": correlation_text(spec.correlation),
                "marginals": spec.marginals} if spec.correlation is not None else {}),
            **{f"model_form.{k}": v if isinstance(v, str) else repr(float(v))
               for k, v in spec.model_form.items()}}


def correlation_text(matrix) -> str:
    """A correlation matrix as one line: 'identity' or its rows."""
    m = np.asarray(matrix, dtype=float)
    if np.array_equal(m, np.eye(len(m))):
        return "identity"
    return "[" + ", ".join("[" + ", ".join(f"{v:g}" for v in row) + "]" for row in m) + "]"


def marginals_text(marginals) -> str:
    return ", ".join(f"{n} {m.distribution}(mean {m.mean:.6g}, std {m.std:.6g})"
                     for n, m in marginals.items())


@dataclass
class TrialOutcome:
    record: TrialRecord
    extra: dict[str, str]
    path: Path | None


def trial_values(spec: TrialSpec, config: CampaignConfig) -> dict[str, Any]:
    """What the backend is configured with for ``spec``: the sample's parameters [SI],
    the start face (all the hardware takes) and, on the twin, the campaign's actuation
    design and every field a model-form factor sets: the sample's draw, or the twin's
    default where the campaign draws none (a twin that ran a model-form campaign before
    does not keep its last draw)."""
    values: dict[str, Any] = {**spec.parameters, "start_face": spec.gait.start_face}
    if config.backend == "sim":  # the campaign's actuation design, on every engine
        values.update(actuation=config.actuation, stroke_end=config.stroke_end)
        values.update({**MODEL_FORM_DEFAULTS, **spec.model_form})
    return values


def unstable_trials(config: CampaignConfig, specs: Sequence[TrialSpec] | None = None
                    ) -> list[tuple[str, str]]:
    """The planned twin trials (``specs``, default the whole plan) whose configuration
    puts the twin's explicit cables at or beyond their stability limit at its physics
    step (:func:`tensegrity_sim.divergence.step_stability`, from the configuration alone:
    no twin is built): (trial id, why), for a campaign to say before it runs that these
    parameters make the step unstable (such a trial diverges, and is recorded
    ``diverged``). Empty on hardware."""
    if config.backend != "sim":
        return []
    from tensegrity_sim.config import SimConfig, SimConfigError
    from tensegrity_sim.divergence import step_stability

    from tensegrity_eval.campaigns.sampling import for_engine

    out = []
    verdicts: dict[tuple, str | None] = {}
    for spec in plan(config) if specs is None else specs:
        values = for_engine({"physics": config.physics, **trial_values(spec, config)})
        values.pop("start_face", None)  # the same cables on every face
        key = tuple(sorted((k, repr(v)) for k, v in values.items()))
        if key not in verdicts:
            try:
                verdicts[key] = step_stability(SimConfig().with_values(values))
            except (SimConfigError, ValueError):
                verdicts[key] = None  # refused by the twin: the trial says why
        why = verdicts[key]
        if why is not None:
            out.append((spec.trial_id, why))
    return out


def unstable_text(unstable: Sequence[tuple[str, str]], planned: int) -> str:
    """The warning a campaign prints before it runs, for :func:`unstable_trials`."""
    return (f"WARNING: {len(unstable)} of {planned} planned trial(s) put the twin's cables "
            f"beyond their stability limit at its step, e.g. {unstable[0][0]}: "
            f"{unstable[0][1]}; such a trial diverges (recorded as diverged, not counted) "
            "or, just beyond the limit, runs on with a bounded numerical oscillation of "
            "the payload box (counted; docs/simulation.md, 'Divergence'): a smaller "
            "time_step, or a narrower parameter range, runs them inside the limit")


def warn_unstable(config: CampaignConfig, say: Callable[[str], None]) -> None:
    """Say (``say(text)``), before a campaign runs, which of its trials put the twin's
    step beyond the cables' stability limit (nothing for a hardware campaign)."""
    unstable = unstable_trials(config)
    if unstable:
        say(unstable_text(unstable, len(plan(config))))


#: The twin's own value of every field a model-form factor sets (SIM_SETTINGS defaults).
MODEL_FORM_DEFAULTS = {f: SIM_SETTINGS[f].default for m in MODEL_FORM_FACTORS.values()
                       for f in m.fields}


def run_campaign_trial(spec: TrialSpec, backend, config: CampaignConfig, trials_dir: Path,
                       log_messages: bool = True, engine: str = "graph") -> TrialOutcome:
    """Run one trial of the campaign on ``backend`` (:func:`~tensegrity_eval.trial.run.run_trial` with the
    config's executor settings), log every message of it and commit its record
    (``engine``: where it runs, recorded in the log's metadata). An aborted trial's log
    is dropped (it runs again), a tainted one -- another node's commands reached the
    robot, or the robot was interrupted (a firmware watchdog stop, a link drop and
    reconnect, a firmware restart, a lifecycle deactivation, another robot on its port)
    -- kept in ``trials/tainted/`` with the reason."""
    extra = trial_extra(spec, config.analysis)
    extra["engine"] = engine
    if config.backend == "sim":  # which physics engine the twin ran on, which actuation design
        extra["physics"] = config.physics
        extra.update(config.actuation_design())
        if config.model_form:
            extra["model_form"] = config.model_form_design()
    namespace = getattr(backend, "namespace", None)
    if namespace:  # the robot's namespace: the log's topics are fully qualified under it
        extra[NAMESPACE_KEY] = namespace
    path = trials_dir / f"{spec.trial_id}.mcap"
    wall0 = time.perf_counter()
    t0 = backend.now()
    with TrialLog(path) as log:
        if log_messages:
            backend.begin_log(log.write)
        try:
            result = run_trial(Trial(spec.gait, trial_values(spec, config)), backend,
                               config.executor)
        finally:
            if log_messages:
                backend.end_log()
        # every command that reached the robot during the trial must be the campaign's:
        # one that was not (a late one the executor did not see) taints the trial
        take_foreign = getattr(backend, "take_foreign", None)
        foreign = take_foreign() if take_foreign is not None else []
        if foreign and not result.reason.startswith(ForeignTraffic.fault):
            result = TrialResult("aborted", fault_reason(
                ForeignTraffic(backend.foreign_text(foreign))), "unknown")
        # and nothing may have interrupted the robot, whatever the trial's outcome looked
        # like: a firmware watchdog stop (the link stalled mid-gait), a link drop and
        # reconnect, a firmware restart, a lifecycle deactivation
        take_fault = getattr(backend, "take_robot_fault", None)
        interrupted = take_fault() if take_fault is not None else None
        if config.backend == "hw":  # which robot ran it (its firmware's identity)
            try:
                rs = backend.robot_state()
            except Exception:  # noqa: BLE001 - a malformed state names no robot
                rs = None
            if rs is not None and rs.firmware:
                extra[ROBOT_FIRMWARE_KEY] = rs.firmware
        if interrupted and not result.reason.startswith(RobotFault.fault):
            result = TrialResult("aborted", fault_reason(RobotFault(interrupted)), "unknown")
        if (result.outcome == "aborted" and result.reason.startswith(Diverged.fault)
                and spec.diverged_before and config.backend == "sim"):
            result = TrialResult("diverged", f"{result.reason} (again on a fresh retry: "
                                 "these parameters make the twin diverge; not counted)",
                                 "unknown", result.travel, result.duration, result.phases)
        record = TrialRecord(
            campaign=config.campaign, trial_id=spec.trial_id, gait_id=spec.gait.gait_id,
            start_face=spec.gait.start_face, expected_face=spec.gait.expected_face,
            final_face=result.final_face, parameters=spec.parameters, seed=config.seed,
            outcome=result.outcome, reason=result.reason, travel=result.travel,
            duration=time.perf_counter() - wall0,
            sim_duration=(round(backend.now() * 1e9) - round(t0 * 1e9)) / 1e9,  # exact on ns
            code_version=code_version(), backend=config.backend)
        if record.outcome == "aborted":
            if foreign or interrupted or result.reason.startswith((RobotFault.fault,
                                                                    RobotChanged.fault)):
                # kept for inspection (with the commands that arrived, or the states of
                # the stop), outside the trials a resume or report reads; it runs again
                log.commit(record, extra, dest=tainted_path(trials_dir, spec.trial_id))
            else:
                log.abandon()  # an unfinished trial is never counted; it runs again on resume
            return TrialOutcome(record, extra, None)
        return TrialOutcome(record, extra, log.commit(record, extra))


#: A hardware trial's log metadata key for the robot that ran it (RobotState.firmware:
#: version, capabilities, actuators and STATE rate from its HELLO).
ROBOT_FIRMWARE_KEY = "robot_firmware"
#: Where a tainted trial's log is kept (``trials/tainted/``): never read as a result.
TAINTED_DIR = "tainted"


def tainted_path(trials_dir: Path, trial_id: str) -> Path:
    """A new file in ``trials/tainted/`` for an attempt of ``trial_id`` (never overwriting)."""
    d = Path(trials_dir) / TAINTED_DIR
    k = 0
    while True:
        p = d / (f"{trial_id}.mcap" if k == 0 else f"{trial_id}.{k}.mcap")
        if not p.exists():
            return p
        k += 1


def load_outcomes(trials_dir: Path, bad: list[tuple[Path, str]] | None = None,
                  unmovable: list[tuple[Path, str]] | None = None) -> list[TrialOutcome]:
    """Every valid trial log in ``trials_dir`` (see :func:`validate_trial_file`). A bad
    file is moved to ``trials/corrupt/`` and appended to ``bad`` as (new path, reason);
    when ``bad`` is None a bad file raises LogError instead. A bad file that cannot be
    moved (a read-only ``trials/``) raises LogError naming it, the reason it is bad and
    why it stays (a resume must not write over it) -- unless ``unmovable`` is given
    (``report``, which only reads): then it is left in place and appended there as
    (path, reason)."""
    out = []
    for p in trial_files(trials_dir):
        try:
            record, extra = validate_trial_file(p)
        except LogError as e:
            if bad is None:
                raise
            try:
                bad.append((quarantine(p), str(e)))
            except OSError as q:
                why = (f"{e}; it cannot be moved to {p.parent / 'corrupt'}: "
                       f"{q.strerror or q}")
                if unmovable is None:
                    raise LogError(f"{why} (make {p.parent} writable, or move the file "
                                   "away, and run again)") from None
                unmovable.append((p, why))
            continue
        out.append(TrialOutcome(record, extra, p))
    return out


@dataclass
class CampaignSummary:
    """What a campaign run did, against what it was asked."""

    planned: list[str]
    logged: list[str]  # planned trials with a valid log now
    counted: int
    infeasible: int
    aborted: list[tuple[str, str]]  # aborted attempts: (trial id, reason); ids may repeat
    restarts: int
    corrupt: list[tuple[Path, str]]
    #: worker processes lost (local and Dask engines), one entry per loss: its cause and
    #: how many unfinished trials went round again (not charged an attempt each)
    lost_workers: list[str] = field(default_factory=list)
    #: robots the campaign stopped running trials on, and why (another robot answered on
    #: one's port): their remaining trials are missing, resumable
    stopped: list[str] = field(default_factory=list)
    #: trials the twin diverged on twice (recorded ``diverged``: done, never counted),
    #: per gait id
    diverged_gaits: dict[int, int] = field(default_factory=dict)
    #: logged trials the robot or the twin refused (``rejected``): (trial id, reason);
    #: not counted, so the campaign is not complete; they run again on resume
    rejected: list[tuple[str, str]] = field(default_factory=list)

    @property
    def diverged(self) -> int:
        """How many trials the twin diverged on twice."""
        return sum(self.diverged_gaits.values())

    @property
    def missing(self) -> list[str]:
        have = set(self.logged)
        return [t for t in self.planned if t not in have]

    @property
    def complete(self) -> bool:
        """Every planned trial is counted, or said to be infeasible or diverged."""
        return not self.missing and not self.rejected

    def faults(self) -> dict[str, int]:
        """Aborted attempts by fault class (``link lost``, ``foreign traffic``, ...), and
        the lost workers: the faults of the run, kept apart from the infeasible samples."""
        out: dict[str, int] = {}
        for _, why in self.aborted:
            cls = next((f for f in FAULT_CLASSES if why.startswith(f)), "other")
            out[cls] = out.get(cls, 0) + 1
        if self.lost_workers:
            out["worker lost"] = out.get("worker lost", 0) + len(self.lost_workers)
        return out

    def text(self, command_hint: str = "run the same command again") -> str:
        lines = [f"trials: {len(self.planned)} planned, {len(self.logged)} logged, {self.counted} "
                 f"counted, {self.infeasible} infeasible, "
                 + (f"{self.diverged} diverged, " if self.diverged else "")
                 + (f"{len(self.rejected)} rejected, " if self.rejected else "")
                 + f"{len(self.aborted)} aborted attempt(s), {self.restarts} worker restart(s)"]
        faults = self.faults()
        if faults:
            lines.append("faults of the run (aborted, run again; infeasible samples are not "
                         "faults): " + ", ".join(f"{k} {v}" for k, v in faults.items()))
        for tid, why in self.aborted:
            lines.append(f"aborted {tid}: {why}")
        for why in self.lost_workers:
            lines.append(f"worker lost: {why}")
        for why in self.stopped:
            lines.append(f"STOPPED on a robot: {why}")
        for path, why in self.corrupt:
            lines.append(f"bad trial log moved to {path}: {why}")
        for tid, why in self.rejected:
            lines.append(f"rejected {tid}: {why}")
        if self.diverged:
            per_gait = ", ".join(f"gait {g}: {n}" for g, n in sorted(self.diverged_gaits.items()))
            lines.append(f"{self.diverged} trial(s) diverged twice on the twin (recorded as "
                         f"diverged, not counted; report.md lists them)"
                         + (f": {per_gait}" if per_gait else ""))
        if self.missing or self.rejected:
            shown = ", ".join(self.missing[:10]) + (" ..." if len(self.missing) > 10 else "")
            what = [f"{len(self.missing)} planned trial(s) did not run: {shown}"] \
                if self.missing else []
            if self.rejected:
                what.append(f"{len(self.rejected)} trial(s) were rejected and not counted "
                            "(they run again; fix what refused them first)")
            lines.append(f"INCOMPLETE: {'; '.join(what)}; {command_hint} to resume "
                         "(finished trials are kept)")
        return "\n".join(lines)
