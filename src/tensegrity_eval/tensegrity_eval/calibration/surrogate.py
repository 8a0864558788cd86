"""The bank's outcome classes as a smooth function of the five parameters, per gait: a
multinomial logistic regression on quadratic features of the standardised parameters,
fitted by L2-penalised maximum likelihood (scipy's L-BFGS), with its held-out log loss.

Why a surrogate and not the bank reweighted (docs/calibration.md, "Why a surrogate"):
one robot's three fixed values are a point, and weighting bank trials by a kernel around
a point in three dimensions leaves an effective sample of 3-4 of 2000 trials per gait at
a kernel of 0.15 prior std (measured on a planted bank): no bank a lab can afford
estimates class probabilities that way. A classifier shares what nearby trials say.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import minimize

from tensegrity_eval.calibration.model import INFEASIBLE, CalibrationError

#: The standing surrogate's class of a trial that stood on its start face.
STOOD = "stood"

#: L2 penalties on the weights (not the intercepts), per training trial, tried per
#: surrogate: the one with the least held-out log loss is used. 1e-5 fits the planted
#: banks best (sharp linear boundaries, 1500 trials); a twin bank's gait has ~300 trials
#: and up to 8 classes, where 1e-5 fitted the held-out quarter worse than the class
#: frequencies (gait 1: 1.48 against 1.07).
PENALTIES = (1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1)

#: The parameters (columns of x, PARAMETER_NAMES order) a surrogate may see by their log:
#: k, F0 and m. A power law of them (sqrt(k / m), F0 / sqrt(k m), ...) is a plane in the
#: logs that a quadratic in the raw values only bends around (a ratio or a product it
#: fits either way), and the logs spread out the small values where slack tendons and
#: light nodes change the outcome fast. Actuation and slope stay raw. Which coordinates
#: a surrogate uses is chosen by held-out loss (COORDINATE_SETS; docs/calibration.md).
LOG_COLUMNS = (0, 1, 2)

#: The coordinates a surrogate's fit chooses from by held-out log loss, with the penalty:
#: the raw parameters, or k, F0 and m by their log.
COORDINATE_SETS: tuple[tuple[int, ...], ...] = ((), LOG_COLUMNS)


def coordinates(x: np.ndarray, log_columns: Sequence[int] = LOG_COLUMNS, start: int = 0) -> np.ndarray:
    """The surrogate's coordinates of parameters ``x`` (..., d) [SI] whose first column is
    parameter ``start``: the log of ``log_columns``, the rest as they are."""
    cols = [c - start for c in log_columns if 0 <= c - start < x.shape[-1]]
    if not cols:
        return x
    out = np.array(x, dtype=float, copy=True)
    out[..., cols] = np.log(np.maximum(out[..., cols], 1e-12))
    return out


def features(z: np.ndarray) -> np.ndarray:
    """Quadratic features of standardised parameters z (..., d): 1, z, and z_i z_j (i <= j)."""
    d = z.shape[-1]
    iu = np.triu_indices(d)
    out = np.empty(z.shape[:-1] + (1 + d + len(iu[0]),))
    out[..., 0] = 1.0
    out[..., 1:1 + d] = z
    np.multiply(z[..., iu[0]], z[..., iu[1]], out=out[..., 1 + d:])
    return out


@dataclass(frozen=True)
class Surrogate:
    """P(class | x) of one gait: ``labels``, the standardisation (``center``, ``scale``)
    and the weights (n_features, n_labels); ``held_out_log_loss`` on a quarter of the
    bank kept out of the fit, beside ``base_log_loss`` (the class frequencies')."""

    labels: tuple[str, ...]
    center: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    held_out_log_loss: float
    base_log_loss: float
    #: the penalty chosen (the least held-out log loss of PENALTIES)
    penalty: float = PENALTIES[0]
    #: the columns of x seen by their log (:func:`coordinates`); center and scale are
    #: those of the coordinates
    log_columns: tuple[int, ...] = LOG_COLUMNS

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """P(class | x) (..., n_labels) for parameters x (..., 5) [SI]."""
        logits = features((coordinates(x, self.log_columns) - self.center) / self.scale) @ self.weights
        logits -= logits.max(axis=-1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=-1, keepdims=True)

    def probabilities_split(self, outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
        """P(class | x) (M, S, n_labels) where x[m, s] is ``outer[m]`` (M, d1) followed by
        ``inner[m, s]`` (M, S, d - d1) [SI]: :meth:`probabilities` of those x (equal to
        rounding), with the features of the outer part summed once per m instead of once
        per (m, s) -- a robot's fixed values and its trials' actuation and slope."""
        d1, d = outer.shape[-1], len(self.center)
        zo = (coordinates(outer, self.log_columns) - self.center[:d1]) / self.scale[:d1]
        zi = (coordinates(inner, self.log_columns, start=d1) - self.center[d1:]) / self.scale[d1:]
        w = self.weights
        iu = np.triu_indices(d)
        q = np.zeros((d, d, w.shape[1]))
        q[iu[0], iu[1]] = w[1 + d:]  # q[i, j] the weight of z_i z_j (i <= j), else 0
        const = w[0] + zo @ w[1:1 + d1] + np.einsum("mi,mj,ijl->ml", zo, zo, q[:d1, :d1])
        lin = w[1 + d1:1 + d][None] + np.einsum("mi,itl->mtl", zo, q[:d1, d1:])  # (M, d2, L)
        ii = np.triu_indices(d - d1)
        logits = const[:, None, :] + zi @ lin \
            + (zi[..., ii[0]] * zi[..., ii[1]]) @ q[d1:, d1:][ii[0], ii[1]]
        logits -= logits.max(axis=-1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=-1, keepdims=True)

    @classmethod
    def fit(cls, x: np.ndarray, classes: Sequence[str] | np.ndarray, seed: int = 0,
            penalties: Sequence[float] = PENALTIES,
            coordinate_sets: Sequence[Sequence[int]] = COORDINATE_SETS,
            score: bool = True) -> "Surrogate":
        """Fit on a gait's bank trials ``x`` (n, 5) and ``classes`` (n,); a quarter (at
        random, ``seed``) is held out to choose the coordinates (the log columns of
        ``coordinate_sets``) and the penalty of ``penalties`` and measure the fit (so the
        reported loss is the chosen one's: slightly optimistic), then the fit is redone on
        all. ``score=False`` with a single candidate skips the held-out fit (its loss is
        then NaN): a bootstrap replicate's, whose choice is made."""
        names = np.asarray(classes, dtype=object)
        labels = tuple(sorted({str(c) for c in names}))
        if len(names) < 20:
            raise CalibrationError(f"a surrogate needs at least 20 bank trials, got {len(names)}")
        y = np.array([labels.index(str(c)) for c in names])
        held = np.random.default_rng(seed).random(len(y)) < 0.25
        freq = (np.bincount(y[~held], minlength=len(labels)) + 0.5) / ((~held).sum() + 0.5 * len(labels))
        base = float(-np.mean(np.log(freq[y[held]]))) if held.any() else float("nan")
        candidates = [(tuple(int(c) for c in cols), pen) for cols in coordinate_sets for pen in penalties]
        if not held.any() or len(labels) == 1 or (len(candidates) == 1 and not score):
            candidates, losses = candidates[:1], [float("nan")]
        else:
            losses = []
            phi = {}  # the features of each coordinate set, made once for its penalties
            for cols, pen in candidates:
                if cols not in phi:
                    phi[cols] = features(_standardised(x, cols)[0])
                losses.append(_log_loss(phi[cols][held] @ _fit(phi[cols][~held], y[~held],
                                                               len(labels), pen), y[held]))
        best = int(np.nanargmin(losses)) if np.isfinite(losses).any() else 0
        cols, pen = candidates[best]
        z, center, scale = _standardised(x, cols)
        w = _fit(features(z), y, len(labels), pen)
        return cls(labels, center, scale, w, float(losses[best]), base, float(pen), cols)


def _standardised(x: np.ndarray, log_columns: tuple[int, ...]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coordinates of ``x`` standardised, with their center and scale."""
    c = coordinates(x, log_columns)
    center, scale = c.mean(axis=0), c.std(axis=0) + 1e-12
    return (c - center) / scale, center, scale


@dataclass(frozen=True)
class GaitSurrogate:
    """P(class | x) of one gait, ``infeasible`` among its classes: P(the robot stands on
    the gait's start face | x) -- ``standing``, fitted on every bank trial from that
    face, whatever its gait (standing is settled before the gait moves), None where the
    bank never saw the robot fall off that face -- times P(class | x, it stood) --
    ``classes``, fitted on the gait's trials that stood."""

    standing: Surrogate | None
    classes: Surrogate

    @property
    def labels(self) -> tuple[str, ...]:
        own = self.classes.labels
        return own if self.standing is None else tuple(sorted((*own, INFEASIBLE)))

    @property
    def held_out_log_loss(self) -> float:
        """The class surrogate's, on held-out trials that stood."""
        return self.classes.held_out_log_loss

    @property
    def base_log_loss(self) -> float:
        return self.classes.base_log_loss

    def _combine(self, classes: np.ndarray, standing: np.ndarray | None) -> np.ndarray:
        if standing is None or self.standing is None:
            return classes
        stood = standing[..., self.standing.labels.index(STOOD)]
        out = np.empty(classes.shape[:-1] + (len(self.labels),))
        for j, label in enumerate(self.classes.labels):
            out[..., self.labels.index(label)] = classes[..., j] * stood
        out[..., self.labels.index(INFEASIBLE)] = standing[..., self.standing.labels.index(INFEASIBLE)]
        return out

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """P(class | x) (..., len(labels)) for parameters x (..., 5) [SI]."""
        return self._combine(self.classes.probabilities(x),
                             None if self.standing is None else self.standing.probabilities(x))

    def probabilities_split(self, outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
        """:meth:`probabilities` of x = (``outer``, ``inner``) (Surrogate.probabilities_split)."""
        return self._combine(self.classes.probabilities_split(outer, inner),
                             None if self.standing is None
                             else self.standing.probabilities_split(outer, inner))


def _log_loss(logits: np.ndarray, y: np.ndarray) -> float:
    logits = logits - logits.max(axis=1, keepdims=True)
    logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
    return float(-np.mean(logp[np.arange(len(y)), y]))


def _fit(phi: np.ndarray, y: np.ndarray, k: int, penalty: float) -> np.ndarray:
    """Weights (n_features, k) of a multinomial logistic regression (the first class's
    column fixed at 0: identifiable) by L-BFGS."""
    n, f = phi.shape
    if k == 1:
        return np.zeros((f, 1))
    onehot = np.eye(k)[y]

    def loss(flat: np.ndarray) -> tuple[float, np.ndarray]:
        w = np.concatenate([np.zeros((f, 1)), flat.reshape(f, k - 1)], axis=1)
        logits = phi @ w
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        p /= p.sum(axis=1, keepdims=True)
        nll = -np.sum(np.log(p[np.arange(n), y] + 1e-300)) / n
        reg = 0.5 * penalty * np.sum(w[1:] ** 2)
        grad = phi.T @ (p - onehot) / n
        grad[1:] += penalty * w[1:]
        return nll + reg, grad[:, 1:].ravel()

    res = minimize(loss, np.zeros(f * (k - 1)), jac=True, method="L-BFGS-B",
                   options={"maxiter": 2000})
    return np.concatenate([np.zeros((f, 1)), res.x.reshape(f, k - 1)], axis=1)
