"""Where the search starts a cell: actuations seeded from the centre of mass's quasi-static
response to each actuator (pushing across the tipping edge), and the (n-1)-actuator
winner extended by each unused actuator (:func:`nested_candidates`).
"""
from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np

from tensegrity_eval.runtime.pool import Pool
from tensegrity_eval.search.encoding import project
from tensegrity_eval.search.settings import DL_MAX, DL_MIN
from tensegrity_eval.trial.probe import com_response, edge_normals


def seeded_candidates(J: np.ndarray, normal: np.ndarray, n: int, subsets: int,
                      fractions: Sequence[float]) -> list[tuple[float, ...]]:
    """Actuations that push the COM towards one edge, from the quasi-static response
    ``J`` (2 x 6, COM shift per metre of dL): rank the actuator sets by the predicted
    COM shift across the edge with every used actuator at its stroke end in its helpful
    direction; for the best ``subsets`` sets, that extreme actuation scaled by each of
    ``fractions`` (never below MIN_ACTUATION)."""
    gain = normal @ J  # COM shift across the edge per metre of each dL
    best = np.where(gain > 0, DL_MAX, DL_MIN)
    sets = sorted(itertools.combinations(range(6), n),
                  key=lambda S: (-sum(gain[i] * best[i] for i in S), S))
    out = []
    for S in sets[:subsets]:
        for fr in fractions:
            out.append(project([best[i] * fr if i in S else 0.0 for i in range(6)]))
    return out


def quasi_static_response(pool: Pool, start: str, step: float = 0.02
                          ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """COM response J (2 x 6, per metre of each dL; central differences of +-``step``
    in the twin at design, settled) and the outward edge normals of ``start``."""
    tasks = [(start, -1, 0.0)] + [(start, i, s * step) for i in range(6) for s in (1, -1)]
    res = pool.map(com_response, tasks)
    J = np.array([(res[1 + 2 * i][:2] - res[2 + 2 * i][:2]) / (2 * step)
                  for i in range(6)]).T
    return J, edge_normals(start, res[0][2:].reshape(12, 3))


def nested_candidates(previous: Sequence[float], gain: np.ndarray,
                      fractions: Sequence[float]) -> list[tuple[float, ...]]:
    """The (n-1)-actuator winner ``previous`` plus each actuator it does not use, at
    its stroke end in the direction that pushes the centre of mass across the edge
    (``gain``: COM shift across it per metre of each dL, :func:`seeded_candidates`),
    scaled by each of ``fractions``: the n-cell's seeds from the (n-1)-cell's winner."""
    best = np.where(gain > 0, DL_MAX, DL_MIN)
    out = []
    for i in range(6):
        if previous[i] != 0.0:
            continue
        for fr in fractions:
            d = list(previous)
            d[i] = float(best[i]) * fr
            out.append(project(d))
    return out
