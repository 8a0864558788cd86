"""Hardware side of the six-strut tensegrity robot: the STM32 board over Bluetooth serial.

* :mod:`.protocol` -- the serial protocol codec (docs/stm32_protocol.md), pure;
* :mod:`.transport` -- the host side of the link on pyserial's ``serial_for_url``;
* :mod:`.firmware` -- a model of the firmware (the emulator's core);
* :mod:`.emulator` -- ``stm32_emulator``: the firmware on a pty or TCP port;
* :mod:`.imu` -- ground face and stillness from the accelerometer;
* :mod:`.hw_node` -- ``hw_node``: the robot behind the same ROS interfaces as the twin.
"""
from __future__ import annotations
