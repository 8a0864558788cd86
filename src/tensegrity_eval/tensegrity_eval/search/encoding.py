"""How a candidate gait is encoded: a set of actuators and their length changes dL [m],
each within the stroke and at least :data:`~.settings.MIN_ACTUATION` long, decoded from the unit
cube of the Sobol' screen.
"""
from __future__ import annotations

import itertools
import math
from typing import Iterable, Sequence

from tensegrity_eval.search.settings import DL_MAX, DL_MIN, MIN_ACTUATION


# ---- encoding -----------------------------------------------------------------------------
def _allowed(u: float) -> float:
    """Map u in [0, 1] onto the allowed dL set [DL_MIN, -MIN] U [MIN, DL_MAX], uniformly."""
    neg = -MIN_ACTUATION - DL_MIN
    pos = DL_MAX - MIN_ACTUATION
    x = u * (neg + pos)
    return DL_MIN + x if x < neg else MIN_ACTUATION + (x - neg)


def decode(u: Sequence[float], n: int) -> tuple[float, ...]:
    """A point of [0, 1)^7 -> actuation dL of A1..A6 [m] with exactly ``n`` used:
    u[0] picks the actuator set (uniformly among the C(6, n)), u[1..6] the lengths."""
    subsets = list(itertools.combinations(range(6), n))
    used = subsets[min(len(subsets) - 1, int(u[0] * len(subsets)))]
    return tuple(round(_allowed(float(u[1 + i])), 6) if i in used else 0.0 for i in range(6))


def project(delta: Iterable[float]) -> tuple[float, ...]:
    """The nearest valid actuation with the same used set (|dL| >= MIN, within stroke)."""
    out = []
    for d in delta:
        if d == 0.0:
            out.append(0.0)
            continue
        d = min(DL_MAX, max(DL_MIN, d))
        if abs(d) < MIN_ACTUATION:
            d = math.copysign(MIN_ACTUATION, d)
        out.append(round(float(d), 6))
    return tuple(out)
