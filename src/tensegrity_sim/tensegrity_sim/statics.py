"""Static equilibrium of the tensegrity resting on given support points.

An independent check of the dynamic twin: the same structure (tension-only tendons and
payload ropes, struts of given length, the box as a rigid body, gravity) solved as a
static problem with scipy's least-squares solver -- no PyBullet, no time stepping.

Unknowns: positions of the nodes that are not supports and the pose of the box.
Equations: the net force on every free node and the net force and moment on the box
vanish. Struts are modelled as very stiff axial springs (1e6 N/m, so a 20 N load
changes a strut by 0.02 mm). Support nodes are pinned where given (friction holds them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from tensegrity_msgs_py.parameters import PROTOTYPE
from tensegrity_msgs_py.robot import N_NODES, robot_description

from .config import SimConfig

STRUT_STIFFNESS = 1e6  #: axial stiffness of the strut penalty springs [N/m]


class StaticsError(RuntimeError):
    """The equilibrium solve did not converge."""


@dataclass(frozen=True)
class Equilibrium:
    nodes: np.ndarray  #: (12, 3) node positions [m]
    box_position: np.ndarray | None  #: [m]
    box_rotation: np.ndarray | None  #: 3x3
    tendon_forces: np.ndarray  #: (24,) [N]
    rope_forces: np.ndarray  #: (24,) [N]
    strut_forces: np.ndarray  #: (6,) compression positive [N]
    residual: float  #: max force residual [N]


def solve_equilibrium(config: SimConfig, supports: dict[int, np.ndarray],
                      strut_lengths: np.ndarray, initial_nodes: np.ndarray,
                      initial_box: np.ndarray | None = None,
                      rope_layout: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                      ) -> Equilibrium:
    """Solve for the static equilibrium.

    Args:
        config: parameters (stiffness, prestress, masses, gravity, payload mode).
        supports: node index -> pinned position [m].
        strut_lengths: (6,) lengths of A1..A6 [m].
        initial_nodes: (12, 3) starting guess [m].
        initial_box: box centre starting guess [m] (payload mode "body").
        rope_layout: (rope node indices, rope corner indices, corners (8,3) in the
            reference frame) -- the payload rope layout.
    """
    desc = robot_description()
    g = np.array(config.gravity_vector)
    m_node = config.node_body_mass
    k, L0 = config.tendon_stiffness, config.tendon_rest_length
    tendons = np.array(desc.tendons)
    struts = np.array(desc.struts)
    free = [i for i in range(N_NODES) if i not in supports]
    body = config.payload_mode == "body"
    if body and rope_layout is None:
        raise ValueError("payload mode 'body' needs the rope layout")
    mb = config.payload_mass

    def unpack(x):
        X = np.empty((N_NODES, 3))
        for i, p in supports.items():
            X[i] = p
        X[free] = x[:3 * len(free)].reshape(-1, 3)
        if body:
            c = x[3 * len(free):3 * len(free) + 3]
            R = Rotation.from_rotvec(x[3 * len(free) + 3:]).as_matrix()
            return X, c, R
        return X, None, None

    def forces(x):
        X, c, R = unpack(x)
        F = np.tile(m_node * g, (N_NODES, 1))
        d = X[tendons[:, 1]] - X[tendons[:, 0]]
        L = np.linalg.norm(d, axis=1)
        T = np.where(L > L0, k * (L - L0), 0.0)
        f = (T / L)[:, None] * d
        np.add.at(F, tendons[:, 0], f)
        np.add.at(F, tendons[:, 1], -f)
        d = X[struts[:, 1]] - X[struts[:, 0]]
        L = np.linalg.norm(d, axis=1)
        S = STRUT_STIFFNESS * (strut_lengths - L)  # compression positive
        f = (S / L)[:, None] * d
        np.add.at(F, struts[:, 0], -f)
        np.add.at(F, struts[:, 1], f)
        box_f = np.zeros(3)
        box_m = np.zeros(3)
        rope_T = np.zeros(0)
        if body:
            rn, rc, corners = rope_layout
            arm = corners[rc] @ R.T
            d = c + arm - X[rn]
            L = np.linalg.norm(d, axis=1)
            rope_T = np.where(L > config.rope_rest_length, k * (L - config.rope_rest_length), 0.0)
            f = (rope_T / L)[:, None] * d
            np.add.at(F, rn, f)
            box_f = mb * g - f.sum(axis=0)
            box_m = -np.cross(arm, f).sum(axis=0)
        return F, box_f, box_m, S, rope_T, X, c, R

    def residual(x):
        F, bf, bm, *_ = forces(x)
        r = [F[free].ravel()]
        if body:
            r += [bf, bm / 0.05]
        return np.concatenate(r)

    x0 = [initial_nodes[free].ravel()]
    if body:
        x0 += [np.asarray(initial_box if initial_box is not None else initial_nodes.mean(axis=0)),
               np.zeros(3)]
    sol = least_squares(residual, np.concatenate(x0), xtol=1e-14, ftol=1e-14, gtol=1e-14,
                        max_nfev=20000)
    res = float(np.max(np.abs(sol.fun)))
    if res > 1e-6:
        raise StaticsError(f"static equilibrium did not converge (max residual {res:.3g} N)")
    F, bf, bm, S, rope_T, X, c, R = forces(sol.x)
    d = X[tendons[:, 1]] - X[tendons[:, 0]]
    L = np.linalg.norm(d, axis=1)
    T = np.where(L > L0, k * (L - L0), 0.0)
    return Equilibrium(nodes=X, box_position=c, box_rotation=R, tendon_forces=T,
                       rope_forces=rope_T, strut_forces=S, residual=res)


def box_rope_corners() -> np.ndarray:
    """The eight corners of the control box in its own frame [m]."""
    h = [PROTOTYPE[f"box_size_{a}"].value / 2 for a in "xyz"]
    return np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (1, -1) for sy in (1, -1)
                     for sz in (1, -1)])
