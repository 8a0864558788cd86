"""Ground face and stillness from the board's accelerometer (pure functions)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from tensegrity_msgs_py.interfaces import FACE_NONE
from tensegrity_msgs_py.parameters import STANDARD_GRAVITY
from tensegrity_msgs_py.robot import robot_description

G = STANDARD_GRAVITY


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


def face_from_accel(accel) -> str:
    """The face whose outward normal is closest to gravity, from the specific force
    measured in the robot frame (a resting IMU reads +1 g opposite to gravity)."""
    a = np.asarray(accel, dtype=float)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 0.5 * G:
        return FACE_NONE  # free fall or a broken reading
    down = -a / n
    faces = robot_description().faces
    dots = np.array([np.dot(f.normal, down) for f in faces])
    best = int(np.argmax(dots))
    if math.acos(min(1.0, dots[best])) > MAX_FACE_ANGLE:
        return FACE_NONE
    return faces[best].name


class Stillness:
    """Still = |a| within 3 % of g and the spread of the last ``window`` readings small."""

    def __init__(self, window: int = 10, spread: float = 0.05):
        self.buf: deque = deque(maxlen=window)
        self.spread = spread

    def update(self, accel) -> bool:
        self.buf.append(np.asarray(accel, dtype=float))
        if len(self.buf) < (self.buf.maxlen or 0):
            return False
        a = np.array(self.buf)
        mag = np.linalg.norm(a, axis=1)
        return bool(np.all(np.abs(mag - G) < 0.03 * G) and np.all(a.std(axis=0) < self.spread))
