"""The STM32 serial protocol (see docs/stm32_protocol.md): a pure codec, no I/O.

Frame (all multi-byte fields little-endian)::

    0xA5 0x5A | version u8 | type u8 | seq u16 | length u16 | payload[length] | crc u16

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over
version..payload. :class:`Decoder` accepts any byte stream, resynchronises after
garbage, and yields only frames whose CRC, version, type and payload length check out.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Iterator, Union

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER = struct.Struct("<BBHH")  # version, type, seq, length
HEADER_SIZE = 2 + HEADER.size
MAX_PAYLOAD = 256
N_ACTUATORS = 6
LENGTH_UNIT = 1e-4  #: 0.1 mm [m]
SPEED_UNIT = 1e-4  #: 0.1 mm/s [m/s]


class ProtocolError(ValueError):
    """A message that cannot be encoded (out of range, malformed)."""


class MsgType(IntEnum):
    HELLO_REQUEST = 0x01
    HELLO = 0x02
    SET_TARGETS = 0x10
    STOP = 0x11
    HEARTBEAT = 0x12
    STATE = 0x20
    ACK = 0x30
    NACK = 0x31


class Capability(IntEnum):
    IMU = 1 << 0
    FORCE = 1 << 1
    BATTERY = 1 << 2


class NackCode(IntEnum):
    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    OUT_OF_RANGE = 3
    FAULT_ACTIVE = 4
    BAD_VERSION = 5


class Fault(IntEnum):
    """Fault bits of STATE.faults: bits 0-5 are actuator A1..A6 stall/overcurrent."""
    WATCHDOG = 1 << 8
    LOW_BATTERY = 1 << 9
    ESTOP = 1 << 10


def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# ---- messages ------------------------------------------------------------------------------
@dataclass(frozen=True)
class HelloRequest:
    TYPE = MsgType.HELLO_REQUEST


@dataclass(frozen=True)
class Hello:
    TYPE = MsgType.HELLO
    firmware: tuple[int, int, int]
    capabilities: int
    n_actuators: int = N_ACTUATORS
    state_rate_hz: int = 50


@dataclass(frozen=True)
class SetTargets:
    """Targets for a subset of actuators: index (0..5) -> (length [m], speed [m/s])."""
    TYPE = MsgType.SET_TARGETS
    targets: dict[int, tuple[float, float]]


@dataclass(frozen=True)
class Stop:
    TYPE = MsgType.STOP


@dataclass(frozen=True)
class Heartbeat:
    TYPE = MsgType.HEARTBEAT


@dataclass(frozen=True)
class State:
    """Firmware state: lengths [m] of A1..A6, moving bit mask, faults, battery [V],
    accelerations [m/s^2] in the robot frame (None when the board has no IMU)."""
    TYPE = MsgType.STATE
    time_ms: int
    lengths: tuple[float, ...]
    moving: int
    faults: int
    battery: float
    accel: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Ack:
    TYPE = MsgType.ACK
    seq: int
    msg_type: int


@dataclass(frozen=True)
class Nack:
    TYPE = MsgType.NACK
    seq: int
    msg_type: int
    code: int


@dataclass(frozen=True)
class Invalid:
    """A frame with a good CRC whose version, type or payload breaks the spec: the
    receiver answers it with a NACK (``code``) instead of acting on it."""
    msg_type: int
    code: int
    reason: str


Message = Union[HelloRequest, Hello, SetTargets, Stop, Heartbeat, State, Ack, Nack]
G = 9.80665
_STATE = struct.Struct("<I6HBHHB3h")  # time, lengths, moving, faults, battery mV, imu flag, accel mg


def _u16(x: float, unit: float, what: str) -> int:
    v = int(round(x / unit))
    if not 0 <= v <= 0xFFFF:
        raise ProtocolError(f"{what} {x!r} does not fit the wire format")
    return v


def encode_payload(msg: Message) -> bytes:
    if isinstance(msg, (HelloRequest, Stop, Heartbeat)):
        return b""
    if isinstance(msg, Hello):
        return struct.pack("<3BHBB", *msg.firmware, msg.capabilities, msg.n_actuators,
                           msg.state_rate_hz)
    if isinstance(msg, SetTargets):
        mask = 0
        body = b""
        for i in sorted(msg.targets):
            if not 0 <= i < N_ACTUATORS:
                raise ProtocolError(f"actuator index {i} outside 0..5")
            mask |= 1 << i
            L, v = msg.targets[i]
            body += struct.pack("<HH", _u16(L, LENGTH_UNIT, "length"), _u16(v, SPEED_UNIT, "speed"))
        if not mask:
            raise ProtocolError("SET_TARGETS needs at least one actuator")
        return bytes([mask]) + body
    if isinstance(msg, State):
        acc = msg.accel or (0.0, 0.0, 0.0)
        mg = [max(-32768, min(32767, int(round(a / G * 1000)))) for a in acc]
        return _STATE.pack(msg.time_ms & 0xFFFFFFFF,
                           *[_u16(L, LENGTH_UNIT, "length") for L in msg.lengths], msg.moving,
                           msg.faults, _u16(msg.battery, 1e-3, "battery"),
                           1 if msg.accel is not None else 0, *mg)
    if isinstance(msg, Ack):
        return struct.pack("<HB", msg.seq, msg.msg_type)
    if isinstance(msg, Nack):
        return struct.pack("<HBB", msg.seq, msg.msg_type, msg.code)
    raise ProtocolError(f"cannot encode {msg!r}")


def encode(msg: Message, seq: int) -> bytes:
    """The complete frame for ``msg`` with sequence number ``seq`` (mod 65536)."""
    payload = encode_payload(msg)
    body = HEADER.pack(VERSION, int(msg.TYPE), seq & 0xFFFF, len(payload)) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


def decode_payload(mtype: int, p: bytes) -> Message:
    """Parse a payload; raises ProtocolError on a length or value that breaks the spec."""
    def need(n):
        if len(p) != n:
            raise ProtocolError(f"{MsgType(mtype).name} payload is {len(p)} bytes, expected {n}")

    t = MsgType(mtype)
    if t in (MsgType.HELLO_REQUEST, MsgType.STOP, MsgType.HEARTBEAT):
        need(0)
        return {MsgType.HELLO_REQUEST: HelloRequest, MsgType.STOP: Stop,
                MsgType.HEARTBEAT: Heartbeat}[t]()
    if t == MsgType.HELLO:
        need(7)
        a, b, c, caps, n, rate = struct.unpack("<3BHBB", p)
        return Hello((a, b, c), caps, n, rate)
    if t == MsgType.SET_TARGETS:
        if not p:
            raise ProtocolError("SET_TARGETS payload is empty")
        mask = p[0]
        if mask == 0 or mask >> N_ACTUATORS:
            raise ProtocolError(f"SET_TARGETS mask 0x{mask:02x} is invalid")
        idx = [i for i in range(N_ACTUATORS) if mask >> i & 1]
        need(1 + 4 * len(idx))
        targets = {}
        for k, i in enumerate(idx):
            L, v = struct.unpack_from("<HH", p, 1 + 4 * k)
            targets[i] = (L * LENGTH_UNIT, v * SPEED_UNIT)
        return SetTargets(targets)
    if t == MsgType.STATE:
        need(_STATE.size)
        f = _STATE.unpack(p)
        accel = tuple(x / 1000 * G for x in f[11:14]) if f[10] else None
        return State(f[0], tuple(x * LENGTH_UNIT for x in f[1:7]), f[7], f[8], f[9] * 1e-3, accel)
    if t == MsgType.ACK:
        need(3)
        return Ack(*struct.unpack("<HB", p))
    if t == MsgType.NACK:
        need(4)
        return Nack(*struct.unpack("<HBB", p))
    raise ProtocolError(f"unknown message type 0x{mtype:02x}")  # pragma: no cover


@dataclass
class Frame:
    seq: int
    message: Message


@dataclass
class Decoder:
    """Incremental decoder. ``feed(bytes)`` yields the valid frames found so far.

    Counters: ``crc_errors``, ``bad_frames`` (good CRC, bad version/type/payload),
    ``discarded`` (bytes skipped while hunting for a sync).
    """

    buf: bytearray = field(default_factory=bytearray)
    crc_errors: int = 0
    bad_frames: int = 0
    discarded: int = 0
    last_error: str = ""

    def feed(self, data: bytes) -> Iterator[Frame]:
        self.buf += data
        while True:
            i = self.buf.find(SYNC)
            if i < 0:
                keep = 1 if self.buf[-1:] == SYNC[:1] else 0
                self.discarded += len(self.buf) - keep
                del self.buf[:len(self.buf) - keep]
                return
            if i:
                self.discarded += i
                del self.buf[:i]
            if len(self.buf) < HEADER_SIZE:
                return
            ver, mtype, seq, length = HEADER.unpack_from(self.buf, 2)
            if length > MAX_PAYLOAD:
                self._skip("length field too large")
                continue
            total = HEADER_SIZE + length + 2
            if len(self.buf) < total:
                return
            body = bytes(self.buf[2:HEADER_SIZE + length])
            crc, = struct.unpack_from("<H", self.buf, HEADER_SIZE + length)
            if crc != crc16_ccitt_false(body):
                self.crc_errors += 1
                self._skip("CRC mismatch")
                continue
            payload = body[HEADER.size:]
            del self.buf[:total]
            if ver != VERSION:
                code, reason = NackCode.BAD_VERSION, f"protocol version {ver}, expected {VERSION}"
            elif mtype not in MsgType._value2member_map_:
                code, reason = NackCode.UNKNOWN_TYPE, f"unknown message type 0x{mtype:02x}"
            else:
                try:
                    yield Frame(seq, decode_payload(mtype, payload))
                    continue
                except ProtocolError as e:
                    code, reason = NackCode.BAD_LENGTH, str(e)
            self.bad_frames += 1
            self.last_error = reason
            yield Frame(seq, Invalid(mtype, int(code), reason))

    def _skip(self, why: str) -> None:
        """Drop the first sync byte and hunt again (the frame was not real)."""
        self.last_error = why
        self.discarded += 1
        del self.buf[:1]
