"""The STM32 serial protocol (see docs/stm32_protocol.md): a pure codec, no I/O.

Frame (all multi-byte fields little-endian)::

    0xA5 0x5A | version u8 | type u8 | seq u16 | length u16 | payload[length] | crc u16

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over
version..payload. :class:`Decoder` accepts any byte stream, resynchronises after
garbage, abandons a partial frame after :data:`INTER_BYTE_TIMEOUT` of silence, and yields
only frames whose CRC, version, type and payload check out (the others become
:class:`Invalid`, carrying the NACK code the spec assigns, in its precedence order).
"""
from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Iterator, Union

from tensegrity_msgs_py.parameters import STANDARD_GRAVITY

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER = struct.Struct("<BBHH")  # version, type, seq, length
HEADER_SIZE = 2 + HEADER.size
MAX_PAYLOAD = 256
N_ACTUATORS = 6
LENGTH_UNIT = 1e-4  #: 0.1 mm [m]
SPEED_UNIT = 1e-4  #: 0.1 mm/s [m/s]
PER_LENGTH_UNIT = 10_000.0  #: wire units per metre (and per m/s for speeds)
PER_VOLT = 1_000.0  #: mV per V
#: A receiver holding a partial frame abandons it after this much silence [s] (spec: Framing).
INTER_BYTE_TIMEOUT = 0.05
FIRMWARE_MAJOR = 1  #: the HELLO major version this host speaks
MIN_STATE_RATE_HZ = 20
#: Plausible STATE lengths [m]: the 156-256 mm stroke +- 6 mm; outside is a sensor failure.
STATE_LENGTH_RANGE = (0.150, 0.262)
MOVING_RESERVED = 0xC0  #: bits 6-7 of STATE.moving
FAULTS_RESERVED = 0xF8C0  #: bits 6-7 and 11-15 of STATE.faults


class ProtocolError(ValueError):
    """A message that cannot be encoded, or a payload that breaks the spec; ``code`` is
    the NACK code a firmware answers it with."""

    def __init__(self, message: str, code: int = 2):  # 2 = NackCode.BAD_LENGTH
        super().__init__(message)
        self.code = int(code)


class MsgType(IntEnum):
    HELLO_REQUEST = 0x01
    HELLO = 0x02
    SET_TARGETS = 0x10
    STOP = 0x11
    HEARTBEAT = 0x12
    STATE = 0x20
    ACK = 0x30
    NACK = 0x31


#: Types a host sends (the firmware answers any other type with NACK UNKNOWN_TYPE) and
#: types the firmware sends (a host ignores any other type).
HOST_TYPES = frozenset({MsgType.HELLO_REQUEST, MsgType.SET_TARGETS, MsgType.STOP,
                        MsgType.HEARTBEAT})
FIRMWARE_TYPES = frozenset({MsgType.HELLO, MsgType.STATE, MsgType.ACK, MsgType.NACK})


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
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0): the
    standard library's ``binascii.crc_hqx`` with initial value 0xFFFF (C speed)."""
    return binascii.crc_hqx(data, 0xFFFF)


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
G = STANDARD_GRAVITY
_STATE = struct.Struct("<I6HBHHB3h")  # time, lengths, moving, faults, battery mV, imu flag, accel mg


def to_wire(x: float, per_unit: float, what: str = "value") -> int:
    """SI value -> u16 wire units: the nearest integer to ``x * per_unit`` (a binary64
    product), an exact half rounding up; a value that does not fit is an error, never
    saturated or wrapped."""
    if not math.isfinite(x):
        raise ProtocolError(f"{what} {x!r} is not a finite number", 3)
    v = math.floor(x * per_unit + 0.5)
    if not 0 <= v <= 0xFFFF:
        raise ProtocolError(f"{what} {x!r} does not fit the wire format", 3)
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
            body += struct.pack("<HH", to_wire(L, PER_LENGTH_UNIT, "length"),
                                       to_wire(v, PER_LENGTH_UNIT, "speed"))
        if not mask:
            raise ProtocolError("SET_TARGETS needs at least one actuator")
        return bytes([mask]) + body
    if isinstance(msg, State):
        acc = msg.accel or (0.0, 0.0, 0.0)
        mg = [max(-32768, min(32767, int(round(a / G * 1000)))) for a in acc]
        return _STATE.pack(msg.time_ms & 0xFFFFFFFF,
                           *[to_wire(L, PER_LENGTH_UNIT, "length") for L in msg.lengths],
                           msg.moving,
                           msg.faults, to_wire(msg.battery, PER_VOLT, "battery"),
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
    """Parse a payload; raises ProtocolError (with the NACK code: BAD_LENGTH before
    OUT_OF_RANGE) on a length or value that breaks the spec."""
    def need(n):
        if len(p) != n:
            raise ProtocolError(f"{MsgType(mtype).name} payload is {len(p)} bytes, expected {n}",
                                NackCode.BAD_LENGTH)

    t = MsgType(mtype)
    if t in (MsgType.HELLO_REQUEST, MsgType.STOP, MsgType.HEARTBEAT):
        need(0)
        empty: dict[MsgType, type[HelloRequest] | type[Stop] | type[Heartbeat]] = {
            MsgType.HELLO_REQUEST: HelloRequest, MsgType.STOP: Stop,
            MsgType.HEARTBEAT: Heartbeat}
        return empty[t]()
    if t == MsgType.HELLO:
        need(7)
        a, b, c, caps, n, rate = struct.unpack("<3BHBB", p)
        return Hello((a, b, c), caps, n, rate)
    if t == MsgType.SET_TARGETS:
        if not p:
            raise ProtocolError("SET_TARGETS payload is empty", NackCode.BAD_LENGTH)
        mask = p[0]
        idx = [i for i in range(N_ACTUATORS) if mask >> i & 1]
        need(1 + 4 * len(idx))  # bits 6-7 do not count towards the length
        if not idx or mask >> N_ACTUATORS:
            raise ProtocolError(f"SET_TARGETS mask 0x{mask:02x}: use bits 0-5, at least one",
                                NackCode.OUT_OF_RANGE)
        targets = {}
        for k, i in enumerate(idx):
            L, v = struct.unpack_from("<HH", p, 1 + 4 * k)
            targets[i] = (L * LENGTH_UNIT, v * SPEED_UNIT)
        return SetTargets(targets)
    if t == MsgType.STATE:
        need(_STATE.size)
        f = _STATE.unpack(p)
        _check_state_fields(f)
        accel = tuple(x / 1000 * G for x in f[11:14]) if f[10] else None
        return State(f[0], tuple(x * LENGTH_UNIT for x in f[1:7]), f[7], f[8], f[9] * 1e-3, accel)
    if t == MsgType.ACK:
        need(3)
        return Ack(*struct.unpack("<HB", p))
    if t == MsgType.NACK:
        need(4)
        return Nack(*struct.unpack("<HBB", p))
    raise ProtocolError(f"unknown message type 0x{mtype:02x}")  # pragma: no cover


def _check_state_fields(f: tuple) -> None:
    bad = NackCode.OUT_OF_RANGE
    if f[7] & MOVING_RESERVED:
        raise ProtocolError(f"STATE moving mask 0x{f[7]:02x} sets reserved bits 6-7", bad)
    if f[8] & FAULTS_RESERVED:
        raise ProtocolError(f"STATE faults 0x{f[8]:04x} set reserved bits "
                            f"0x{f[8] & FAULTS_RESERVED:04x}", bad)
    if f[10] not in (0, 1):
        raise ProtocolError(f"STATE IMU flag {f[10]} is neither 0 nor 1", bad)
    lo, hi = (round(x * PER_LENGTH_UNIT) for x in STATE_LENGTH_RANGE)
    for i, n in enumerate(f[1:7]):
        if not lo <= n <= hi:
            raise ProtocolError(f"STATE length of A{i + 1} {n / 10:.1f} mm is outside "
                                f"{lo / 10:.1f}..{hi / 10:.1f} mm (sensor failure)", bad)


def check_hello(h: Hello) -> str | None:
    """Why a host must refuse this firmware, or None if it is compatible."""
    if h.firmware[0] != FIRMWARE_MAJOR:
        return (f"firmware major version {h.firmware[0]} is not supported "
                f"(this host speaks {FIRMWARE_MAJOR}.x)")
    if h.n_actuators != N_ACTUATORS:
        return f"firmware reports {h.n_actuators} actuators, the robot has {N_ACTUATORS}"
    if h.state_rate_hz < MIN_STATE_RATE_HZ:
        return f"firmware STATE rate {h.state_rate_hz} Hz is below {MIN_STATE_RATE_HZ} Hz"
    return None


def hello_identity(h: Hello) -> str:
    """The robot as its HELLO announces it (version, capabilities, actuators, STATE rate):
    what a host compares after a reconnect to tell the same robot from another one. The
    protocol carries no board serial number: two boards flashed alike read the same."""
    return (f"firmware {'.'.join(map(str, h.firmware))}, capabilities 0x{h.capabilities:04x}, "
            f"{h.n_actuators} actuators, STATE {h.state_rate_hz} Hz")


#: The first firmware version whose WATCHDOG bit stays set while its hold lasts (until
#: the next applied command): before it, the bit cleared with the next heartbeat, usually
#: before a STATE showed it, so a host could not count watchdog stops.
WATCHDOG_LATCHED_SINCE = (1, 1)


def hello_caveats(h: Hello) -> list[str]:
    """What a host cannot rely on with this (compatible) firmware, for its log."""
    out = []
    if tuple(h.firmware[:2]) < WATCHDOG_LATCHED_SINCE:
        out.append(f"firmware {'.'.join(map(str, h.firmware))} clears WATCHDOG with the next "
                   "heartbeat: a watchdog stop may go unseen, and a trial it interrupted "
                   "uncounted as such (update to >= "
                   f"{'.'.join(map(str, WATCHDOG_LATCHED_SINCE))})")
    return out


def split_frames(data: bytes) -> list[bytes]:
    """A concatenation of well-formed frames (as an encoder produced it) -> the frames."""
    out, i = [], 0
    while i + HEADER_SIZE <= len(data):
        length = HEADER.unpack_from(data, i + 2)[3]
        out.append(data[i:i + HEADER_SIZE + length + 2])
        i += HEADER_SIZE + length + 2
    return out


def frame_type(frame: bytes) -> int:
    return frame[3]


@dataclass
class Frame:
    """A decoded frame: its sequence number and its message, or :class:`Invalid` for a
    good-CRC frame the receiver answers with a NACK."""
    seq: int
    message: Message | Invalid


@dataclass
class Decoder:
    """Incremental decoder. ``feed(bytes, now)`` yields the frames found so far.

    ``accept``: the message types this receiver takes (a firmware: :data:`HOST_TYPES`, a
    host: :data:`FIRMWARE_TYPES`); a good-CRC frame of another type is
    :class:`Invalid` (UNKNOWN_TYPE). ``now`` (monotonic seconds of the bytes' arrival)
    enables the inter-byte timeout: a partial frame followed by more than
    ``inter_byte_timeout`` of silence is abandoned (its first sync byte dropped, the
    bytes after it scanned again) before the new bytes are looked at.

    Counters: ``crc_errors``, ``bad_frames`` (good CRC, bad version/type/payload),
    ``discarded`` (bytes skipped while hunting for a sync), ``timeouts`` (partial frames
    abandoned after silence).
    """

    accept: frozenset | None = None
    inter_byte_timeout: float = INTER_BYTE_TIMEOUT
    buf: bytearray = field(default_factory=bytearray)
    crc_errors: int = 0
    bad_frames: int = 0
    discarded: int = 0
    timeouts: int = 0
    _last_rx: float | None = None

    def feed(self, data: bytes, now: float | None = None) -> Iterator[Frame]:
        if now is not None:
            if (self.buf and self._last_rx is not None
                    and now - self._last_rx > self.inter_byte_timeout):
                yield from self._scan(stale=True)
            if data:
                self._last_rx = now
        self.buf += data
        yield from self._scan(stale=False)

    def ready(self, now: float) -> None:
        """The reader is ready for more bytes at ``now`` (it has handled what it read):
        silence on the line counts from here, so the time the reader spent on a large
        read (a STATE flood) is not mistaken for a pause inside a frame."""
        if self._last_rx is not None and now > self._last_rx:
            self._last_rx = now

    def _scan(self, stale: bool) -> Iterator[Frame]:
        while True:
            i = self.buf.find(SYNC)
            if i < 0:
                keep = 1 if not stale and self.buf[-1:] == SYNC[:1] else 0
                self.discarded += len(self.buf) - keep
                del self.buf[:len(self.buf) - keep]
                return
            if i:
                self.discarded += i
                del self.buf[:i]
            if len(self.buf) < HEADER_SIZE:
                if stale:
                    self._expire()
                    continue
                return
            ver, mtype, seq, length = HEADER.unpack_from(self.buf, 2)
            if length > MAX_PAYLOAD:
                self._skip()  # the length field is too large
                continue
            total = HEADER_SIZE + length + 2
            if len(self.buf) < total:
                if stale:
                    self._expire()
                    continue
                return
            body = bytes(self.buf[2:HEADER_SIZE + length])
            crc, = struct.unpack_from("<H", self.buf, HEADER_SIZE + length)
            if crc != crc16_ccitt_false(body):
                self.crc_errors += 1
                self._skip()
                continue
            payload = body[HEADER.size:]
            del self.buf[:total]
            # NACK precedence: BAD_VERSION, UNKNOWN_TYPE, BAD_LENGTH, OUT_OF_RANGE
            code: int  # a NackCode, or the int code of a ProtocolError
            if ver != VERSION:
                code, reason = NackCode.BAD_VERSION, f"protocol version {ver}, expected {VERSION}"
            elif mtype not in MsgType._value2member_map_:
                code, reason = NackCode.UNKNOWN_TYPE, f"unknown message type 0x{mtype:02x}"
            elif self.accept is not None and mtype not in self.accept:
                code, reason = (NackCode.UNKNOWN_TYPE,
                                f"{MsgType(mtype).name} is not sent in this direction")
            else:
                try:
                    yield Frame(seq, decode_payload(mtype, payload))
                    continue
                except ProtocolError as e:
                    code, reason = e.code, str(e)
            self.bad_frames += 1
            yield Frame(seq, Invalid(mtype, int(code), reason))

    def _expire(self) -> None:
        self.timeouts += 1
        self._skip()  # a partial frame abandoned after inter_byte_timeout of silence

    def _skip(self) -> None:
        """Drop the first sync byte and hunt again (the frame was not real)."""
        self.discarded += 1
        del self.buf[:1]
