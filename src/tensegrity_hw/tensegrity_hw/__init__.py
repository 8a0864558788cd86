"""Hardware side of the six-strut tensegrity robot (STM32 board over Bluetooth serial).

The serial protocol, codec, transport, hardware node and firmware emulator are the
subject of an open issue; this package currently only reserves the ROS package, its
dependencies and its install layout, so that the workspace and `ros2 run` paths are fixed.
"""
from __future__ import annotations
