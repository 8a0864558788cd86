"""A campaign's trials: what one is (:class:`TrialSpec` planned, :class:`LoggedTrial`
logged), the robustness and sensitivity plans, the order trials go to workers, and what
a backend is configured with and a log records for one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import RobotKind, TrialRecord

from tensegrity_eval.campaigns.config import (MODEL_FORM_DEFAULTS, CampaignConfig, correlation_text,
                                              marginals_text)
from tensegrity_eval.campaigns.sampling import (ACTUATOR_FACTOR_NAMES, PARAMETER_NAMES, Sample, buildable,
                                                correlated_unit, model_form_draws, per_actuator_factors,
                                                percentile_values, random_unit, samples_from_unit)
from tensegrity_eval.trial.gait import Gait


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


@dataclass
class LoggedTrial:
    """A trial as its log holds it: the record, the metadata beyond it (:func:`trial_extra`,
    the engine, the design, ...) and the log's path (None: not written, an aborted trial
    whose log was dropped)."""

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
    if config.backend == RobotKind.SIM:  # the campaign's actuation design, on every engine
        values.update(actuation=config.actuation, stroke_end=config.stroke_end,
                      face_sensor=config.face_sensor)
        values.update({**MODEL_FORM_DEFAULTS, **spec.model_form})
    return values
