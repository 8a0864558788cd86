"""The board's accelerometer as a sensor of the ground face (pure functions): one home
for the rule the hardware node applies to its IMU and the twin applies to its node
positions when it is told to sense its face as the robot does (``face_sensor: imu``).

The robot's own sensing names a face from the direction of gravity in the robot frame;
the twin's contact rule names one from which nodes touch the ground. They part on a
soft robot that sags: its start face's three nodes and two more on the ground (no single
triangle rests: the contact rule says ``none``) while the body is turned only 13 deg from
that face's normal (the IMU says the face). docs/calibration.md, "Which face the robot
senses".
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .interfaces import FACE_NONE
from .parameters import STANDARD_GRAVITY as _G
from .robot import robot_description

#: The ways a robot's ground face is sensed: ``contact`` (the twin: the triangle whose
#: three nodes are exactly those touching the ground, and whose normal is the closest to
#: gravity) and ``imu`` (the robot: the face whose outward normal, in the body frame, is
#: the closest to the gravity an accelerometer fixed to the body reads).
FACE_SENSORS = ("contact", "imu")


def _max_face_angle() -> float:
    """Half the smallest angle between two faces' outward normals [rad] (19.6 deg): a
    reading within it of a face's normal is nearer that face than any other's."""
    normals = np.array([f.normal for f in robot_description().faces])
    cos = np.clip(normals @ normals.T, -1.0, 1.0)
    np.fill_diagonal(cos, -1.0)
    return 0.5 * math.acos(float(cos.max()))


#: The face is reported only if gravity is within this angle of its outward normal in
#: the reference shape [rad]. It was 15 deg. A robot resting on an open face is tilted
#: from that normal by its own deformation plus the slope: the MuJoCo twin of the
#: sim-to-sim robot 2 (k 124 N/m, m 56 g) stood on TO-5 at 6.4 deg with the reading 16.6
#: deg off, so hw_node called every one of its TO-5 placements infeasible while the twin
#: stood (tests/imu_tilt.py, docs/hardware.md). The bound is now the widest that is
#: never ambiguous.
MAX_FACE_ANGLE = _max_face_angle()

def face_from_accel(accel: Sequence[float] | np.ndarray) -> str:
    """The face whose outward normal is closest to gravity, from the specific force
    [m/s^2] measured in the robot frame (a resting IMU reads +1 g opposite to gravity);
    ``none`` in free fall, for a broken reading, or farther than MAX_FACE_ANGLE from
    every face's normal."""
    a = np.asarray(accel, dtype=float)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 0.5 * _G:
        return FACE_NONE
    down = -a / n
    faces = robot_description().faces
    dots = np.array([np.dot(f.normal, down) for f in faces])
    best = int(np.argmax(dots))
    if math.acos(min(1.0, dots[best])) > MAX_FACE_ANGLE:
        return FACE_NONE
    return faces[best].name


def body_rotation(nodes: np.ndarray) -> np.ndarray:
    """The rotation r (world = r @ body) that best maps the reference shape onto the 12
    node positions ``nodes`` [m] (a Kabsch fit about the centroids): the orientation of a
    board fixed to the robot's body, which deforms with it."""
    ref = robot_description().nodes
    p = np.asarray(nodes, dtype=float) - np.mean(nodes, axis=0)
    q = ref - ref.mean(axis=0)
    u, _, vt = np.linalg.svd(q.T @ p)
    d = np.sign(np.linalg.det(u @ vt))
    return (u @ np.diag([1.0, 1.0, d]) @ vt).T


def specific_force(nodes: np.ndarray, gravity: Sequence[float]) -> np.ndarray:
    """What a resting accelerometer fixed to the body reads [m/s^2], in the body frame:
    -gravity (``gravity`` [m/s^2] in the world frame of ``nodes``) turned into the body."""
    return body_rotation(nodes).T @ (-np.asarray(gravity, dtype=float))


def sensed_face(nodes: np.ndarray, gravity: Sequence[float]) -> str:
    """The face a robot with these node positions [m] under ``gravity`` [m/s^2] reads
    from its IMU (:func:`face_from_accel` of :func:`specific_force`)."""
    return face_from_accel(specific_force(nodes, gravity))
