"""The C firmware core (src/tensegrity_hw/firmware, host build loaded with ctypes: see
tests/fwcore.py) against the same vectors and scenarios as the Python reference firmware.

* Every scenario of tests/test_hw_link_protocol.py and tests/test_hw.py that drives
  ``Firmware`` is run a second time with ``Firmware`` replaced by the C core, unchanged.
* The codec: the documented test vectors and replies, the CRC definition.
* Differential streams: the same random mix of frames, damaged frames, garbage, floods and
  pauses fed to both firmwares gives the same replies (message by message; STATE lengths to
  the wire's 0.1 mm).
* What only the C core has: the ESTOP input, stall detection from the position feedback,
  the low-battery flag, the PWM pulse the actuators get.
"""
from __future__ import annotations

import inspect
import os
import random
import shutil
import struct

import pytest

import fwcore
import hwtools
import test_hw
import test_hw_link_protocol
import test_protocol
from fwcore import CFirmware
from tensegrity_hw import protocol
from tensegrity_hw.firmware import Firmware

if shutil.which("cc") is None and shutil.which("gcc") is None:
    if os.environ.get("TENSEGRITY_REQUIRE_FIRMWARE") == "1":
        raise RuntimeError("no C compiler and TENSEGRITY_REQUIRE_FIRMWARE=1: "
                           "apt-get install gcc libc6-dev")
    pytest.skip("no C compiler for the host build of the firmware core: "
                "sudo apt-get install gcc libc6-dev", allow_module_level=True)

SCENARIO_MODULES = (test_hw_link_protocol, test_hw)


def firmware_scenarios():
    """(module, test function, kwargs) of every test in SCENARIO_MODULES that builds a
    ``Firmware()``, expanded over its own parametrize marks."""
    out = []
    for mod in SCENARIO_MODULES:
        for name, fn in sorted(vars(mod).items()):
            if not (name.startswith("test_") and inspect.isfunction(fn)):
                continue
            if "Firmware(" not in inspect.getsource(fn):
                continue
            cases = [{}]
            for mark in getattr(fn, "pytestmark", []):
                if mark.name != "parametrize":
                    continue
                names = [n.strip() for n in mark.args[0].split(",")]
                values = [v if len(names) > 1 else (v,) for v in mark.args[1]]
                cases = [{**c, **dict(zip(names, v, strict=True))} for c in cases for v in values]
            for k, kwargs in enumerate(cases):
                out.append(pytest.param(mod, fn, kwargs,
                                        id=f"{mod.__name__}::{name}" + (f"[{k}]" if kwargs else "")))
    return out


SCENARIOS = firmware_scenarios()


def test_the_scenarios_are_found():
    names = {p.values[1].__name__ for p in SCENARIOS}
    assert len(names) >= 15
    assert "test_every_documented_firmware_reply_is_what_the_reference_firmware_sends" in names
    assert "test_firmware_watchdog_stops_the_actuators_after_500_ms_of_silence" in names


@pytest.mark.parametrize("module, scenario, kwargs", SCENARIOS)
def test_the_c_core_passes_the_python_firmware_scenario(module, scenario, kwargs, monkeypatch):
    monkeypatch.setattr(module, "Firmware", CFirmware)
    try:
        scenario(**kwargs)
    except fwcore.NotInCCore as e:  # e.g. Firmware(imu=True): Python-emulator-only
        pytest.skip(str(e))


# ---- codec ------------------------------------------------------------------------------------
def test_the_c_crc_is_ccitt_false_by_its_definition():
    assert fwcore.crc16(b"123456789") == 0x29B1
    rng = random.Random(26)
    for n in (0, 1, 7, 35, 264):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert fwcore.crc16(data) == test_hw_link_protocol.bitwise_crc(data)


def c_encoding(msg, seq: int) -> bytes:
    """The C encoder's frame for a firmware-sent message, from its wire fields."""
    if isinstance(msg, protocol.Hello):
        payload = struct.pack("<3BHBB", *msg.firmware, msg.capabilities, msg.n_actuators,
                              msg.state_rate_hz)
    elif isinstance(msg, protocol.State):
        acc = msg.accel or (0.0, 0.0, 0.0)
        payload = fwcore.state_payload(
            msg.time_ms, tuple(round(L * 1e4) for L in msg.lengths), msg.moving, msg.faults,
            round(msg.battery * 1000), 1 if msg.accel else 0,
            tuple(round(a / protocol.G * 1000) for a in acc))
    elif isinstance(msg, protocol.Ack):
        payload = struct.pack("<HB", msg.seq, msg.msg_type)
    elif isinstance(msg, protocol.Nack):
        payload = struct.pack("<HBB", msg.seq, msg.msg_type, msg.code)
    elif isinstance(msg, protocol.SetTargets):
        payload = protocol.encode_payload(msg)  # a host type: the fields as the host sends them
    else:
        payload = b""
    return fwcore.encode(int(msg.TYPE), seq, payload)


@pytest.mark.parametrize("meaning", sorted(test_protocol.EXPECTED))
def test_the_c_codec_reproduces_every_documented_vector(meaning):
    frame = test_protocol.doc_vectors()[meaning]
    msg, seq = test_protocol.EXPECTED[meaning]
    assert c_encoding(msg, seq) == frame
    code, mtype, got_seq = fwcore.check_frame(frame)
    assert (mtype, got_seq) == (int(msg.TYPE), seq)
    # the firmware acts on the host's types and answers the others UNKNOWN_TYPE
    assert code == (0 if msg.TYPE in protocol.HOST_TYPES else protocol.NackCode.UNKNOWN_TYPE)


def test_a_damaged_vector_is_no_frame_for_the_c_decoder():
    frame = bytearray(test_protocol.doc_vectors()["STOP seq 3"])
    frame[5] ^= 0x01
    assert fwcore.check_frame(bytes(frame))[0] == -1


# ---- differential streams ---------------------------------------------------------------------
def random_host_frame(rng: random.Random, seq: int) -> bytes:
    raw = test_hw_link_protocol.raw
    kind = rng.random()
    if kind < 0.25:
        mask = rng.randrange(1, 64)
        return protocol.encode(protocol.SetTargets({i: (rng.randrange(1560, 2561) * 1e-4,
                                          rng.randrange(10, 141) * 1e-4)
                                      for i in range(6) if mask >> i & 1}), seq)
    if kind < 0.35:
        return protocol.encode(protocol.Stop(), seq)
    if kind < 0.55:
        return protocol.encode(protocol.Heartbeat(), seq)
    if kind < 0.6:
        return protocol.encode(protocol.HelloRequest(), seq)
    if kind < 0.7:  # values out of range, wrong masks, wrong lengths
        mask = rng.choice([0, 0x40, 0x80, 0x41, rng.randrange(256)])
        n = bin(mask & 0x3F).count("1") + rng.choice([0, 0, 1, -1])
        body = bytes([mask]) + b"".join(struct.pack("<HH", rng.choice([1559, 2000, 2561, 0]),
                                                    rng.choice([0, 1, 140, 141]))
                                        for _ in range(max(n, 0)))
        return raw(1, protocol.MsgType.SET_TARGETS, seq, body[:rng.choice([len(body), 0])])
    if kind < 0.8:  # other versions, firmware-only and unknown types, bad lengths
        return raw(rng.choice([1, 1, 2, 0]), rng.choice([0x02, 0x20, 0x30, 0x31, 0x7F, 0x11, 0x12]),
                   seq, bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 3, 28]))))
    frame = bytearray(protocol.encode(protocol.Heartbeat(), seq))  # damaged on the way
    frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
    return bytes(frame)


def same_reply(a: protocol.Frame, b: protocol.Frame) -> bool:
    if a.seq != b.seq or type(a.message) is not type(b.message):
        return False
    if isinstance(a.message, protocol.State):
        x, y = a.message, b.message
        return (x.time_ms, x.moving, x.faults, x.battery, x.accel) == \
            (y.time_ms, y.moving, y.faults, y.battery, y.accel) and \
            all(abs(p - q) < 1.01e-4 for p, q in zip(x.lengths, y.lengths, strict=True))
    return a.message == b.message


def run_both(rng: random.Random, steps: int):
    """Feeds one random session to both firmwares in lockstep; yields the step's replies."""
    py, c = Firmware(), CFirmware()
    dec_py, dec_c = protocol.Decoder(accept=protocol.FIRMWARE_TYPES), protocol.Decoder(accept=protocol.FIRMWARE_TYPES)
    seq = rng.randrange(65536)
    for _ in range(steps):
        r = rng.random()
        if r < 0.55:
            data = random_host_frame(rng, seq)
            if rng.random() < 0.3:  # a retry of the same frame
                data += data
            seq = (seq + 1) & 0xFFFF
        elif r < 0.65:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        elif r < 0.7:  # a partial frame, then the rest later (or never)
            f = random_host_frame(rng, seq)
            data = f[:rng.randrange(1, len(f))]
        else:
            data = b""
        out_py, out_c = py.receive(data), c.receive(data)
        dt_us = rng.choice([rng.randrange(1, 30000), rng.randrange(1, 30000),
                            rng.randrange(40000, 700000)])
        out_py += py.tick(dt_us / 1e6)
        out_c += c.tick(dt_us / 1e6)
        yield py, c, list(dec_py.feed(out_py)), list(dec_c.feed(out_c))


@pytest.mark.parametrize("seed", range(6))
def test_the_c_core_answers_a_random_session_as_the_python_firmware(seed):
    rng = random.Random(seed)
    replies = 0
    for py, c, a, b in run_both(rng, 600):
        assert len(a) == len(b), (a, b)
        for x, y in zip(a, b, strict=True):
            assert same_reply(x, y), (x, y)
        assert py.commands == c.commands
        assert py.faults == c.faults
        replies += len(a)
    assert replies > 300  # the sessions were not silent


@pytest.mark.parametrize("make", [Firmware, CFirmware], ids=["python", "c"])
def test_after_a_second_of_adversarial_line_and_a_pause_a_command_is_acked(make):
    # a sync and a length of 256 every 8 bytes (1 s at 115200 Bd): the last one holds the
    # decoder until the line has been silent for 50 ms
    line = (protocol.SYNC + struct.pack("<BBHH", 1, 0x12, 0, 256)) * (11520 // 8)
    fw = make()
    for i in range(0, len(line), 64):
        assert fw.receive(line[i:i + 64]) == b""
    if isinstance(fw, CFirmware):
        assert fw.decoder_counters["crc_errors"] > 1000
    fw.tick(0.06)
    assert hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 7))) == \
        [protocol.Ack(7, protocol.MsgType.SET_TARGETS)]


@pytest.mark.parametrize("make", [Firmware, CFirmware], ids=["python", "c"])
def test_state_comes_at_the_rate_the_hello_announces(make):
    # ticks of 1-7 ms (the Python emulator's loop: 5 ms; the board's: 1 ms) for 10 s
    fw = make()
    (hello,) = hwtools.frames(fw.receive(protocol.encode(protocol.HelloRequest(), 0)))
    rng = random.Random(3)
    n = 0
    while fw.now < 10.0:
        fw.receive(protocol.encode(protocol.Heartbeat(), 1))
        n += sum(isinstance(m, protocol.State) for m in hwtools.frames(fw.tick(rng.randrange(1, 8) / 1000)))
    assert abs(n - hello.state_rate_hz * 10) <= 1  # 500 in 10 s, not 20 ms + a tick apart


@pytest.mark.parametrize("make", [Firmware, CFirmware], ids=["python", "c"])
@pytest.mark.slow
def test_the_firmware_seq_wraps_from_65535_to_0(make):
    fw = make()
    d = protocol.Decoder()
    seqs = []
    for k in range(65537):
        for f in d.feed(fw.receive(protocol.encode(protocol.HelloRequest(), k))):
            seqs.append(f.seq)
    assert seqs[65534:] == [65534, 65535, 0]


@pytest.mark.parametrize("make", [Firmware, CFirmware], ids=["python", "c"])
def test_host_seqs_across_the_wrap_are_new_commands(make):
    fw = make()
    a = hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 65535)))
    b = hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({0: (0.22, 0.014)}), 0)))
    set_targets = protocol.MsgType.SET_TARGETS
    assert (a, b) == ([protocol.Ack(65535, set_targets)], [protocol.Ack(0, set_targets)])
    assert fw.commands == 2


@pytest.mark.parametrize("make", [Firmware, CFirmware], ids=["python", "c"])
def test_a_lost_ack_retry_is_acked_again_and_applied_once(make):
    fw = make()
    cmd = protocol.encode(protocol.SetTargets({2: (0.25, 0.014)}), 40)
    fw.receive(cmd)  # applied; its ACK is lost on the way back
    for _ in range(10):  # the host's heartbeats while it waits 100 ms for the ACK
        fw.receive(protocol.encode(protocol.Heartbeat(), 41))
        fw.tick(0.01)
    at = fw.lengths[2]
    assert hwtools.frames(fw.receive(cmd)) == [protocol.Ack(40, protocol.MsgType.SET_TARGETS)]
    assert fw.commands == 1 and at == pytest.approx(0.2014, abs=2e-6)  # not restarted


# ---- what only the C core models --------------------------------------------------------------
def hold_link(fw: CFirmware, seconds: float, dt: float = 0.01) -> list:
    """Heartbeats every ``dt`` for ``seconds``; the STATE messages sent meanwhile."""
    states = []
    for _ in range(round(seconds / dt)):
        fw.receive(protocol.encode(protocol.Heartbeat(), 1))
        states += [m for m in hwtools.frames(fw.tick(dt)) if isinstance(m, protocol.State)]
    return states


def test_the_pwm_pulse_is_1_ms_at_156_mm_and_2_ms_at_256_mm():
    fw = CFirmware()
    assert fw.pulses == [120960] * 6  # 200 mm: 1.44 ms of the 84 MHz timer
    fw.receive(protocol.encode(protocol.SetTargets({0: (0.156, 0.014), 1: (0.256, 0.014)}), 1))
    hold_link(fw, 4.0)
    assert fw.pulses[:2] == [84000, 168000]
    assert fw.lengths[:2] == [0.156, 0.256]


def test_pressing_the_estop_stops_a_moving_actuator_and_refuses_commands():
    fw = CFirmware()
    fw.receive(protocol.encode(protocol.SetTargets({3: (0.25, 0.014)}), 1))
    hold_link(fw, 0.5)
    fw.set_estop(True)
    s = hold_link(fw, 0.02)[-1]
    assert s.faults & protocol.Fault.ESTOP and s.moving == 0
    stopped = fw.lengths[3]
    assert stopped == pytest.approx(0.207, abs=2e-4)
    assert hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({3: (0.25, 0.014)}), 2))) == \
        [protocol.Nack(2, protocol.MsgType.SET_TARGETS, protocol.NackCode.FAULT_ACTIVE)]
    fw.set_estop(False)
    hold_link(fw, 0.5)
    assert not fw.faults & protocol.Fault.ESTOP and fw.lengths[3] == stopped  # released: still held
    assert hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({3: (0.25, 0.014)}), 3))) == \
        [protocol.Ack(3, protocol.MsgType.SET_TARGETS)]


def test_a_jammed_actuator_is_a_stall_fault_until_an_acked_stop():
    fw = CFirmware()
    fw.jam(4)
    fw.receive(protocol.encode(protocol.SetTargets({4: (0.25, 0.014), 5: (0.21, 0.014)}), 1))
    states = hold_link(fw, 0.6)
    # 2 mm of tracking error after ~143 ms, held for 250 ms: stalled at ~0.4 s
    first = next(k for k, s in enumerate(states) if s.faults & 0x10)
    assert 0.35 < states[first].time_ms / 1000 < 0.45
    assert states[-1].moving & 0x10 == 0 and states[-1].faults & 0x3F == 0x10
    assert fw.lengths[5] > 0.205  # the other actuator went on
    assert hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({4: (0.21, 0.014)}), 2))) == \
        [protocol.Nack(2, protocol.MsgType.SET_TARGETS, protocol.NackCode.FAULT_ACTIVE)]
    fw.jam(4, False)
    assert hwtools.frames(fw.receive(protocol.encode(protocol.Stop(), 3))) == [protocol.Ack(3, protocol.MsgType.STOP)]
    assert fw.faults & 0x3F == 0


def test_a_length_reading_off_the_stroke_faults_that_actuator_and_the_host_drops_it():
    fw = CFirmware()
    fw.receive(protocol.encode(protocol.SetTargets({0: (0.25, 0.014), 1: (0.25, 0.014)}), 1))
    hold_link(fw, 0.2)
    at = fw.lengths[1]
    fw.break_sensor(1)
    fw.receive(protocol.encode(protocol.Heartbeat(), 2))
    (f,) = [f for f in protocol.Decoder(accept=protocol.FIRMWARE_TYPES).feed(fw.tick(0.02))]
    assert isinstance(f.message, protocol.Invalid) and "A2 0.1 mm" in f.message.reason
    # held where it was commanded, not driven to an end of the stroke by the bad reading
    assert fw.faults & 0x3F == 0x02 and fw.targets[1] == pytest.approx(at, abs=3e-4)
    hold_link(fw, 0.5)
    assert fw.pulses[1] == fwcore_pulse(fw.targets[1])
    assert fw.lengths[0] > 0.2098  # A1 goes on
    fw.receive(protocol.encode(protocol.Stop(), 3))  # a STOP does not move it either
    hold_link(fw, 0.1)
    assert fw.faults & 0x3F == 0x02 and fw.targets[1] == pytest.approx(at, abs=3e-4)


def fwcore_pulse(length: float) -> int:
    """The PWM compare value of a length [m] (84 MHz timer: 1 ms at 156 mm, 2 ms at 256 mm)."""
    return 84000 + round((length - 0.156) * 84000 / 0.1)


def test_low_battery_is_flagged_with_hysteresis_and_refuses_nothing():
    fw = CFirmware()
    fw.set_battery(6.5)
    s = hold_link(fw, 0.02)[-1]
    assert s.faults & protocol.Fault.LOW_BATTERY and s.battery == pytest.approx(6.5)
    assert hwtools.frames(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 1))) == \
        [protocol.Ack(1, protocol.MsgType.SET_TARGETS)]
    fw.set_battery(6.7)  # inside the hysteresis band: still low
    assert hold_link(fw, 0.02)[0].faults & protocol.Fault.LOW_BATTERY
    fw.set_battery(6.9)
    assert not hold_link(fw, 0.02)[0].faults & protocol.Fault.LOW_BATTERY
