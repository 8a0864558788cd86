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

from dataclasses import dataclass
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
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (r[j, i] + r[i, j]) / s
        v[k] = (r[k, i] + r[i, k]) / s
        q = (v[0], v[1], v[2], (r[k, j] - r[j, k]) / s)
    qa = np.array(q, dtype=float)
    qa /= np.linalg.norm(qa)
    if qa[3] < 0:
        qa = -qa
    return (float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))


def _nodes(nodes: Nodes) -> np.ndarray:
    p = np.asarray(nodes, dtype=float)
    if p.shape != (N_NODES, 3) or not np.all(np.isfinite(p)):
        raise FrameError(f"frames need {N_NODES} finite node positions, got shape {p.shape}")
    return p


def body_rotation(nodes: Nodes) -> np.ndarray:
    """The rotation (3 x 3) that best maps the centred reference nodes onto the centred
    ``nodes`` [m] (Kabsch; a proper rotation, det = +1)."""
    p = _nodes(nodes)
    ref = robot_description().nodes
    a = ref - ref.mean(axis=0)
    b = p - p.mean(axis=0)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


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


def _reference_strut_axes(i: int) -> np.ndarray:
    """Columns x, y, z of strut ``i``'s reference frame (x along the strut: the strut
    axis of A1/A2 is x, A3/A4 y, A5/A6 z; y, z follow cyclically)."""
    return _REF_AXES[i // 2]


_E = np.eye(3)
_REF_AXES = tuple(np.column_stack([_E[s], _E[(s + 1) % 3], _E[(s + 2) % 3]]) for s in range(3))


def strut_frame(nodes: Nodes, i: int,
                body: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(origin [m], rotation 3 x 3) of strut ``i`` (0 = A1) in the fixed frame."""
    p = _nodes(nodes)
    return _strut_frame(p, i, body_rotation(p) if body is None else body)


def _strut_frame(p: np.ndarray, i: int, r_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`strut_frame` of validated nodes ``p`` and the body's rotation."""
    pos, neg = robot_description().struts[i]
    axis = p[pos] - p[neg]
    length = float(np.linalg.norm(axis))
    if length <= 0:
        raise FrameError(f"strut {ACTUATOR_NAMES[i]} has zero length")
    turned = r_body @ _reference_strut_axes(i)
    rot = _align(turned[:, 0], axis / length) @ turned
    return (p[pos] + p[neg]) / 2.0, rot


def robot_transforms(nodes: Nodes) -> list[Transform]:
    """``odom -> base_link`` and ``base_link -> strut_Ai`` (i = 1..6) for ``nodes``
    (the 12 node positions in the fixed frame [m])."""
    p = _nodes(nodes)
    r_body = body_rotation(p)
    c = p.mean(axis=0)
    out = [Transform(FIXED_FRAME, BODY_FRAME, (float(c[0]), float(c[1]), float(c[2])),
                     matrix_quaternion(r_body))]
    for i, name in enumerate(STRUT_FRAMES):
        origin, rot = _strut_frame(p, i, r_body)
        local_t = r_body.T @ (origin - c)
        out.append(Transform(BODY_FRAME, name, (float(local_t[0]), float(local_t[1]),
                                                float(local_t[2])),
                             matrix_quaternion(r_body.T @ rot)))
    return out


def frame_tree() -> dict[str, str]:
    """child -> parent of every frame the robot's transforms give."""
    return {BODY_FRAME: FIXED_FRAME, **{s: BODY_FRAME for s in STRUT_FRAMES}}
