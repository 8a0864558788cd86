"""What a calibration reads from trial logs (docs/calibration.md): an experiment -- each
trial's gait and outcome class, never the parameters a sim campaign's logs record, so a
sim campaign stands in for a robot -- and a bank, a twin campaign's trials with their
sampled parameters. Refused with the trial named: a gait not in the library (or another
actuation under its id), a trial from another start face than the library's gait.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from tensegrity_eval.calibration.bank import Bank
from tensegrity_eval.calibration.inference import Experiment
from tensegrity_eval.calibration.model import CalibrationError, outcome_class
from tensegrity_eval.campaigns.plans import LoggedTrial
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES
from tensegrity_eval.trial.gait import GaitError, GaitLibrary


def _checked_gait(trial: LoggedTrial, library: GaitLibrary):
    r = trial.record
    try:
        gait = library.get(r.gait_id)
    except GaitError:
        raise CalibrationError(f"trial {r.trial_id}: gait {r.gait_id} is not in the library "
                               "(calibrate with the library its campaign ran)") from None
    logged = trial.extra.get("delta_mm")
    if logged is not None:
        delta = tuple(float(v) * 1e-3 for v in logged.split())
        if len(delta) != len(gait.delta) or any(abs(a - b) > 1e-9 for a, b in
                                                zip(delta, gait.delta, strict=True)):
            raise CalibrationError(f"trial {r.trial_id}: gait {r.gait_id} ran another actuation "
                                   "than the library's gait of that id (another library?)")
    if r.start_face != gait.start_face:
        raise CalibrationError(f"trial {r.trial_id}: started on {r.start_face}, the library's "
                               f"gait {r.gait_id} starts on {gait.start_face}: the trials use "
                               "another start-face convention")
    return gait


def experiment_from_trials(trials: Sequence[LoggedTrial], library: GaitLibrary
                           ) -> tuple[Experiment, dict[str, int]]:
    """(the experiment of ``trials``, how many were left out by outcome). Reads each
    trial's gait, outcome, start and final face only."""
    ids: list[int] = []
    classes: list[str] = []
    left_out: dict[str, int] = {}
    for t in trials:
        _checked_gait(t, library)
        c = outcome_class(t.record)
        if c is None:
            left_out[t.record.outcome] = left_out.get(t.record.outcome, 0) + 1
            continue
        ids.append(t.record.gait_id)
        classes.append(c)
    if not ids:
        raise CalibrationError("no trial says anything about the robot (every one aborted, "
                               "rejected or diverged)")
    return Experiment(np.array(ids), np.array(classes, dtype=object)), left_out


def bank_from_trials(trials: Sequence[LoggedTrial], library: GaitLibrary) -> Bank:
    """The bank of a twin campaign's ``trials``: gait, the five sampled parameters [SI]
    and outcome class of every trial that has one."""
    ids, xs, classes = [], [], []
    faces: dict[int, str] = {}
    for t in trials:
        faces[t.record.gait_id] = _checked_gait(t, library).start_face
        c = outcome_class(t.record)
        if c is None:
            continue
        p = t.record.parameters
        missing = [n for n in PARAMETER_NAMES if n not in p]
        if missing:
            raise CalibrationError(f"trial {t.record.trial_id} records no {', '.join(missing)}: "
                                   "a bank is a twin campaign's trials")
        ids.append(t.record.gait_id)
        xs.append([float(p[n]) for n in PARAMETER_NAMES])
        classes.append(c)
    if not ids:
        raise CalibrationError("the bank has no trial with an outcome class")
    return Bank(np.array(ids), np.array(xs), np.array(classes, dtype=object), np.zeros(len(ids)),
                faces)
