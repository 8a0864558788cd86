"""A planted outcome model standing in for the twin, for the calibration's tests and its
benchmark: six gaits, each rolling when a linear score of the standardised parameters is
positive, staying below a second threshold, else ending on another face."""
from __future__ import annotations

import numpy as np

from tensegrity_msgs_py.interfaces import TrialRecord

from tensegrity_eval.calibration.inference import Experiment
from tensegrity_eval.calibration.model import trial_values
from tensegrity_eval.campaigns.plans import TrialSpec, trial_extra
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES, default_marginals
from tensegrity_eval.logs.mcaplog import TrialLog

MARGINALS = default_marginals(0.4)
DESIGN = np.array([MARGINALS[p].mean for p in PARAMETER_NAMES])
STD = np.array([MARGINALS[p].std for p in PARAMETER_NAMES])
#: gait -> (weights of the standardised k, F0, m, a, s; offset): the planted "physics"
GAITS = {1: ([0.3, 0.0, 0.0, 2.0, 1.0], 0.3), 2: ([1.5, -1.0, 0.0, 0.8, 0.0], 0.2),
         3: ([0.0, 0.5, -1.5, 1.2, 0.5], -0.2), 4: ([0.8, 0.0, -0.8, 1.5, -0.5], 0.4),
         5: ([0.0, 1.0, 0.0, 1.0, 1.5], -0.5), 6: ([1.0, 1.0, 1.0, 1.0, 0.0], 0.0)}
RUN, UNSEEN = (1, 2, 3), (4, 5, 6)


def planted(gait: int, x: np.ndarray) -> np.ndarray:
    """The planted outcome classes of ``gait`` on parameters ``x`` (n, 5)."""
    beta, offset = GAITS[gait]
    score = ((x - DESIGN) / STD) @ np.array(beta) + offset
    return np.where(score > 0, "success",
                    np.where(score > -1.2, "stayed", "other:TC-2")).astype(object)


def experiment(truth: np.ndarray, repeats: int, rng) -> Experiment:
    """``repeats`` trials of each of :data:`RUN` by the hidden robot ``truth``."""
    ids, classes = [], []
    for g in RUN:
        ids += [g] * repeats
        classes += list(planted(g, trial_values(truth, repeats, MARGINALS, rng)))
    return Experiment(np.array(ids), np.array(classes, dtype=object))


def write_trials(directory, library, planted_ids, xs_by_gait, campaign):
    """Campaign logs in ``directory``/trials: for each library gait, a trial per row of its
    ``xs_by_gait`` parameters, classed by the planted gait ``planted_ids[gait]``."""
    for gid, xs in xs_by_gait.items():
        g = library.get(gid)
        for j, (x, c) in enumerate(zip(xs, planted(planted_ids[gid], xs), strict=True)):
            final = (g.expected_face if c == "success" else g.start_face if c == "stayed"
                     else "TC-2")
            params = dict(zip(PARAMETER_NAMES, map(float, x), strict=True))
            spec = TrialSpec(f"g{gid:02d}-s{j:03d}", g, params, sample=j)
            rec = TrialRecord(campaign, spec.trial_id, gid, g.start_face, g.expected_face, final,
                              params, 0, "success" if c == "success" else "failure")
            with TrialLog(directory / "trials" / f"{spec.trial_id}.mcap") as log:
                log.commit(rec, {**trial_extra(spec, "robustness"), "engine": "local"})
