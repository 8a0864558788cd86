"""Sampling of the five uncertain parameters.

Marginals (paper default): mean = design value, standard deviation = 0.4 x design value,
normal, truncated to the parameter's physical validity range
(:data:`tensegrity_msgs_py.parameters.UNCERTAIN`) -- the density renormalised on the
valid interval, so no sample is ever invalid and none piles up on a bound. A marginal
may instead be ``lognormal`` (same mean and standard deviation, strictly positive, the
usual model of a positive quantity known to a relative error), truncated the same way.
Percentiles (for the tornado analysis) are those of the truncated marginals.

Correlated random sampling: a Latin hypercube (``scipy.stats.qmc.LatinHypercube``) in
the unit cube, re-ordered column by column with the Iman-Conover method so that its
rank correlation approaches a target matrix, then mapped through each marginal's
inverse CDF. The target is the campaign config's ``correlation`` (default: identity,
i.e. the five parameters are independent -- the paper states no correlation; the report
prints the target and the achieved matrix). Iman & Conover, "A distribution-free
approach to inducing rank correlation among input variables", Commun. Stat. B 11
(1982) 311-334.

Every sample is a buildable robot. The prestress F0 and the stiffness k fix the tendon
rest length L0 = L_ref - F0 / k; a rubber rope shorter than :data:`MIN_TENDON_REST_LENGTH`
(40 mm, i.e. stretched beyond ~3x to its 122.47 mm reference length, where natural
rubber stops being the linear spring the model assumes) is not a robot anyone builds.
So F0 is drawn *conditional on the sampled k*: its marginal truncated above at
k (L_ref - 40 mm), with the same uniform coordinate (the stratification of the Latin
hypercube survives). Nothing is clipped, but the realised prestress law is *not* the
nominal one: even at the design stiffness the bound (8.58 N) cuts 21 % of the N(6.50,
2.60) law, so over the campaign the prestress has mean 5.1 N and std 2.4 N (2000
samples), and its rank correlation with the stiffness is about +0.5 whatever the target
matrix says -- buildability couples them. The report prints the realised marginals and
the achieved correlation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from scipy import stats
from scipy.stats import qmc

from tensegrity_msgs_py.parameters import UNCERTAIN
from tensegrity_msgs_py.robot import robot_description
from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE, without_unsupported

PARAMETER_NAMES = tuple(UNCERTAIN)  # paper order
#: Shortest buildable tendon rest length [m] (see the module docstring).
MIN_TENDON_REST_LENGTH = 0.040
DISTRIBUTIONS = ("normal", "lognormal")


class SamplingError(ValueError):
    """A distribution or correlation matrix that cannot be sampled."""


@dataclass(frozen=True)
class Marginal:
    """Marginal of one parameter (SI): ``distribution`` with this mean and standard
    deviation (before truncation), truncated to [low, high]."""

    name: str
    mean: float
    std: float
    low: float
    high: float
    distribution: str = "normal"

    def __post_init__(self):
        if not (math.isfinite(self.mean) and math.isfinite(self.std) and self.std > 0):
            raise SamplingError(f"{self.name}: mean {self.mean!r} and std {self.std!r} must be "
                                "finite with std > 0")
        if not self.low < self.high:
            raise SamplingError(f"{self.name}: empty truncation interval [{self.low}, {self.high}]")
        if self.distribution not in DISTRIBUTIONS:
            raise SamplingError(f"{self.name}: distribution {self.distribution!r}; use one of "
                                f"{', '.join(DISTRIBUTIONS)}")
        if self.distribution == "lognormal" and self.mean <= 0:
            raise SamplingError(f"{self.name}: a lognormal needs a positive mean, got {self.mean!r}")
        lo, hi = self.base.cdf([self.low, self.high])
        if not hi - lo > 1e-12:
            raise SamplingError(f"{self.name}: mean {self.mean!r} and std {self.std!r} leave no "
                                f"probability inside the valid range [{self.low:g}, {self.high:g}]")

    @property
    def base(self):
        """The untruncated distribution (a frozen scipy.stats distribution)."""
        if self.distribution == "lognormal":
            s2 = math.log1p((self.std / self.mean) ** 2)
            return stats.lognorm(math.sqrt(s2), scale=self.mean * math.exp(-s2 / 2))
        return stats.norm(self.mean, self.std)

    def ppf(self, q, high: float | None = None):
        """Inverse CDF of the marginal truncated to [low, min(high, ``high``)]."""
        hi = self.high if high is None else min(self.high, high)
        b = self.base
        lo_p, hi_p = b.cdf(self.low), b.cdf(hi)
        x = b.ppf(lo_p + np.asarray(q) * (hi_p - lo_p))
        return np.clip(x, self.low, hi)

    def cdf(self, x):
        b = self.base
        lo_p, hi_p = b.cdf(self.low), b.cdf(self.high)
        return (b.cdf(x) - lo_p) / (hi_p - lo_p)


def default_marginals(std_factor: float = 0.4) -> dict[str, Marginal]:
    """Mean = design value, std = ``std_factor`` x design, normal, truncated to validity."""
    out = {}
    for name, p in UNCERTAIN.items():
        out[name] = Marginal(name, p.value, std_factor * abs(p.value), *p.bounds)
    return out


def max_prestress(stiffness: float) -> float:
    """Largest initial prestress a tendon of ``stiffness`` [N/m] can carry with a rest
    length of at least MIN_TENDON_REST_LENGTH [N]."""
    return stiffness * (robot_description().tendon_reference_length - MIN_TENDON_REST_LENGTH)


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
    clipped: bool = False  # always False for sampled sets (the prestress is conditional)


def samples_from_unit(u: np.ndarray, marginals: Mapping[str, Marginal]) -> list[Sample]:
    """Map points of the unit cube (N x 5, paper order) to parameter samples; the
    prestress is drawn conditional on the stiffness (see the module docstring)."""
    out = []
    for i, row in enumerate(np.asarray(u, dtype=float)):
        vals: dict[str, float] = {}
        for j, name in enumerate(PARAMETER_NAMES):
            high = max_prestress(vals["tendon_stiffness"]) if name == "initial_prestress" else None
            vals[name] = float(marginals[name].ppf(row[j], high))
        out.append(Sample(i, vals))
    return out


def correlated_unit(n: int, seed: int, correlation: np.ndarray | None = None) -> np.ndarray:
    """The ``n`` x 5 points of the unit cube behind :func:`correlated_samples`: a Latin
    hypercube re-ordered by Iman-Conover towards ``correlation`` (paper order)."""
    if n < 1:
        raise SamplingError(f"sample count must be >= 1, got {n}")
    d = len(PARAMETER_NAMES)
    corr = np.eye(d) if correlation is None else np.asarray(correlation, dtype=float)
    u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    return iman_conover(u, corr)


def random_unit(n: int, seed: int) -> np.ndarray:
    """The ``n`` x 5 independent uniforms behind :func:`random_samples`."""
    return np.random.default_rng(seed).random((n, len(PARAMETER_NAMES)))


def correlated_samples(n: int, seed: int, marginals: Mapping[str, Marginal] | None = None,
                       correlation: np.ndarray | None = None) -> list[Sample]:
    """``n`` samples of the five parameters: LHS + Iman-Conover + conditional marginals."""
    marginals = dict(marginals or default_marginals())
    return samples_from_unit(correlated_unit(n, seed, correlation), marginals)


def random_samples(n: int, seed: int, marginals: Mapping[str, Marginal] | None = None) -> list[Sample]:
    """``n`` plain Monte-Carlo samples (independent uniforms), same marginals."""
    marginals = dict(marginals or default_marginals())
    return samples_from_unit(random_unit(n, seed), marginals)


#: The six actuators' own factors (``actuation`` per_actuator), in A1..A6 order: the
#: twin's fields of the same names (tensegrity_sim.config.ACTUATOR_FACTOR_FIELDS).
ACTUATOR_FACTOR_NAMES = tuple(f"actuation_factor_a{i}" for i in range(1, 7))
#: Offset of the per-actuator draws' own seed from the campaign seed (a stream of its
#: own: the five parameters' points are the same whether or not it is drawn).
ACTUATOR_SEED_OFFSET = 0x5EED_A6


def per_actuator_factors(u_factor: np.ndarray, seed: int, marginal: Marginal,
                         correlation: float, sampler: str = "lhs-iman-conover") -> np.ndarray:
    """Each sample's six actuator factors (N x 6, A1..A6), every one with ``marginal``
    (the actuation factor's), their normal scores correlated by ``correlation``.

    A one-factor Gaussian copula: the sample's own unit coordinate of the actuation
    factor ``u_factor`` (its Latin-hypercube stratum) gives the common score
    z_c = Phi^-1(u); actuator i has z_i = sqrt(rho) z_c + sqrt(1 - rho) e_i with e_i
    standard normal scores of a second, independent Latin hypercube (6 columns, seeded
    from ``seed`` + ACTUATOR_SEED_OFFSET; plain uniforms for the ``random`` sampler),
    and f_i = marginal^-1(Phi(z_i)). So every f_i has exactly the marginal of the shared
    factor, corr(z_i, z_j) = rho (rank correlation (6/pi) asin(rho/2)), and rho = 1 gives
    every actuator the shared factor itself, bit for bit (u is used as it is).
    """
    rho = float(correlation)
    if not (math.isfinite(rho) and 0.0 <= rho <= 1.0):
        raise SamplingError(f"actuation correlation must be in [0, 1], got {correlation!r}")
    u = np.asarray(u_factor, dtype=float).reshape(-1)
    n = len(u)
    if rho == 1.0:
        return np.repeat(marginal.ppf(u)[:, None], 6, axis=1)
    s2 = (seed + ACTUATOR_SEED_OFFSET) % 2**32
    if sampler == "random":
        v = np.random.default_rng(s2).random((n, 6))
    else:
        v = qmc.LatinHypercube(d=6, seed=s2).random(n)
    z = math.sqrt(rho) * stats.norm.ppf(u)[:, None] + math.sqrt(1.0 - rho) * stats.norm.ppf(v)
    return np.asarray(marginal.ppf(stats.norm.cdf(z)), dtype=float)


def buildable(values: Mapping[str, float]) -> tuple[dict[str, float], bool]:
    """For the one-at-a-time sensitivity runs: the prestress limited to what the stiffness
    can carry with a buildable rest length; returns (values, limited)."""
    lim = max_prestress(values["tendon_stiffness"])
    if values["initial_prestress"] > lim:
        return {**values, "initial_prestress": lim}, True
    return dict(values), False


def percentile_values(marginals: Mapping[str, Marginal] | None = None,
                      percentiles: Sequence[float] = (10, 50, 90)) -> dict[str, dict[float, float]]:
    """Each parameter at the given percentiles of its marginal."""
    marginals = dict(marginals or default_marginals())
    return {name: {p: float(m.ppf(p / 100.0)) for p in percentiles} for name, m in marginals.items()}


def rank_correlation(samples: Sequence[Sample]) -> np.ndarray:
    x = np.array([[s.values[n] for n in PARAMETER_NAMES] for s in samples])
    return stats.spearmanr(x).statistic


# ---- model-form factors ----------------------------------------------------------------------
#: How a model-form factor is drawn: uniform or log-uniform on [low, high], or one of
#: ``levels`` with equal probability.
MODEL_FORM_DISTRIBUTIONS = ("uniform", "loguniform", "levels")
#: Offset of the model-form draws' own seed from the campaign seed (a stream of its own:
#: the five parameters' points are the same whether or not a factor is drawn).
MODEL_FORM_SEED_OFFSET = 0x5EED_F0


@dataclass(frozen=True)
class ModelForm:
    """The marginal of one model-form factor: a modelling choice of the twin drawn per
    sample like a parameter (docs/parameters.md "Model-form factors").

    Attributes:
        name: the factor's name (a key of :data:`MODEL_FORM_FACTORS`).
        fields: the twin's SimConfig fields the draw sets (``rolling_friction`` sets the
            spinning resistance too: one contact patch's lever arm).
        distribution: one of MODEL_FORM_DISTRIBUTIONS; low, high: its range (SI);
        levels: the values of ``levels``; unit: SI unit of a numeric factor."""

    name: str
    fields: tuple[str, ...]
    distribution: str
    low: float = math.nan
    high: float = math.nan
    levels: tuple[Any, ...] = ()
    unit: str = ""

    def __post_init__(self):
        if self.distribution not in MODEL_FORM_DISTRIBUTIONS:
            raise SamplingError(f"{self.name}: distribution {self.distribution!r}; use one of "
                                f"{', '.join(MODEL_FORM_DISTRIBUTIONS)}")
        if self.distribution == "levels":
            if not self.levels or len(set(self.levels)) != len(self.levels):
                raise SamplingError(f"{self.name}: levels must be a non-empty list of distinct "
                                    f"values, got {list(self.levels)!r}")
            return
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise SamplingError(f"{self.name}: needs finite low < high, got [{self.low!r}, "
                                f"{self.high!r}]")
        if self.distribution == "loguniform" and self.low <= 0:
            raise SamplingError(f"{self.name}: a log-uniform needs low > 0, got {self.low!r}")

    def ppf(self, u: float) -> Any:
        """The factor's value at the unit coordinate ``u`` (its inverse CDF)."""
        u = float(u)
        if self.distribution == "levels":
            return self.levels[min(len(self.levels) - 1, int(u * len(self.levels)))]
        if self.distribution == "loguniform":
            return float(math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low))))
        return float(self.low + u * (self.high - self.low))

    def extremes(self) -> tuple[Any, Any]:
        """(low, high) of a numeric factor; the first and last level of a levels factor."""
        if self.distribution == "levels":
            return self.levels[0], self.levels[-1]
        return self.low, self.high

    def text(self) -> str:
        if self.distribution == "levels":
            return f"{self.name} levels({', '.join(map(str, self.levels))})"
        return f"{self.name} {self.distribution}({self.low:.6g}, {self.high:.6g} {self.unit})"


#: The model-form factors and their default marginals (the reasons in docs/parameters.md
#: "Model-form factors"), in the order their draws are columns of the model-form design.
MODEL_FORM_FACTORS: dict[str, ModelForm] = {f.name: f for f in (
    ModelForm("friction", ("friction",), "uniform", 0.5, 1.0, unit="1"),
    ModelForm("rolling_friction", ("rolling_friction", "spinning_friction"), "loguniform",
              0.2e-3, 3e-3, unit="m"),
    ModelForm("contact_stiffness", ("contact_stiffness",), "loguniform", 1e3, 4e5, unit="N/m"),
    ModelForm("mass_model", ("mass_model",), "levels", levels=("lumped", "distributed")),
)}

#: The physics engine as a model-form factor of the sensitivity analysis
#: (``tensegrity-eval model-form``): its field is the trial's ``physics``, which picks the
#: worker's twin. A campaign runs on one engine (its ``physics``; a study compares two
#: with ``--physics both``), so a campaign does not draw it.
ENGINE_FACTOR = ModelForm("engine", ("physics",), "levels", levels=COMPARED_ENGINES)
#: The factors the model-form analysis varies: the campaign's and the engine.
ANALYSIS_FACTORS: dict[str, ModelForm] = {**MODEL_FORM_FACTORS, ENGINE_FACTOR.name: ENGINE_FACTOR}
def for_engine(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` as the engine they name (``physics``, default the registry's) takes them:
    the fields of the model-form factors it does not implement dropped (MuJoCo's contact
    is soft by its own solref: ``contact_stiffness`` applies on PyBullet's trials only)."""
    fields_of = {name: f.fields for name, f in MODEL_FORM_FACTORS.items()}
    return without_unsupported(values.get("physics", DEFAULT_ENGINE), values, fields_of)


def model_form_unit(n: int, seed: int, d: int, sampler: str = "lhs-iman-conover") -> np.ndarray:
    """The ``n`` x ``d`` unit coordinates of ``d`` model-form factors: a Latin hypercube
    (plain uniforms for the ``random`` sampler) seeded from ``seed`` + MODEL_FORM_SEED_OFFSET."""
    s = (seed + MODEL_FORM_SEED_OFFSET) % 2**32
    if sampler == "random":
        return np.random.default_rng(s).random((n, d))
    return qmc.LatinHypercube(d=d, seed=s).random(n)


def model_form_draws(n: int, seed: int, factors: Mapping[str, ModelForm],
                     sampler: str = "lhs-iman-conover") -> list[dict[str, Any]]:
    """Each sample's model-form draws as the twin's SimConfig values: ``factors`` in
    MODEL_FORM_FACTORS order, independent of the five parameters and of each other
    (one column each of :func:`model_form_unit`); empty dicts when none is drawn."""
    names = [k for k in MODEL_FORM_FACTORS if k in factors]
    if not names:
        return [{} for _ in range(n)]
    u = model_form_unit(n, seed, len(names), sampler)
    out = []
    for row in u:
        vals: dict[str, Any] = {}
        for j, name in enumerate(names):
            v = factors[name].ppf(row[j])
            vals.update({f: v for f in factors[name].fields})
        out.append(vals)
    return out
