"""The posterior of a robot's hyperparameters from its trials (docs/calibration.md).

Each gait's bank trials are summarised by a :class:`~.surrogate.Surrogate`, P(class | x).
For a theta, P(class | gait, theta) is that surrogate averaged over the trial-level
values the robot draws -- ``samples`` common random draws of (actuation factor, slope),
each through theta's truncated normals, the same draws for every theta -- with half a
pseudo-count per class at the gait's bank size (a class the bank never saw keeps a
probability). An experiment's log-likelihood sums its trials' log class probabilities.
theta is drawn from the prior and weighted by that likelihood (importance sampling from
the prior); the calibrated robustness of a gait is its surrogate success probability
averaged the same way, over the trials that stand on the start face (a campaign's
counted ones), on the posterior's robots.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy import special, stats
from scipy.stats import qmc

from tensegrity_msgs_py.interfaces import TrialOutcome

from tensegrity_eval.calibration.bank import Bank
from tensegrity_eval.calibration.model import (FIXED, HYPERPARAMETERS, INFEASIBLE, TRIAL_LEVEL,
                                              CalibrationError, Prior)
from tensegrity_eval.calibration.surrogate import STOOD, GaitSurrogate, Surrogate
from tensegrity_eval.campaigns.sampling import Marginal


@dataclass(frozen=True)
class CalibrationSettings:
    """How the posterior is computed.

    Attributes:
        draws: prior draws of theta (importance sampling).
        samples: common draws of the trial-level values per theta (scrambled Sobol'
            points; a power of 2).
        pseudo: pseudo-count per outcome class, at the gait's bank size (0.5: the
            add-one-half rule).
        interval: the credible interval's probability.
        chunk: thetas per block.
        seed: of the prior draws and the common random draws.
        replicates: bootstrap replicates of the surrogates the calibrated robustness
            is averaged over (the surrogates' own error in its interval; 0: none).
    """

    draws: int = 20000
    samples: int = 256
    pseudo: float = 0.5
    interval: float = 0.90
    chunk: int = 2000
    seed: int = 0
    replicates: int = 8


@dataclass(frozen=True)
class Experiment:
    """A robot's observed trials: the gait of each and its outcome class."""

    gait_ids: np.ndarray
    classes: np.ndarray

    def __post_init__(self) -> None:
        if len(self.gait_ids) != len(self.classes) or len(self.gait_ids) == 0:
            raise CalibrationError("an experiment needs at least one trial, each with a gait "
                                   "and an outcome class")

    def counts(self) -> dict[int, dict[str, int]]:
        out: dict[int, dict[str, int]] = {}
        for g, c in zip(self.gait_ids, self.classes, strict=True):
            row = out.setdefault(int(g), {})
            row[str(c)] = row.get(str(c), 0) + 1
        return out


def truncnorm_ppf(u: np.ndarray, mu: np.ndarray, sd: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The inverse CDF at ``u`` of N(mu, sd) truncated to [lo, hi], for mu inside
    [lo, hi] (broadcast). scipy's ``truncnorm.ppf`` to ~1e-12, ten times faster: each
    half of the interval is inverted from its own tail, so neither loses precision."""
    a, b = (lo - mu) / sd, (hi - mu) / sd
    pa, pb = special.ndtr(a), special.ndtr(b)
    q = pa + u * (pb - pa)
    upper = q > 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(upper, -special.ndtri(special.ndtr(-b) + (1.0 - u) * (pb - pa)),
                     special.ndtri(q))
    return np.clip(mu + sd * z, lo, hi)


def trial_level_draws(theta: np.ndarray, u: np.ndarray, marginals: Mapping[str, Marginal]) -> np.ndarray:
    """The actuation factor and slope (M, S, 2) of S trials of each robot ``theta``
    (M, 7): the uniforms ``u`` (S, 2) through each theta's N(mean, sd) truncated to the
    marginal's interval."""
    out = np.empty((len(theta), len(u), len(TRIAL_LEVEL)))
    for col, (p, (mu_name, sd_name)) in enumerate(TRIAL_LEVEL.items()):
        mu = theta[:, HYPERPARAMETERS.index(mu_name)][:, None]
        sd = np.maximum(theta[:, HYPERPARAMETERS.index(sd_name)], 1e-9)[:, None]
        out[:, :, col] = truncnorm_ppf(u[None, :, col], mu, sd, marginals[p].low, marginals[p].high)
    return out


@dataclass
class Model:
    """The surrogates of a bank's gaits (fitted on first use) and the common random
    draws of the trial-level values."""

    bank: Bank
    prior: Prior
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)
    surrogates: dict[int, GaitSurrogate] = field(default_factory=dict)
    #: start face -> P(stands | x) (None: the bank never saw a robot fall off it)
    standing: dict[str, Surrogate | None] = field(default_factory=dict)
    #: the model whose surrogates' coordinates and penalties this one's reuse (a
    #: bootstrap replicate's; None: each surrogate chooses its own)
    template: Model | None = None
    _replicates: list[Model] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        # scrambled Sobol' points: the expectation over the trial-level values with a
        # small error at a few hundred points, the same points for every theta
        self.u = qmc.Sobol(2, seed=self.settings.seed + 1).random(self.settings.samples)

    def standing_surrogate(self, face: str) -> Surrogate | None:
        """P(the robot stands on ``face`` | x), from every bank trial that starts there."""
        if face not in self.standing:
            x, classes = self.bank.from_face(face)
            fell = classes == INFEASIBLE
            like = self.template.standing_surrogate(face) if self.template else None
            self.standing[face] = None if not fell.any() else Surrogate.fit(
                x, np.where(fell, INFEASIBLE, STOOD).astype(object), seed=self.settings.seed,
                **_choices_of(like))
        return self.standing[face]

    def surrogate(self, gait_id: int) -> GaitSurrogate:
        if gait_id not in self.surrogates:
            x, classes = self.bank.of_gait(gait_id)[:2]
            stood = classes != INFEASIBLE
            if stood.sum() < 20 and self.template is not None:
                # a resample that drew too few of the trials that stood: the full fit's
                self.surrogates[gait_id] = self.template.surrogate(gait_id)
                return self.surrogates[gait_id]
            if stood.sum() < 20:
                raise CalibrationError(f"gait {gait_id}: {int(stood.sum())} of its "
                                       f"{len(classes)} bank trials stood on its start face; "
                                       "its classes need at least 20")
            like = self.template.surrogate(gait_id).classes if self.template else None
            self.surrogates[gait_id] = GaitSurrogate(
                self.standing_surrogate(self.bank.start_face(gait_id)),
                Surrogate.fit(x[stood], classes[stood], seed=self.settings.seed,
                              **_choices_of(like)))
        return self.surrogates[gait_id]

    def replicates(self) -> list["Model"]:
        """``settings.replicates`` bootstrap replicates (made once): each a model on a
        resample of the bank -- every gait's trials drawn with replacement, as many as it
        has -- whose surrogates keep this model's coordinates and penalties. Their spread
        at a theta is the surrogates' own error there: wide where few bank trials lie
        near it (docs/calibration.md, "The surrogates' error")."""
        if self.template is not None:
            raise CalibrationError("a bootstrap replicate has no replicates of its own")
        while len(self._replicates) < self.settings.replicates:
            rng = np.random.default_rng([self.settings.seed, 7, len(self._replicates)])
            rows = np.concatenate([rng.choice(np.flatnonzero(self.bank.gait_ids == g),
                                              size=int(np.sum(self.bank.gait_ids == g)))
                                   for g in self.bank.gaits()])
            b = self.bank
            self._replicates.append(Model(
                Bank(b.gait_ids[rows], b.x[rows], b.classes[rows], b.log_q[rows], b.start_faces),
                self.prior, self.settings, template=self))
        return self._replicates[:self.settings.replicates]

    def replicated_rates(self, theta: np.ndarray, gait_ids: Sequence[int]
                         ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rates_of` with the surrogates' error: robot i by replicate i mod R (its
        draws dealt out among the replicates), or by this model where there are none."""
        reps = self.replicates() if self.settings.replicates else [self]
        success = np.empty((len(theta), len(gait_ids)))
        stands = np.empty_like(success)
        for r, m in enumerate(reps):
            rows = np.arange(r, len(theta), len(reps))
            if len(rows):
                success[rows], stands[rows] = m.rates_of(theta[rows], gait_ids)
        return success, stands

    def mean_probabilities(self, theta: np.ndarray, gait_ids: Sequence[int]) -> dict[int, np.ndarray]:
        """Each gait's surrogate class probabilities (M, its surrogate's labels) averaged
        over the trial draws of each robot ``theta`` (M, 7); the draws are made once per
        block for all the gaits."""
        surs = {int(g): self.surrogate(int(g)) for g in gait_ids}
        parts: dict[int, list[np.ndarray]] = {g: [] for g in surs}
        for lo in range(0, len(theta), self.settings.chunk):
            block = theta[lo:lo + self.settings.chunk]
            inner = trial_level_draws(block, self.u, self.prior.marginals)
            for g, sur in surs.items():
                parts[g].append(sur.probabilities_split(block[:, :len(FIXED)], inner).mean(axis=1))
        return {g: np.vstack(p) if p else np.zeros((0, len(surs[g].labels)))
                for g, p in parts.items()}

    def smoothed(self, gait_id: int, p: np.ndarray, labels: Sequence[str]) -> np.ndarray:
        """``p`` (M, the surrogate's labels) on ``labels``, with the pseudo-counts."""
        sur = self.surrogate(gait_id)
        n = int(np.sum(self.bank.gait_ids == gait_id))
        full = np.column_stack([p[:, sur.labels.index(label)] if label in sur.labels
                                else np.zeros(len(p)) for label in labels])
        return (full * n + self.settings.pseudo) / (n + self.settings.pseudo * len(labels))

    def class_probabilities(self, theta: np.ndarray, gait_id: int, labels: Sequence[str]) -> np.ndarray:
        """P(class | gait, theta) (M, len(labels))."""
        return self.smoothed(gait_id, self.mean_probabilities(theta, [gait_id])[gait_id], labels)

    def log_likelihood(self, theta: np.ndarray, experiment: Experiment) -> np.ndarray:
        """log P(experiment | theta) (M,)."""
        total = np.zeros(len(theta))
        counts_of = experiment.counts()
        mean = self.mean_probabilities(theta, list(counts_of))
        for g, counts in counts_of.items():
            labels = sorted(set(counts) | set(self.surrogate(g).labels))
            n = np.array([counts.get(label, 0) for label in labels], dtype=float)
            total += np.log(self.smoothed(g, mean[g], labels)) @ n
        return total

    def robustness_of(self, theta: np.ndarray, gait_ids: Sequence[int]) -> np.ndarray:
        """The success rates (M, len(gait_ids)) of each robot ``theta`` (no simulation),
        among its trials that stand on the gait's start face (:meth:`rates_of`)."""
        return self.rates_of(theta, gait_ids)[0]

    def rates_of(self, theta: np.ndarray, gait_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """(success rate, share of trials that stand on the start face), each
        (M, len(gait_ids)), of each robot ``theta`` (M, 7). The success rate is that of a
        campaign -- among the counted trials, those that stood: E[P(success | x)] /
        E[1 - P(infeasible | x)] over the robot's trial draws (a gait whose bank never
        saw a class has it at 0)."""
        n, cols = len(theta), [int(g) for g in gait_ids]
        success, stands = np.zeros((n, len(cols))), np.ones((n, len(cols)))
        index = {}
        for i, g in enumerate(cols):
            labels = self.surrogate(g).labels
            k_s = labels.index(TrialOutcome.SUCCESS) if TrialOutcome.SUCCESS in labels else None
            k_i = labels.index(INFEASIBLE) if INFEASIBLE in labels else None
            if k_s is not None or k_i is not None:
                index[i] = (g, k_s, k_i)
        for lo in range(0, n, self.settings.chunk) if index else ():
            block = theta[lo:lo + self.settings.chunk]
            inner = trial_level_draws(block, self.u, self.prior.marginals)
            for i, (g, k_s, k_i) in index.items():
                p = self.surrogate(g).probabilities_split(block[:, :len(FIXED)], inner)
                if k_s is not None:
                    success[lo:lo + len(block), i] = p[..., k_s].mean(axis=1)
                if k_i is not None:  # the classes that stood, summed (not 1 - P(infeasible):
                    # a robot that almost never stands would lose its share to rounding)
                    stood = np.delete(p, k_i, axis=-1).sum(axis=-1)
                    stands[lo:lo + len(block), i] = stood.mean(axis=1)
        # P(success | x) <= 1 - P(infeasible | x) for every x: the ratio is a rate
        return success / np.maximum(stands, 1e-300), stands


def _choices_of(like: Surrogate | None) -> dict:
    """Surrogate.fit's keywords that fix its coordinates and penalty to ``like``'s."""
    return {} if like is None else {"coordinate_sets": (like.log_columns,),
                                    "penalties": (like.penalty,), "score": False}


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    """Quantiles ``qs`` of ``values`` under ``weights`` (interpolated, midpoint rule)."""
    order = np.argsort(values)
    v, w = values[order], weights[order]
    cum = (np.cumsum(w) - 0.5 * w) / w.sum()
    return np.interp(qs, cum, v)


@dataclass(frozen=True)
class Posterior:
    """An importance sample of the posterior: theta's draws (M, 7) and their weights
    (M,), with its effective size, and the draws from the prior (the prior's summary)."""

    thetas: np.ndarray
    weights: np.ndarray
    ess: float
    settings: CalibrationSettings
    prior_thetas: np.ndarray

    def summary(self) -> list[dict]:
        """Per hyperparameter: the posterior median and credible interval, the prior's,
        and the contraction 1 - posterior variance / prior variance."""
        a = (1.0 - self.settings.interval) / 2
        rows = []
        for j, name in enumerate(HYPERPARAMETERS):
            v, v0 = self.thetas[:, j], self.prior_thetas[:, j]
            post = weighted_quantiles(v, self.weights, (a, 0.5, 1 - a))
            prior = np.quantile(v0, (a, 0.5, 1 - a))
            mean = float(self.weights @ v)
            rows.append({"name": name, "median": float(post[1]), "low": float(post[0]),
                         "high": float(post[2]), "prior_median": float(prior[1]),
                         "prior_low": float(prior[0]), "prior_high": float(prior[2]),
                         "contraction": 1.0 - float(self.weights @ (v - mean) ** 2)
                         / float(np.var(v0))})
        return rows

    def resample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` thetas (n, 7) resampled by their weights (systematic resampling)."""
        cum = np.cumsum(self.weights)
        cum[-1] = 1.0
        return self.thetas[np.searchsorted(cum, (rng.random() + np.arange(n)) / n)]


def calibrate(model: Model, experiment: Experiment) -> Posterior:
    """The posterior of theta given ``experiment``, by importance sampling in two stages:
    half the draws from the prior, weighted by their likelihood; then half from a
    defensive mixture -- 90 % a normal at the first stage's weighted mean with twice its
    weighted spread, 10 % the prior -- weighted by likelihood x prior / mixture, so a
    posterior much narrower than the prior (many trials) still gets draws. The sample
    holds both stages, each draw weighted as its stage's estimate of the posterior
    (pooled by their effective sizes). A gait of the experiment the bank does not have
    is a CalibrationError."""
    missing = sorted(set(experiment.counts()) - set(model.bank.gaits()))
    if missing:
        raise CalibrationError(f"the bank has no trial of gait(s) {missing}: run it on them")
    rng = np.random.default_rng(model.settings.seed)
    half = max(1, model.settings.draws // 2)
    first = model.prior.sample(half, rng)
    w1 = _normalise(model.log_likelihood(first, experiment))
    mean = w1 @ first
    cov = np.cov(first.T, aweights=w1 + 1e-300) * 4.0 + np.diag((1e-6 * np.abs(mean) + 1e-12) ** 2)
    pick = rng.random(half) < 0.9
    second = np.where(pick[:, None], rng.multivariate_normal(mean, cov, size=half),
                      model.prior.sample(half, rng))
    log_prior = model.prior.log_density(second)
    inside = np.isfinite(log_prior)
    log_mix = np.logaddexp(np.log(0.9) + stats.multivariate_normal(mean, cov, allow_singular=True)
                           .logpdf(second), np.log(0.1) + log_prior)
    ll2 = np.full(half, -np.inf)
    if inside.any():
        ll2[inside] = model.log_likelihood(second[inside], experiment) + log_prior[inside] \
            - log_mix[inside]
    w2 = _normalise(ll2)
    e1, e2 = 1.0 / (w1 @ w1), 1.0 / (w2 @ w2)
    w = np.concatenate([w1 * e1, w2 * e2]) / (e1 + e2)
    return Posterior(np.vstack([first, second]), w, float(1.0 / (w @ w)), model.settings, first)


def _normalise(log_w: np.ndarray) -> np.ndarray:
    w = np.exp(log_w - np.max(log_w))
    return w / w.sum()


def calibrated_robustness(model: Model, posterior: Posterior, gaits: Sequence[int] | None = None,
                          n: int = 1000, seed: int = 1, replicated: bool = True) -> list[dict]:
    """Per gait: its robustness on the posterior's robots (median, credible interval and
    mean over ``n`` resampled robots) beside the prior's (the same over ``n`` prior draws),
    and the share of trials that stand on its start face (``stands``: mean and interval;
    ``prior_stands``). Each robot's rates come from one of the model's bootstrap
    replicates in turn (:meth:`Model.replicated_rates`), so the intervals carry the
    surrogates' error beside the robot's uncertainty; ``replicated=False``: the model's
    own surrogates only (a world whose truth is those surrogates, as the SBC's)."""
    rng = np.random.default_rng(seed)
    post = posterior.resample(n, rng)
    prior = posterior.prior_thetas[:n]
    a = (1.0 - posterior.settings.interval) / 2
    rows = []
    gaits = list(gaits or model.bank.gaits())
    rates = model.replicated_rates if replicated else model.rates_of
    (rob_post, st_post), (rob_prior, st_prior) = rates(post, gaits), rates(prior, gaits)
    for i, g in enumerate(gaits):
        rp, r0 = rob_post[:, i], rob_prior[:, i]
        qp, q0 = np.quantile(rp, (a, 0.5, 1 - a)), np.quantile(r0, (a, 0.5, 1 - a))
        qs = np.quantile(st_post[:, i], (a, 1 - a))
        rows.append({"gait_id": int(g), "median": float(qp[1]), "low": float(qp[0]),
                     "high": float(qp[2]), "mean": float(rp.mean()),
                     "prior_median": float(q0[1]), "prior_low": float(q0[0]),
                     "prior_high": float(q0[2]), "prior_mean": float(r0.mean()),
                     "stands": float(st_post[:, i].mean()), "stands_low": float(qs[0]),
                     "stands_high": float(qs[1]), "prior_stands": float(st_prior[:, i].mean())})
    return rows


def suggest(model: Model, posterior: Posterior, repeats: int = 10, simulations: int = 40,
            candidates: Sequence[int] | None = None, robots: int = 1000,
            seed: int = 2) -> list[dict]:
    """Which gait to run ``repeats`` more times to shrink the uncertainty of the calibrated
    robustness most (an expected-variance criterion): for each candidate gait, outcomes
    of ``repeats`` trials are simulated from the posterior predictive ``simulations``
    times, the posterior is updated with each (its ``robots`` resampled draws
    reweighted), and the variances of every gait's robustness are summed and averaged.
    Rows sorted best first: gait, the expected summed variance after, and now."""
    rng = np.random.default_rng(seed)
    thetas = posterior.resample(robots, rng)
    gaits = model.bank.gaits()
    rob = model.robustness_of(thetas, gaits)  # (R, G)
    now = float(np.var(rob, axis=0).sum())
    rows = []
    for g in (candidates or gaits):
        labels = list(model.surrogate(g).labels)
        p = model.class_probabilities(thetas, g, labels)  # (R, L)
        after = []
        for _ in range(simulations):
            truth = rng.integers(len(thetas))  # a robot the posterior believes in
            counts = rng.multinomial(repeats, p[truth] / p[truth].sum())
            lw = np.log(p) @ counts
            w = np.exp(lw - lw.max())
            w /= w.sum()
            mean = w @ rob
            after.append(float((w @ (rob - mean) ** 2).sum()))
        rows.append({"gait_id": int(g), "repeats": repeats,
                     "expected_variance_after": float(np.mean(after)), "variance_now": now})
    return sorted(rows, key=lambda r: r["expected_variance_after"])
