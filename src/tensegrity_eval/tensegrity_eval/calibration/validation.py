"""Simulation-based calibration of the calibration (docs/calibration.md, Validation):
robots drawn from the prior, an experiment of each simulated from the model's own
likelihood (the bank's surrogates, so the check needs no new twin trial), each robot
calibrated, and the hidden truth placed in its posterior.

If the inference is right -- the importance sample, its two stages, the quadrature of
the trial-level values, the prior's density -- the posterior CDF at the truth (its
probability integral transform, PIT; the continuous form of SBC's rank) is uniform on
[0, 1] for every hyperparameter, and a 90 % interval holds the truth 90 % of the time.
A rank histogram that piles up at the ends is an overconfident posterior; one that
humps in the middle an underconfident one; a slope a biased one. The check says nothing
about how well the surrogates reproduce the twin: that is the sim-to-sim check's, with
fresh twin trials.

Each robot also predicts the gaits its experiment did not run. In this world their true
robustness is the surrogates' success probability averaged over the robot's trial-level
values (what :meth:`Model.robustness` computes for the true theta).
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from tensegrity_eval.calibration.inference import (Experiment, Model, Posterior, calibrate,
                                                   calibrated_robustness)
from tensegrity_eval.calibration.model import CalibrationError, Prior, trial_values


@dataclass(frozen=True)
class SbcSettings:
    """What a check runs.

    Attributes:
        robots: synthetic robots drawn from the truth prior.
        repeats: trials of each experiment gait per robot.
        gaits: the experiment's gaits (empty: :func:`informative_gaits`).
        design_size: how many gaits :func:`informative_gaits` picks.
        bins: bins of the rank histograms (chi-square against uniform).
        predictive: resampled posterior robots per predicted gait.
        seed: of the robots and their trials.
    """

    robots: int = 200
    repeats: int = 10
    gaits: tuple[int, ...] = ()
    design_size: int = 3
    bins: int = 10
    predictive: int = 300
    seed: int = 0

    def __post_init__(self) -> None:
        if self.robots < 1 or self.repeats < 1 or self.bins < 2 or self.design_size < 1:
            raise CalibrationError("a check needs >= 1 robot, >= 1 repeat, >= 1 gait and "
                                   ">= 2 bins")


@dataclass(frozen=True)
class RobotCheck:
    """One synthetic robot: its truth (7,) [SI], the posterior CDF at it (7,), whether each
    90 % interval held it (7,), each hyperparameter's contraction (7,), the posterior's
    effective size, and per gait it did not run (true robustness, calibrated mean,
    interval low, high, the prior's mean)."""

    truth: np.ndarray
    pit: np.ndarray
    covered: np.ndarray
    contraction: np.ndarray
    ess: float
    predictions: dict[int, tuple[float, float, float, float, float]]


def simulate_experiment(model: Model, theta: np.ndarray, gaits: Sequence[int], repeats: int,
                        rng: np.random.Generator) -> Experiment:
    """``repeats`` trials of each gait by the robot ``theta`` (7,), their classes drawn from
    the likelihood the calibration uses (each trial's actuation factor and slope drawn from
    the robot, then a class from the smoothed surrogate at those parameters)."""
    ids: list[int] = []
    classes: list[str] = []
    for g in gaits:
        sur = model.surrogate(g)
        labels = list(sur.labels)
        p = model.smoothed(g, sur.probabilities(trial_values(theta, repeats, model.prior.marginals,
                                                             rng)), labels)
        for row in p:
            classes.append(labels[int(rng.choice(len(labels), p=row / row.sum()))])
            ids.append(int(g))
    return Experiment(np.array(ids), np.array(classes, dtype=object))


def informative_gaits(model: Model, k: int, robots: int = 2000, seed: int = 0) -> tuple[int, ...]:
    """The ``k`` bank gaits whose success varies most across the prior's robots (the
    variance of their robustness: a gait that rolls, or fails, on every robot tells
    nothing about which robot this is)."""
    thetas = model.prior.sample(robots, np.random.default_rng(seed))
    gaits = model.bank.gaits()
    spread = dict(zip(gaits, np.var(model.robustness_of(thetas, gaits), axis=0), strict=True))
    return tuple(sorted(sorted(spread, key=lambda g: -spread[g])[:k]))


def posterior_cdf(posterior: Posterior, truth: np.ndarray) -> np.ndarray:
    """The posterior's CDF at ``truth`` (7,), per hyperparameter: the weight below it plus
    half the weight on it."""
    below = posterior.thetas < truth[None, :]
    tie = posterior.thetas == truth[None, :]
    return posterior.weights @ below + 0.5 * (posterior.weights @ tie)


def check_robot(model: Model, truth: np.ndarray, gaits: Sequence[int], repeats: int,
                seed: Sequence[int], predictive: int = 300) -> RobotCheck:
    """Simulate (the stream ``seed``), calibrate and place the truth (see the module)."""
    rng = np.random.default_rng(list(seed))
    post = calibrate(model, simulate_experiment(model, truth, gaits, repeats, rng))
    rows = post.summary()
    covered = np.array([r["low"] <= truth[j] <= r["high"] for j, r in enumerate(rows)])
    contraction = np.array([r["contraction"] for r in rows])
    unseen = [g for g in model.bank.gaits() if g not in set(gaits)]
    # the check's world: the model's own surrogates are the truth, so its predictions
    # carry no surrogate error (no bootstrap replicates)
    true = dict(zip(unseen, model.robustness_of(truth[None, :], unseen)[0], strict=True))
    preds = {r["gait_id"]: (float(true[r["gait_id"]]), r["mean"], r["low"], r["high"], r["prior_mean"])
             for r in calibrated_robustness(model, post, unseen, n=predictive,
                                            seed=int(rng.integers(2**31)), replicated=False)}
    return RobotCheck(truth, posterior_cdf(post, truth), covered, contraction, post.ess, preds)


@dataclass(frozen=True)
class SbcResult:
    """Every robot's check, and their summary per hyperparameter."""

    settings: SbcSettings
    gaits: tuple[int, ...]
    robots: list[RobotCheck]

    def pits(self) -> np.ndarray:
        return np.array([r.pit for r in self.robots])

    def histograms(self) -> np.ndarray:
        """Rank-histogram counts (7, bins)."""
        b = self.settings.bins
        idx = np.minimum((self.pits() * b).astype(int), b - 1)
        return np.array([np.bincount(idx[:, j], minlength=b) for j in range(idx.shape[1])])

    def chi_square_p(self) -> np.ndarray:
        """p of each histogram against the uniform (7,)."""
        return np.array([stats.chisquare(h).pvalue for h in self.histograms()])

    def coverage(self) -> np.ndarray:
        """Each hyperparameter's interval coverage of the truth (7,)."""
        return np.mean([r.covered for r in self.robots], axis=0)

    def contraction(self) -> np.ndarray:
        """Each hyperparameter's mean contraction over the robots (7,): near 0, what an
        experiment of these gaits cannot determine."""
        return np.mean([r.contraction for r in self.robots], axis=0)

    def prediction_errors(self) -> tuple[float, float, float]:
        """(calibrated mean absolute error, the prior's, the intervals' coverage) over every
        robot's unseen gaits."""
        rows = [p for r in self.robots for p in r.predictions.values()]
        if not rows:
            return float("nan"), float("nan"), float("nan")
        t = np.array(rows)
        return (float(np.mean(np.abs(t[:, 1] - t[:, 0]))), float(np.mean(np.abs(t[:, 4] - t[:, 0]))),
                float(np.mean((t[:, 2] <= t[:, 0]) & (t[:, 0] <= t[:, 3]))))


def run_sbc(model: Model, settings: SbcSettings, truth_prior: Prior | None = None,
            progress: Callable[[int, int], None] | None = None, workers: int = 1) -> SbcResult:
    """The check of the module docstring on ``settings.robots`` robots drawn from
    ``truth_prior`` (default: the model's own prior; another one is how a test shows that
    the check fails a wrong prior). Robot i's trials come from its own stream (the seed
    and i), so ``workers`` (forked processes sharing the fitted surrogates) do not change
    a number."""
    gaits = settings.gaits or informative_gaits(model, settings.design_size, seed=settings.seed)
    missing = sorted(set(gaits) - set(model.bank.gaits()))
    if missing:
        raise CalibrationError(f"the bank has no trial of gait(s) {missing}")
    for g in model.bank.gaits():
        model.surrogate(g)  # fitted once, before any fork
    truths = (truth_prior or model.prior).sample(settings.robots, np.random.default_rng(settings.seed))
    jobs = [(truth, tuple(gaits), settings.repeats, (settings.seed, i), settings.predictive)
            for i, truth in enumerate(truths)]
    out: list[RobotCheck] = []
    if workers <= 1:
        for job in jobs:
            out.append(check_robot(model, *job))
            if progress:
                progress(len(out), len(jobs))
    else:
        global _FORKED_MODEL
        _FORKED_MODEL = model
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            for r in pool.map(_check_in_worker, jobs):
                out.append(r)
                if progress:
                    progress(len(out), len(jobs))
        _FORKED_MODEL = None
    return SbcResult(settings, tuple(gaits), out)


_FORKED_MODEL: Model | None = None  # the model a forked worker inherits (run_sbc)


def _check_in_worker(job: tuple) -> RobotCheck:
    assert _FORKED_MODEL is not None
    return check_robot(_FORKED_MODEL, *job)
