"""The calibration model (docs/calibration.md): a robot is seven hyperparameters -- its
fixed tendon stiffness, prestress and node mass, and the mean and spread of its
trial-level actuation factor and slope -- with a prior taken from a campaign config's
uncertainty model, and a trial's observation is its outcome class.

SI throughout (N/m, N, kg, 1, rad); the parameter order is
:data:`tensegrity_eval.campaigns.sampling.PARAMETER_NAMES`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy import stats

from tensegrity_msgs_py.interfaces import TrialOutcome, TrialRecord

from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES, Marginal, max_prestress

#: The robot's hyperparameters, in this order (theta's columns).
HYPERPARAMETERS = ("tendon_stiffness", "initial_prestress", "equivalent_node_mass",
                   "actuation_mean", "actuation_sd", "slope_mean", "slope_sd")
#: The parameters one robot keeps for every trial (theta's first three columns).
FIXED = ("tendon_stiffness", "initial_prestress", "equivalent_node_mass")
#: The parameters each trial draws: parameter -> its (mean, spread) hyperparameters.
TRIAL_LEVEL = {"actuation_factor": ("actuation_mean", "actuation_sd"),
               "slope": ("slope_mean", "slope_sd")}
#: Units of the hyperparameters, for tables.
UNITS = {"tendon_stiffness": "N/m", "initial_prestress": "N", "equivalent_node_mass": "kg",
         "actuation_mean": "1", "actuation_sd": "1", "slope_mean": "rad", "slope_sd": "rad"}


class CalibrationError(ValueError):
    """Observations, a bank or a prior the calibration cannot use."""


#: The class of a trial whose robot could not stand on the gait's start face (the
#: outcome ``infeasible``): it says nothing about the gait but something about the robot
#: (a soft or weakly prestressed robot rolls off a face), so it is observed.
INFEASIBLE = str(TrialOutcome.INFEASIBLE)


def outcome_class(record: TrialRecord) -> str | None:
    """A trial's observation (docs/calibration.md): ``success``, ``stayed`` (a failure back
    on its start face), ``other:<face>`` (a failure elsewhere), ``timeout`` or
    ``infeasible`` (the robot did not stand on the start face); None for a trial that says
    nothing about the robot (aborted, rejected, diverged)."""
    if record.outcome == TrialOutcome.INFEASIBLE:
        return INFEASIBLE
    if record.outcome == TrialOutcome.SUCCESS:
        return str(TrialOutcome.SUCCESS)
    if record.outcome == TrialOutcome.FAILURE:
        return "stayed" if record.final_face == record.start_face else f"other:{record.final_face}"
    if record.outcome == TrialOutcome.TIMEOUT:
        return str(TrialOutcome.TIMEOUT)
    return None


def truncated_ppf(marginal: Marginal, u: np.ndarray, high: np.ndarray | None = None) -> np.ndarray:
    """The marginal's inverse CDF at ``u``, truncated to [low, min(high, ``high``)]
    element-wise (``high`` an array: F0's bound follows each sampled k)."""
    hi = np.full(np.shape(u), marginal.high) if high is None else np.minimum(marginal.high, high)
    b = marginal.base
    lo_p, hi_p = b.cdf(marginal.low), b.cdf(hi)
    return np.clip(b.ppf(lo_p + np.asarray(u) * (hi_p - lo_p)), marginal.low, hi)


def truncated_logpdf(marginal: Marginal, x: np.ndarray, high: np.ndarray | None = None) -> np.ndarray:
    """log density of the truncated marginal at ``x`` (-inf outside its interval)."""
    hi = np.full(np.shape(x), marginal.high) if high is None else np.minimum(marginal.high, high)
    b = marginal.base
    mass = b.cdf(hi) - b.cdf(marginal.low)  # 0 or less: an empty interval (F0's bound below its low)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = b.logpdf(x) - np.log(np.where(mass > 0, mass, np.nan))
    return np.where((x >= marginal.low) & (x <= hi) & (mass > 0), out, -np.inf)


@dataclass(frozen=True)
class Prior:
    """The prior of theta from a campaign config's marginals of the five parameters
    (docs/calibration.md): the fixed values and the trial-level means drawn from them
    (F0 bounded by what the drawn k carries), the trial-level spreads half-normal with
    scale ``sd_scale`` x that marginal's std."""

    marginals: Mapping[str, Marginal]
    sd_scale: float = 1.0

    def __post_init__(self) -> None:
        missing = [p for p in PARAMETER_NAMES if p not in self.marginals]
        if missing:
            raise CalibrationError(f"the prior needs a marginal of {', '.join(missing)}")
        if not self.sd_scale > 0:
            raise CalibrationError(f"sd_scale must be > 0, got {self.sd_scale!r}")

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` draws of theta, (n, 7) in :data:`HYPERPARAMETERS` order."""
        m = self.marginals
        u = rng.random((n, 7))
        k = truncated_ppf(m["tendon_stiffness"], u[:, 0])
        f0 = truncated_ppf(m["initial_prestress"], u[:, 1], np.vectorize(max_prestress)(k))
        mass = truncated_ppf(m["equivalent_node_mass"], u[:, 2])
        a_mean = truncated_ppf(m["actuation_factor"], u[:, 3])
        s_mean = truncated_ppf(m["slope"], u[:, 5])
        half = stats.halfnorm
        a_sd = half.ppf(u[:, 4]) * self.sd_scale * m["actuation_factor"].std
        s_sd = half.ppf(u[:, 6]) * self.sd_scale * m["slope"].std
        return np.column_stack([k, f0, mass, a_mean, a_sd, s_mean, s_sd])

    def log_density(self, thetas: np.ndarray) -> np.ndarray:
        """log prior density of each theta (M, 7) (-inf outside the prior's support)."""
        m = self.marginals
        k = thetas[:, 0]
        total = truncated_logpdf(m["tendon_stiffness"], k)
        total = total + truncated_logpdf(m["initial_prestress"], thetas[:, 1],
                                         np.vectorize(max_prestress)(k))
        total = total + truncated_logpdf(m["equivalent_node_mass"], thetas[:, 2])
        total = total + truncated_logpdf(m["actuation_factor"], thetas[:, 3])
        total = total + truncated_logpdf(m["slope"], thetas[:, 5])
        for col, p in ((4, "actuation_factor"), (6, "slope")):
            scale = self.sd_scale * m[p].std
            with np.errstate(divide="ignore"):
                total = total + np.where(thetas[:, col] >= 0,
                                         stats.halfnorm.logpdf(thetas[:, col], scale=scale),
                                         -np.inf)
        return total



def trial_values(theta: np.ndarray, n: int, marginals: Mapping[str, Marginal],
                 rng: np.random.Generator) -> np.ndarray:
    """``n`` trials' parameters (n, 5) of the robot ``theta`` (7,): its fixed values, and
    each trial's actuation factor and slope drawn from N(mean, sd) truncated to the
    marginal's interval."""
    out = np.empty((n, len(PARAMETER_NAMES)))
    out[:, :3] = theta[:3]
    for col, (p, (mu_name, sd_name)) in zip((3, 4), TRIAL_LEVEL.items(), strict=True):
        mu, sd = theta[HYPERPARAMETERS.index(mu_name)], theta[HYPERPARAMETERS.index(sd_name)]
        lo, hi = marginals[p].low, marginals[p].high
        sd = max(float(sd), 1e-12)
        out[:, col] = stats.truncnorm.rvs((lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd,
                                          size=n, random_state=rng)
    return out
