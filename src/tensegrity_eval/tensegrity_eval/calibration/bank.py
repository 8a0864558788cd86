"""A bank of twin trials over a proposal that covers the prior (docs/calibration.md): each
trial's gait, its five parameters and its outcome class, with the proposal's log density
at its parameters (what the importance weights divide by).

The proposal is the prior config's marginals of the five parameters with their std
widened by ``widen`` (default 1.5), F0 bounded by what each k carries, independent
(product density); a campaign over it (the ``random`` sampler) is a bank once its trials
are read back. :meth:`Bank.synthetic` makes one from a known outcome function instead of
the twin, for planted-truth tests.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Mapping, Sequence

import numpy as np

from tensegrity_eval.calibration.model import CalibrationError, truncated_logpdf, truncated_ppf
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES, Marginal, max_prestress

#: The proposal's std over the prior's (a bank must cover the prior's tails).
WIDEN = 1.5


@dataclass(frozen=True)
class Proposal:
    """The bank's sampling density: the prior marginals widened (see the module)."""

    marginals: Mapping[str, Marginal]

    @classmethod
    def covering(cls, prior_marginals: Mapping[str, Marginal], widen: float = WIDEN) -> "Proposal":
        return cls({p: replace(m, std=m.std * widen) for p, m in prior_marginals.items()})

    def _bound(self, x: np.ndarray) -> np.ndarray:
        return np.vectorize(max_prestress)(x[:, 0])

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` parameter sets (n, 5), :data:`PARAMETER_NAMES` order [SI]."""
        u = rng.random((n, len(PARAMETER_NAMES)))
        out = np.empty_like(u)
        out[:, 0] = truncated_ppf(self.marginals[PARAMETER_NAMES[0]], u[:, 0])
        out[:, 1] = truncated_ppf(self.marginals[PARAMETER_NAMES[1]], u[:, 1], self._bound(out))
        for j in range(2, len(PARAMETER_NAMES)):
            out[:, j] = truncated_ppf(self.marginals[PARAMETER_NAMES[j]], u[:, j])
        return out

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """log q(x) of each row of ``x`` (n, 5)."""
        total = truncated_logpdf(self.marginals[PARAMETER_NAMES[1]], x[:, 1], self._bound(x))
        for j, p in enumerate(PARAMETER_NAMES):
            if j != 1:
                total = total + truncated_logpdf(self.marginals[p], x[:, j])
        return total


@dataclass(frozen=True)
class Bank:
    """Twin trials: ``gait_ids`` (n,), ``x`` (n, 5) [SI], ``classes`` (n,) outcome
    classes, ``log_q`` (n,) the proposal's log density at ``x`` (a record: the surrogates
    do not weigh by it, so any campaign that covers the prior serves as a bank; 0 when
    the bank was read from logs), and ``start_faces`` gait -> its start face (the
    trials whose robot stands on a face or falls off it are pooled over its gaits; None:
    each gait a face of its own)."""

    gait_ids: np.ndarray
    x: np.ndarray
    classes: np.ndarray
    log_q: np.ndarray
    start_faces: Mapping[int, str] | None = None

    def __post_init__(self) -> None:
        n = len(self.gait_ids)
        if self.x.shape != (n, len(PARAMETER_NAMES)) or len(self.classes) != n \
                or len(self.log_q) != n:
            raise CalibrationError("a bank's gaits, parameters, classes and densities differ "
                                   "in length")
        if not np.all(np.isfinite(self.log_q)):
            raise CalibrationError("a bank trial lies outside its proposal (log q not finite)")

    def gaits(self) -> list[int]:
        return sorted(int(g) for g in np.unique(self.gait_ids))

    def of_gait(self, gait_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, classes, log_q) of the bank's trials of ``gait_id``."""
        sel = self.gait_ids == gait_id
        if not sel.any():
            raise CalibrationError(f"the bank has no trial of gait {gait_id}")
        return self.x[sel], self.classes[sel], self.log_q[sel]

    def start_face(self, gait_id: int) -> str:
        """The start face of ``gait_id`` (``gait N`` where the bank names none)."""
        faces = self.start_faces or {}
        return faces.get(int(gait_id), f"gait {int(gait_id)}")

    def from_face(self, face: str) -> tuple[np.ndarray, np.ndarray]:
        """(x, classes) of the bank's trials of every gait that starts on ``face``."""
        gaits = [g for g in self.gaits() if self.start_face(g) == face]
        sel = np.isin(self.gait_ids, gaits)
        if not sel.any():
            raise CalibrationError(f"the bank has no trial from {face}")
        return self.x[sel], self.classes[sel]

    @classmethod
    def synthetic(cls, proposal: Proposal, gaits: Sequence[int], per_gait: int,
                  outcome: Callable[[int, np.ndarray], np.ndarray],
                  rng: np.random.Generator, start_faces: Mapping[int, str] | None = None) -> "Bank":
        """A bank of ``per_gait`` proposal samples per gait whose classes come from
        ``outcome(gait, x) -> classes`` (a planted model standing in for the twin)."""
        ids, xs, cs = [], [], []
        for g in gaits:
            x = proposal.sample(per_gait, rng)
            ids.append(np.full(per_gait, g))
            xs.append(x)
            cs.append(np.asarray(outcome(g, x), dtype=object))
        x = np.vstack(xs)
        return cls(np.concatenate(ids), x, np.concatenate(cs), proposal.log_density(x),
                   start_faces)
