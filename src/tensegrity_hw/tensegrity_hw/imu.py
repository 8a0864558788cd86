"""Ground face and stillness from the board's accelerometer (pure functions). The face
rule lives in tensegrity_msgs_py.imu, where the twin senses its face by it too."""
from __future__ import annotations

from collections import deque

import numpy as np

from tensegrity_msgs_py.imu import MAX_FACE_ANGLE, face_from_accel  # noqa: F401 - re-exported
from tensegrity_msgs_py.parameters import STANDARD_GRAVITY

G = STANDARD_GRAVITY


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
