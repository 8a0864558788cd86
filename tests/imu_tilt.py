"""Is the IMU's tilt at rest the ground slope? (issue 35: the tilt as an observation;
docs/calibration.md, Status). Not a test: a measurement, run by hand.

``python -m tests.imu_tilt``: the emulator twin (``TwinPlant.accel``, what the board's
accelerometer reads) settled on a start face at a slope, on both engines; the angle
between the measured gravity and the face's outward normal in the reference shape,
beside the slope.
"""
from __future__ import annotations

import math
import sys

import numpy as np

CASES = (("TC-6", 0.0, 104.0), ("TC-6", 5.0, 104.0), ("TC-6", 9.0, 60.0),
         ("TO-5", 3.0, 150.0), ("TO-5", 5.0, 104.0))


def main() -> int:
    from tensegrity_hw.firmware import TwinPlant
    from tensegrity_msgs_py.robot import robot_description
    from tensegrity_sim.config import RESET_SETTLE_TIMEOUT, SimConfig
    from tensegrity_sim.twin import make_twin

    faces = {f.name: f for f in robot_description().faces}
    print("| engine | start face | slope [deg] | k [N/m] | rests on | IMU tilt from the face normal [deg] |")
    print("|---|---|---|---|---|---|")
    for engine in ("pybullet", "mujoco"):
        for face, slope, k in CASES:
            physics = make_twin(SimConfig(start_face=face, slope=math.radians(slope),
                                          tendon_stiffness=k, physics=engine))
            try:
                physics.settle(RESET_SETTLE_TIMEOUT)
                a = np.array(TwinPlant(physics).accel())
                down = -a / np.linalg.norm(a)
                tilt = math.degrees(math.acos(min(1.0, float(down @ faces[face].normal))))
                print(f"| {engine} | {face} | {slope:.0f} | {k:.0f} | {physics.observe().face} | {tilt:.2f} |")
            finally:
                physics.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
