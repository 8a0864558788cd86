"""Whether the posterior's trials lie where the bank has trials (docs/calibration.md): a
surrogate is trusted inside the region its bank sampled and extrapolates outside it.

The bank's support is, per gait and parameter, the central 99 % of its trials' values.
The posterior's trials are its resampled robots, each with its trial-level values at the
model's common points. The share of them outside a gait's support in any parameter is
that gait's *outside* fraction. Above :data:`OUTSIDE_LIMIT` the calibration is not to be
trusted on that gait: the bank is to be extended, over the posterior's robots (a
campaign config, :func:`extension_config`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tensegrity_eval.calibration.inference import Model, Posterior, trial_level_draws
from tensegrity_eval.calibration.model import FIXED, HYPERPARAMETERS, TRIAL_LEVEL
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES

#: Above this share of the posterior's trials outside a gait's bank, that gait's bank is
#: to be extended.
OUTSIDE_LIMIT = 0.05
#: The bank's support: this central share of its trials' values, per parameter.
SUPPORT = 0.99


@dataclass(frozen=True)
class Outside:
    """A gait whose bank the posterior's trials leave: the share outside, and the share
    per parameter (the parameter that leaves most first)."""

    gait_id: int
    share: float
    by_parameter: dict[str, float]


def outside(model: Model, posterior: Posterior, gaits: Sequence[int], robots: int = 500,
            seed: int = 3) -> list[Outside]:
    """Each of ``gaits`` with its outside fraction (see the module), worst first."""
    thetas = posterior.resample(robots, np.random.default_rng(seed))
    inner = trial_level_draws(thetas, model.u, model.prior.marginals)  # (R, S, 2)
    fixed = np.broadcast_to(thetas[:, None, :len(FIXED)], inner.shape[:2] + (len(FIXED),))
    x = np.concatenate([fixed, inner], axis=-1).reshape(-1, len(PARAMETER_NAMES))
    a = (1.0 - SUPPORT) / 2
    rows = []
    for g in gaits:
        bx = model.bank.of_gait(g)[0]
        lo, hi = np.quantile(bx, a, axis=0), np.quantile(bx, 1 - a, axis=0)
        out = (x < lo) | (x > hi)
        rows.append(Outside(int(g), float(out.any(axis=1).mean()),
                            {p: float(out[:, j].mean()) for j, p in enumerate(PARAMETER_NAMES)}))
    return sorted(rows, key=lambda r: -r.share)


def predictive_parameters(posterior: Posterior, widen: float = 1.0) -> dict[str, dict]:
    """The campaign config ``parameters`` of the posterior's robots: each fixed value at
    its posterior mean with ``widen`` x its posterior std; each trial-level value at the
    posterior mean of its mean with ``widen`` x the predictive spread sqrt(E[sd^2] +
    Var(mean)) (every std at least 1e-6 of its mean: a config needs std > 0)."""
    w, t = posterior.weights, posterior.thetas

    def moments(col: int) -> tuple[float, float]:
        m = float(w @ t[:, col])
        return m, float(np.sqrt(max(float(w @ (t[:, col] - m) ** 2), 1e-18)))

    params = {}
    for j, name in enumerate(PARAMETER_NAMES[:len(FIXED)]):
        m, s = moments(j)
        params[name] = {"mean": m, "std": widen * max(s, 1e-6 * abs(m))}
    for name, (mu, sd) in TRIAL_LEVEL.items():
        m, s = moments(HYPERPARAMETERS.index(mu))
        spread = float(np.sqrt(w @ t[:, HYPERPARAMETERS.index(sd)] ** 2 + s * s))
        params[name] = {"mean": m, "std": widen * max(spread, 1e-6 * abs(m), 1e-9)}
    return params


def extension_config(posterior: Posterior, gaits: Sequence[int], library: str,
                     samples: int = 200, widen: float = 1.5, seed: int = 35) -> dict:
    """A robustness campaign config whose trials cover the posterior's robots
    (:func:`predictive_parameters` widened by ``widen``), on ``gaits``: its trials extend
    the bank."""
    return {"campaign": "bank-extension", "library": library, "gaits": [int(g) for g in gaits],
            "samples": samples, "seed": seed, "sampler": "lhs-iman-conover",
            "parameters": predictive_parameters(posterior, widen)}
