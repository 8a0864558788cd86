"""Ground face and stillness from the board's accelerometer (pure functions)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from tensegrity_msgs_py.interfaces import FACE_NONE
from tensegrity_msgs_py.parameters import STANDARD_GRAVITY
from tensegrity_msgs_py.robot import robot_description

#: The face is reported only if gravity is within this angle of its outward normal [rad]
#: (adjacent faces' normals are >= 37 deg apart, so 15 deg leaves no ambiguity).
MAX_FACE_ANGLE = math.radians(15.0)
G = STANDARD_GRAVITY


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
