"""A model of the robot's firmware: what the STM32 board does with the protocol.

Pure logic, driven by :meth:`Firmware.receive` (bytes from the host) and
:meth:`Firmware.tick` (time); it returns the bytes to send back. The emulator wraps it
in a pty or a TCP port; tests can drive it directly.

Behaviour (docs/stm32_protocol.md): actuators slew towards their targets at the
commanded speed (<= 14 mm/s) within 156-256 mm; STATE at ``state_rate`` Hz; ACK/NACK
for SET_TARGETS and STOP (a repeat of the last seq of that type is answered again,
applied once; HELLO_REQUEST forgets those seqs); NACK FAULT_ACTIVE for SET_TARGETS while
ESTOP or a stall bit of an addressed actuator is set (STOP clears stall bits); NACK
UNKNOWN_TYPE for frames of firmware-only types; watchdog stop 500 ms after the last host
frame that was not NACKed, armed by the first one (WATCHDOG stays set while the actuators
hold, until the next applied SET_TARGETS or STOP); partial frames abandoned after 50 ms of
silence. With a ``plant`` (the twin) the actuator lengths and the IMU come from physics
instead of the kinematic model: the lengths as the actuators' position feedback reads them
(:meth:`TwinPlant.lengths`). ``deaf_to`` (message types) injects loss on the
way in, and ``lose_first`` the loss of the first frame of a type.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_msgs_py.imu import specific_force

from . import protocol


#: The prototype's mechanical limits (the firmware enforces them; one home: parameters).
MIN_LEN, MAX_LEN, MAX_SPEED = ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED
WATCHDOG_S = 0.5


class Plant(Protocol):
    """What the firmware drives when backed by physics."""

    def set_targets(self, targets: dict[int, tuple[float, float]]) -> None: ...

    def advance(self, dt: float) -> None: ...

    def lengths(self) -> tuple[float, ...]: ...

    def accel(self) -> tuple[float, float, float] | None: ...


@dataclass
class Firmware:
    firmware: tuple[int, int, int] = (1, 1, 0)  #: as the C firmware's (board/main.c)
    imu: bool = False
    state_rate: float = 50.0
    plant: Plant | None = None
    battery: float = 7.4
    lengths: list[float] = field(default_factory=lambda: [ACTUATOR_REST_LENGTH] * 6)
    targets: list[float] = field(default_factory=lambda: [ACTUATOR_REST_LENGTH] * 6)
    speeds: list[float] = field(default_factory=lambda: [MAX_SPEED] * 6)
    faults: int = 0
    now: float = 0.0
    last_host: float = float("inf")  #: last accepted host frame [s]; none yet: unarmed
    seq: int = 0
    decoder: protocol.Decoder = field(default_factory=lambda: protocol.Decoder(accept=protocol.HOST_TYPES))
    deaf_to: frozenset = frozenset()  #: host frame types lost before the firmware sees them
    #: host frame types whose first frame is lost on the line (its retries get through)
    lose_first: frozenset = frozenset()
    _lost: set = field(default_factory=set)
    _next_state: float = 0.0
    _acked: dict[int, tuple[int, int]] = field(default_factory=dict)  # type -> (seq, reply)
    commands: int = 0  # SET_TARGETS applied (repeats not counted)
    broken_sensor: int | None = None  #: fault injection: this actuator's length reads 0
    #: fault injection: the IMU reads a rocking robot (+-2 m/s^2 at 3 Hz along x), never still
    wobble: bool = False

    def _send(self, msg: protocol.Message) -> bytes:
        out = protocol.encode(msg, self.seq)
        self.seq = (self.seq + 1) & 0xFFFF
        return out

    @property
    def capabilities(self) -> int:
        return (protocol.Capability.IMU if self.imu else 0) | protocol.Capability.BATTERY

    def receive(self, data: bytes) -> bytes:
        """Process bytes from the host; returns the reply bytes."""
        out = b""
        for frame in self.decoder.feed(data, self.now):
            m = frame.message
            t = m.msg_type if isinstance(m, protocol.Invalid) else int(m.TYPE)
            if t in self.deaf_to:
                continue
            if t in self.lose_first and t not in self._lost:
                self._lost.add(t)
                continue
            reply, accepted = self._handle(frame)
            if accepted:  # only a frame that is not NACKed shows the host is alive
                self.last_host = self.now
            out += reply
        return out

    def _handle(self, frame: protocol.Frame) -> tuple[bytes, bool]:
        """The reply to one frame, and whether it was accepted (not NACKed)."""
        m = frame.message
        if isinstance(m, protocol.Invalid):  # incl. HELLO/STATE/ACK/NACK sent to the firmware
            return self._send(protocol.Nack(frame.seq, m.msg_type, m.code)), False
        if isinstance(m, protocol.HelloRequest):
            self._acked.clear()  # a new host session: no seq is a retry of an old one
            return self._send(protocol.Hello(self.firmware, self.capabilities, 6,
                                      int(self.state_rate))), True
        if isinstance(m, protocol.Heartbeat):
            return b"", True
        prev = self._acked.get(int(m.TYPE))
        if prev is not None and prev[0] == frame.seq:  # a retry: answer again, apply once
            code = prev[1]
        else:
            code = self._apply(m)
            if not code:  # a new command: the watchdog's hold is over (a retry is not)
                self.faults &= ~protocol.Fault.WATCHDOG
            self._acked[int(m.TYPE)] = (frame.seq, code)
        if code:
            return self._send(protocol.Nack(frame.seq, int(m.TYPE), code)), False
        return self._send(protocol.Ack(frame.seq, int(m.TYPE))), True

    def _apply(self, m) -> int:
        if isinstance(m, protocol.Stop):
            self.faults &= ~0x3F  # STOP acknowledges stall/over-current faults
            self.targets = list(self.lengths)
            if self.plant is not None:
                self.plant.set_targets({i: (L, MAX_SPEED) for i, L in enumerate(self.lengths)})
            return 0
        for L, v in m.targets.values():
            if not (MIN_LEN - 1e-9 <= L <= MAX_LEN + 1e-9 and 0 < v <= MAX_SPEED + 1e-9):
                return int(protocol.NackCode.OUT_OF_RANGE)
        mask = sum(1 << i for i in m.targets)
        if self.faults & protocol.Fault.ESTOP or self.faults & mask:
            return int(protocol.NackCode.FAULT_ACTIVE)
        for i, (L, v) in m.targets.items():
            self.targets[i] = L
            self.speeds[i] = v
        if self.plant is not None:
            self.plant.set_targets(dict(m.targets))
        self.commands += 1
        return 0

    def moving_mask(self) -> int:
        return sum(1 << i for i in range(6) if abs(self.targets[i] - self.lengths[i]) > 5e-5)

    def tick(self, dt: float) -> bytes:
        """Advance ``dt`` seconds; returns the STATE frames due."""
        self.now += dt
        if self.now - self.last_host > WATCHDOG_S and not self.faults & protocol.Fault.WATCHDOG:
            self.faults |= protocol.Fault.WATCHDOG
            self.targets = list(self.lengths)
            if self.plant is not None:
                self.plant.set_targets({i: (L, MAX_SPEED) for i, L in enumerate(self.lengths)})
        if self.plant is not None:
            self.plant.advance(dt)
            self.lengths = list(self.plant.lengths())
        else:
            for i in range(6):
                step = self.speeds[i] * dt
                d = self.targets[i] - self.lengths[i]
                self.lengths[i] += max(-step, min(step, d))
        out = b""
        if self.now >= self._next_state - 1e-9:
            # the HELLO's rate on average: the next STATE is due one period after this
            # one was (not after this tick), unless a long tick left it behind
            self._next_state += 1.0 / self.state_rate
            if self._next_state <= self.now + 1e-9:
                self._next_state = self.now + 1.0 / self.state_rate
            accel = None
            if self.imu:
                accel = self.plant.accel() if self.plant is not None else (0.0, 0.0, protocol.G)
                if self.wobble and accel is not None:
                    ax, ay, az = accel
                    accel = (ax + 2.0 * math.sin(2.0 * math.pi * 3.0 * self.now), ay, az)
            reported = [0.0 if i == self.broken_sensor else L for i, L in enumerate(self.lengths)]
            out += self._send(protocol.State(int(self.now * 1000), tuple(reported), self.moving_mask(),
                                      self.faults, self.battery, accel))
        return out


#: Below this actuation factor the feedback model degenerates (a reading that reaches its
#: command while the actuator does not move); the true length is reported instead.
MIN_FACTOR = 1e-3


class TwinPlant:
    """The PyBullet twin as the firmware's plant: real actuator dynamics and an IMU."""

    def __init__(self, physics):
        self.physics = physics

        self._names = ACTUATOR_NAMES
        self._acc = 0.0

    def set_targets(self, targets):
        self.physics.set_targets({self._names[i]: L for i, (L, _) in targets.items()},
                                 {self._names[i]: v for i, (_, v) in targets.items()})

    def advance(self, dt: float) -> None:
        self._acc += dt
        step = self.physics.dt
        n = int(self._acc / step)
        if n:
            self.physics.step(n)
            self._acc -= n * step

    def lengths(self):
        """What each actuator's position feedback reads [m]. The twin's actuation factor f
        is an error of that feedback (docs/parameters.md): the servo drives its reading to
        the command, the actuator's true deviation from 200 mm is f x the reading's. So the
        reading is 200 mm + true deviation / f: the command once it is reached (an
        under-delivering actuator reads as arrived), short of it at an end stop an
        over-delivering one hit early. Commands, STOP and the watchdog's hold are in this
        same (the firmware's) space. Before, the true lengths were reported: a robot whose
        sensors reveal its error, and a STOP that moved an actuator with f != 1 on by f."""
        true = np.asarray(self.physics.actuator_lengths(), dtype=float)
        f = np.asarray(self.physics.config.actuation_factors, dtype=float)
        safe = np.where(f > MIN_FACTOR, f, 1.0)  # f ~ 0: an actuator that never moves
        return tuple(float(x) for x in ACTUATOR_REST_LENGTH + (true - ACTUATOR_REST_LENGTH) / safe)

    def accel(self):
        """Specific force in the robot frame [m/s^2]: the body rotation from a Kabsch fit
        of the nodes to the reference shape, applied to -gravity (a resting IMU reads +1 g
        up; tensegrity_msgs_py.imu, the twin's ``face_sensor: imu`` reads the same)."""
        g = self.physics.config.gravity_vector
        return tuple(float(x) for x in specific_force(self.physics.P, g))
