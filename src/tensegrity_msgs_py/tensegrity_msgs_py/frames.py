"""The robot's coordinate frames (REP-103 axes, REP-105 names), computed from its state.

* ``odom`` (:data:`FIXED_FRAME`): the ground-fixed frame every message of the robot is
  given in -- markers, ``robot_state``, ``robot_nodes``, ``robot_centroid``: x, y on the
  ground, z the ground normal (up), origin where the twin's world has it (the robot
  starts near it). A sloped ground tilts gravity in this frame, not the frame.
* ``base_link`` (:data:`BODY_FRAME`): the robot's body, origin at the centroid of the
  12 nodes (where the payload box hangs on its 24 ropes), orientation the rotation that
  best maps the reference geometry (docs/robot.md) onto the nodes (least squares,
  Kabsch): at the reference state it is the reference frame.
* ``strut_A1`` .. ``strut_A6`` (:func:`strut_frame`): one per strut, children of
  ``base_link``, origin at the strut's middle, x along the strut from its negative end
  ``N(2i)`` to its positive end ``N(2i-1)``, so the ends are at x = +-length/2; y, z the
  reference strut frame turned with the body (then tilted onto the strut's axis).

Functional core: positions in, transforms out (translation [m], quaternion x, y, z, w).
The ROS shells turn them into ``geometry_msgs/TransformStamped`` (:mod:`.conversions`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence, Union

import numpy as np

from .robot import ACTUATOR_NAMES, N_NODES, robot_description

#: 12 node positions [m]: a 12 x 3 array or nested sequences.
Nodes = Union[Sequence[Sequence[float]], np.ndarray]

FIXED_FRAME = "odom"
BODY_FRAME = "base_link"
STRUT_FRAMES: tuple[str, ...] = tuple(f"strut_{a}" for a in ACTUATOR_NAMES)


class FrameError(ValueError):
    """Node positions from which no frame can be computed."""


@dataclass(frozen=True)
class Transform:
    """``child`` in ``parent``: a point p in child coordinates is R p + translation.

    Attributes:
        parent, child: frame ids.
        translation: origin of ``child`` in ``parent`` [m].
        rotation: unit quaternion (x, y, z, w) of ``child``'s axes in ``parent``.
    """

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]

    def matrix(self) -> np.ndarray:
        """The 4 x 4 homogeneous transform."""
        m = np.eye(4)
        m[:3, :3] = quaternion_matrix(self.rotation)
        m[:3, 3] = self.translation
        return m


def quaternion_matrix(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    return _quaternion(np.asarray(r, dtype=float).tolist())


def _nodes(nodes: Nodes) -> np.ndarray:
    p = np.asarray(nodes, dtype=float)
    if p.shape != (N_NODES, 3) or not np.all(np.isfinite(p)):
        raise FrameError(f"frames need {N_NODES} finite node positions, got shape {p.shape}")
    return p


def body_rotation(nodes: Nodes) -> np.ndarray:
    """The rotation (3 x 3) that best maps the centred reference nodes onto the centred
    ``nodes`` [m] (Kabsch; a proper rotation, det = +1)."""
    p = _nodes(nodes)
    b = p - p.mean(axis=0)
    u, _, vt = np.linalg.svd(b.T @ _centred_reference())
    if np.linalg.det(u @ vt) < 0:  # a reflection: turn the least certain axis round
        u = u @ np.diag([1.0, 1.0, -1.0])
    return u @ vt


@lru_cache(maxsize=1)
def _centred_reference() -> np.ndarray:
    """The reference nodes about their centroid [m] (docs/robot.md)."""
    ref = robot_description().nodes
    out = ref - ref.mean(axis=0)
    out.flags.writeable = False
    return out


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    v = _cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        n = _cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(n) < 1e-6:
            n = _cross(a, [0.0, 1.0, 0.0])
        n /= np.linalg.norm(n)
        return 2.0 * np.outer(n, n) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return _E + vx + vx @ vx / (1.0 + c)


_E = np.eye(3)


def strut_frame(nodes: Nodes, i: int,
                body: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(origin [m], rotation 3 x 3) of strut ``i`` (0 = A1) in the fixed frame."""
    p = _nodes(nodes)
    r_body = body_rotation(p) if body is None else np.asarray(body, dtype=float)
    origin, rot = _strut_frame(p.tolist(), i, r_body.tolist())
    return np.array(origin), np.array(rot)


def _strut_frame(pts: list[list[float]], i: int, r_body: list[list[float]]
                 ) -> tuple[tuple[float, float, float], list[list[float]]]:
    """:func:`strut_frame` of validated nodes and the body's rotation, as nested lists
    of Python floats (a 3 x 3 is too small for numpy's per-call cost). The strut's
    reference axes are columns s, s+1, s+2 (cyclic) of the identity, s = i // 2 (x along
    the strut: A1/A2 along x, A3/A4 y, A5/A6 z), turned with the body; then tilted
    (:func:`_align`) so that x lies along the strut."""
    pos, neg = robot_description().struts[i]
    a, b = pts[pos], pts[neg]
    axis = (a[0] - b[0], a[1] - b[1], a[2] - b[2])
    length = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    if length <= 0:
        raise FrameError(f"strut {ACTUATOR_NAMES[i]} has zero length")
    s = i // 2
    cols = (s, (s + 1) % 3, (s + 2) % 3)
    turned = [[r_body[row][col] for col in cols] for row in range(3)]
    rot = _strut_rotation(turned, (axis[0] / length, axis[1] / length, axis[2] / length))
    return ((a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, (a[2] + b[2]) / 2.0), rot


def _quaternion(r: list[list[float]]) -> tuple[float, float, float, float]:
    """:func:`matrix_quaternion` of a rotation given as nested lists, in Python floats
    (a 3 x 3 is too small for numpy's per-call cost)."""
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, s / 4]
    else:
        d = (r[0][0], r[1][1], r[2][2])
        i = d.index(max(d))  # the first largest, as argmax
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i][i] - r[j][j] - r[k][k])
        q = [0.0, 0.0, 0.0, (r[k][j] - r[j][k]) / s]
        q[i] = s / 4
        q[j] = (r[j][i] + r[i][j]) / s
        q[k] = (r[k][i] + r[i][k]) / s
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[3] < 0 else 1.0
    return (sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n)


def _mul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    """The 3 x 3 product a b of nested lists."""
    return [[a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3)]
            for i in range(3)]


def _strut_rotation(turned: list[list[float]], u: tuple[float, float, float]
                    ) -> list[list[float]]:
    """:func:`_align` (the turned x axis onto the strut's unit axis ``u``) times
    ``turned``, in Python floats; an opposite pair (rare) by :func:`_align` itself."""
    a = (turned[0][0], turned[1][0], turned[2][0])
    c = a[0] * u[0] + a[1] * u[1] + a[2] * u[2]
    if c < -1.0 + 1e-12:
        return (_align(np.array(a), np.array(u)) @ np.array(turned)).tolist()
    v0, v1, v2 = a[1] * u[2] - a[2] * u[1], a[2] * u[0] - a[0] * u[2], a[0] * u[1] - a[1] * u[0]
    vx = [[0.0, -v2, v1], [v2, 0.0, -v0], [-v1, v0, 0.0]]
    vv = _mul(vx, vx)
    f = 1.0 / (1.0 + c)
    align = [[(1.0 if i == j else 0.0) + vx[i][j] + vv[i][j] * f for j in range(3)]
             for i in range(3)]
    return _mul(align, turned)


def robot_transforms(nodes: Nodes) -> list[Transform]:
    """``odom -> base_link`` and ``base_link -> strut_Ai`` (i = 1..6) for ``nodes``
    (the 12 node positions in the fixed frame [m]): :func:`strut_frame` of every strut."""
    p = _nodes(nodes)
    rb = body_rotation(p)
    c = p.mean(axis=0)
    r_body = rb.tolist()
    r_t = rb.T.tolist()
    cx, cy, cz = (float(x) for x in c)
    out = [Transform(FIXED_FRAME, BODY_FRAME, (cx, cy, cz), _quaternion(r_body))]
    pts = p.tolist()
    for i, name in enumerate(STRUT_FRAMES):
        origin, rot = _strut_frame(pts, i, r_body)
        o = (origin[0] - cx, origin[1] - cy, origin[2] - cz)
        local_t = tuple(r_t[k][0] * o[0] + r_t[k][1] * o[1] + r_t[k][2] * o[2] for k in range(3))
        out.append(Transform(BODY_FRAME, name, local_t, _quaternion(_mul(r_t, rot))))
    return out


def frame_tree() -> dict[str, str]:
    """child -> parent of every frame the robot's transforms give."""
    return {BODY_FRAME: FIXED_FRAME, **{s: BODY_FRAME for s in STRUT_FRAMES}}
