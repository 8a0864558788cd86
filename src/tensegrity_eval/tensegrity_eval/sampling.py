"""Sampling of the five uncertain parameters.

Distributions (paper default): normal with mean = design value and standard deviation
= 0.4 x design value, truncated to the parameter's physical validity range
(:data:`tensegrity_msgs_py.parameters.UNCERTAIN`) with ``scipy.stats.truncnorm`` -- i.e.
the normal density renormalised on the valid interval, so no sample is ever invalid and
none piles up on a bound. Percentiles (for the tornado analysis) are those of the
truncated distribution.

Correlated random sampling: a Latin hypercube (``scipy.stats.qmc.LatinHypercube``) in
the unit cube, re-ordered column by column with the Iman-Conover method so that its
rank correlation approaches a target matrix (identity by default), then mapped through
each marginal's inverse CDF. Iman & Conover, "A distribution-free approach to inducing
rank correlation among input variables", Commun. Stat. B 11 (1982) 311-334.

One joint constraint: the tendon rest length L0 = L_ref - F0/k must stay positive. A
sample with F0 >= 0.9 k L_ref (rest length below 12 mm) has F0 clipped to 0.9 k L_ref,
and the clipping is recorded with the sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy import stats
from scipy.stats import qmc

from tensegrity_msgs_py.parameters import UNCERTAIN
from tensegrity_msgs_py.robot import robot_description

PARAMETER_NAMES = tuple(UNCERTAIN)  # paper order
MAX_PRESTRESS_FRACTION = 0.9


class SamplingError(ValueError):
    """A distribution or correlation matrix that cannot be sampled."""


@dataclass(frozen=True)
class Marginal:
    """Truncated normal marginal of one parameter (SI)."""

    name: str
    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self):
        if not (math.isfinite(self.mean) and math.isfinite(self.std) and self.std > 0):
            raise SamplingError(f"{self.name}: mean {self.mean!r} and std {self.std!r} must be "
                                "finite with std > 0")
        if not self.low < self.high:
            raise SamplingError(f"{self.name}: empty truncation interval [{self.low}, {self.high}]")

    @property
    def dist(self):
        a = (self.low - self.mean) / self.std
        b = (self.high - self.mean) / self.std
        return stats.truncnorm(a, b, loc=self.mean, scale=self.std)

    def ppf(self, q):
        return self.dist.ppf(q)


def default_marginals(std_factor: float = 0.4) -> dict[str, Marginal]:
    """Mean = design value, std = ``std_factor`` x design, truncated to validity."""
    out = {}
    for name, p in UNCERTAIN.items():
        out[name] = Marginal(name, p.value, std_factor * abs(p.value), p.low, p.high)
    return out


def iman_conover(x: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Reorder each column of ``x`` (N x d) so its rank correlation approaches ``target``."""
    n, d = x.shape
    target = np.asarray(target, dtype=float)
    if target.shape != (d, d):
        raise SamplingError(f"correlation matrix must be {d}x{d}, got {target.shape}")
    if not np.allclose(target, target.T) or not np.allclose(np.diag(target), 1.0):
        raise SamplingError("correlation matrix must be symmetric with a unit diagonal")
    try:
        p = np.linalg.cholesky(target)
    except np.linalg.LinAlgError:
        raise SamplingError("correlation matrix is not positive definite") from None
    if n < d + 2:
        return x.copy()
    # van der Waerden scores, each column a permutation of the same scores
    scores = stats.norm.ppf(np.arange(1, n + 1) / (n + 1))
    ranks = np.argsort(np.argsort(x, axis=0), axis=0)
    s = scores[ranks]
    e = np.corrcoef(s, rowvar=False)
    q = np.linalg.cholesky(e)
    t = s @ np.linalg.inv(q).T @ p.T
    out = np.empty_like(x)
    for j in range(d):
        order = np.argsort(np.argsort(t[:, j]))
        out[:, j] = np.sort(x[:, j])[order]
    return out


@dataclass(frozen=True)
class Sample:
    index: int
    values: dict[str, float]  # SI
    clipped: bool = False


def joint_fix(values: dict[str, float]) -> tuple[dict[str, float], bool]:
    """Clip the prestress to 0.9 k L_ref (rest length >= 12 mm); returns (values, clipped)."""
    lim = MAX_PRESTRESS_FRACTION * values["tendon_stiffness"] * robot_description().tendon_reference_length
    if values["initial_prestress"] >= lim:
        return {**values, "initial_prestress": lim}, True
    return values, False


def correlated_samples(n: int, seed: int, marginals: Mapping[str, Marginal] | None = None,
                       correlation: np.ndarray | None = None) -> list[Sample]:
    """``n`` samples of the five parameters: LHS + Iman-Conover + truncated-normal ppf."""
    if n < 1:
        raise SamplingError(f"sample count must be >= 1, got {n}")
    marginals = dict(marginals or default_marginals())
    d = len(PARAMETER_NAMES)
    corr = np.eye(d) if correlation is None else np.asarray(correlation, dtype=float)
    u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    u = iman_conover(u, corr)
    out = []
    for i in range(n):
        vals = {name: float(marginals[name].ppf(u[i, j])) for j, name in enumerate(PARAMETER_NAMES)}
        vals, clipped = joint_fix(vals)
        out.append(Sample(i, vals, clipped))
    return out


def percentile_values(marginals: Mapping[str, Marginal] | None = None,
                      percentiles: Sequence[float] = (10, 50, 90)) -> dict[str, dict[float, float]]:
    """Each parameter at the given percentiles of its marginal."""
    marginals = dict(marginals or default_marginals())
    return {name: {p: float(m.ppf(p / 100.0)) for p in percentiles} for name, m in marginals.items()}


def rank_correlation(samples: Sequence[Sample]) -> np.ndarray:
    x = np.array([[s.values[n] for n in PARAMETER_NAMES] for s in samples])
    return stats.spearmanr(x).statistic
