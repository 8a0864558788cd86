"""An actuation that tips the twin from TC-6 over an edge at design parameters.

Found by a sweep of three-actuator actuations at the limits (156 / 256 mm) on the twin;
the tests check *why* it tips (the centre of mass crosses the edge), not only that it does.
"""
from __future__ import annotations

#: A1 to 256 mm, A4 and A6 to 156 mm [m].
TIPPING_TARGETS = {"A1": 0.256, "A4": 0.156, "A6": 0.156}
#: The open triangle across the TC-6 edge N7-N12.
TIPPED_FACE = "TO-11"


def support_edge_distance(sim, edge: tuple[int, int], third: int) -> float:
    """Signed distance [m] from the support edge ``edge`` (two node indices) to the
    centre of mass projected along gravity onto the ground, positive on the side of
    node ``third`` (inside the support triangle)."""
    import numpy as np

    g = np.array(sim.config.gravity_vector)
    com = sim.center_of_mass()
    ground_com = com - g * (com[2] / g[2])
    a, b = edge
    pa, pb_ = sim.P[a][:2], sim.P[b][:2]
    e = (pb_ - pa) / np.linalg.norm(pb_ - pa)
    n = np.array([-e[1], e[0]])
    if np.dot(sim.P[third][:2] - pa, n) < 0:
        n = -n
    return float(np.dot(ground_com[:2] - pa, n))
