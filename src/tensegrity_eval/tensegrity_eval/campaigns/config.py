"""What a campaign config is: its settings table (the fields, their defaults and valid
values: :data:`CAMPAIGN_SETTINGS`, from which the shipped campaign.yaml and the table in
docs/campaign.md are generated), the campaign's stepping mode of a sim node, the errors
and :class:`CampaignConfig`, the validated config a campaign runs. Reading and checking
a YAML file is :mod:`.loading`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tensegrity_msgs_py.imu import FACE_SENSORS
from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_msgs_py.settings import Setting, Settings
from tensegrity_sim.config import ACTUATION_MODES, SIM_SETTINGS, STROKE_ENDS
from tensegrity_sim.registry import DEFAULT_ENGINE, ENGINE_NAMES

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.campaigns.sampling import MODEL_FORM_FACTORS, Marginal, ModelForm
from tensegrity_eval.trial.executor import POLL, SETTLE_TIMEOUT, ExecutorSettings
from tensegrity_eval.trial.gait import Gait, GaitLibrary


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
    Setting("backend", RobotKind.SIM.value, "the twin (sim nodes) or the robot (hw node)",
            choices=tuple(RobotKind)),
    Setting("workers", 0, "parallel sim nodes or worker processes (0 = one per core of this "
            "machine; the trials are the same for any number)", "", 0, 64),
    Setting("settle_timeout", SETTLE_TIMEOUT, "per executor phase, after the slew time (the "
            "gait search, the transition model and the studies run with the campaign's)",
            "s", 1.0, 600.0),
    Setting("physics", DEFAULT_ENGINE, "the twin's physics engine (sim backend; recorded with "
            "every trial)", choices=ENGINE_NAMES),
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
    Setting("face_sensor", "contact", "how the twin names the face it rests on, at the "
            "start and the end of a trial: contact (which nodes touch the ground) or imu (as "
            "a robot with an IMU does; a calibration bank for such a robot: "
            "docs/calibration.md)", choices=FACE_SENSORS),
    Setting("model_form", {}, "robustness on the twin: model-form factors drawn per sample "
            "like a parameter, {factor: default | {distribution: uniform|loguniform, low, "
            "high} | {levels: [...]}} (SI; factors: friction, rolling_friction, "
            "contact_stiffness, mass_model; docs/parameters.md)", value_type=dict),
])


#: Valid ``workers`` of a config (inclusive), from the table.
WORKERS_RANGE = tuple(int(b) for b in CAMPAIGN_SETTINGS["workers"].bounds)


def default_workers() -> int:
    """One worker per core this process may use."""
    return max(1, len(os.sched_getaffinity(0)))


def settings_markdown() -> str:
    return CAMPAIGN_SETTINGS.markdown()


def campaign_yaml() -> str:
    """The shipped campaign.yaml: every field at its default (the name 'robustness')."""
    return CAMPAIGN_SETTINGS.yaml(
        "# The paper's robustness campaign (the defaults; every field is optional).\n"
        "# Units are SI. Generated from tensegrity_eval.campaigns.config.CAMPAIGN_SETTINGS; see\n"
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
    physics: str = DEFAULT_ENGINE
    actuation: str = "shared"
    actuation_correlation: float = 1.0  # shared: every actuator the same factor
    stroke_end: str = "clipped"
    #: how the twin names its face (contact or imu: tensegrity_msgs_py.imu)
    face_sensor: str = "contact"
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


def correlation_text(matrix) -> str:
    """A correlation matrix as one line: 'identity' or its rows."""
    m = np.asarray(matrix, dtype=float)
    if np.array_equal(m, np.eye(len(m))):
        return "identity"
    return "[" + ", ".join("[" + ", ".join(f"{v:g}" for v in row) + "]" for row in m) + "]"


def marginals_text(marginals) -> str:
    return ", ".join(f"{n} {m.distribution}(mean {m.mean:.6g}, std {m.std:.6g})"
                     for n, m in marginals.items())


#: The twin's own value of every field a model-form factor sets (SIM_SETTINGS defaults).
MODEL_FORM_DEFAULTS = {f: SIM_SETTINGS[f].default for m in MODEL_FORM_FACTORS.values()
                       for f in m.fields}
