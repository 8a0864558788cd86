"""The STM32 protocol rules of docs/stm32_protocol.md that the codec and the reference
firmware must follow (issue 11, items 13-16): inter-byte timeout, sequence numbers, NACK
codes and precedence, watchdog, FAULT_ACTIVE, HELLO checks, STATE values, rounding, CRC.
Pure logic: no I/O, no clocks (the firmware runs on its own model time)."""
from __future__ import annotations

import binascii
import random
import struct
import time

import pytest

from hwtools import PROTOCOL_DOC, doc_block
from tensegrity_hw import protocol
from tensegrity_hw.firmware import Firmware

def raw(ver: int, mtype: int, seq: int, payload: bytes) -> bytes:
    """A frame with a good CRC and whatever header and payload (also invalid ones)."""
    body = struct.pack("<BBHH", ver, mtype, seq, len(payload)) + payload
    return protocol.SYNC + body + protocol.crc16_ccitt_false(body).to_bytes(2, "little")


def target(mm_tenths: int, speed_tenths: int = 140) -> bytes:
    return struct.pack("<HH", mm_tenths, speed_tenths)


def replies(data: bytes) -> list:
    return [f.message for f in protocol.Decoder().feed(data)]


def bitwise_crc(data: bytes) -> int:
    """CRC-16/CCITT-FALSE as the spec defines it, bit by bit (the reference)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# ---- 16: CRC ----------------------------------------------------------------------------------
def test_the_crc_is_the_standard_librarys_crc_hqx_and_matches_the_definition():
    rng = random.Random(16)
    for n in (0, 1, 7, 35, 264):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert protocol.crc16_ccitt_false(data) == bitwise_crc(data) == binascii.crc_hqx(data, 0xFFFF)


def test_an_adversarial_second_of_line_costs_the_decoder_little_cpu():
    # a sync and a length of 256 every 8 bytes: every 8 bytes a 264-byte CRC to check
    line = (protocol.SYNC + struct.pack("<BBHH", 1, 0x12, 0, 256)) * (11520 // 8)  # 1 s at 115200
    d = protocol.Decoder()
    cpu = time.process_time()
    for i in range(0, len(line), 64):
        list(d.feed(line[i:i + 64]))
    cpu = time.process_time() - cpu
    assert d.crc_errors > 1000  # the work was really done
    assert cpu < 0.05  # CPU seconds of this process (the bitwise CRC needed 0.25-0.9 s)


# ---- 13: inter-byte timeout -------------------------------------------------------------------
def test_a_partial_frame_is_abandoned_after_50_ms_of_silence():
    heartbeat = protocol.encode(protocol.Heartbeat(), 4)
    broken = bytearray(protocol.encode(protocol.Heartbeat(), 3))
    broken[6] = 250  # a corrupted length byte: the frame now "needs" 260 bytes
    d = protocol.Decoder()
    assert list(d.feed(bytes(broken), now=0.0)) == []
    got = list(d.feed(heartbeat, now=0.1))  # the next heartbeat, 100 ms later
    assert [(f.seq, f.message) for f in got] == [(4, protocol.Heartbeat())]
    assert d.timeouts == 1


def test_without_the_timeout_the_same_heartbeat_would_be_swallowed():
    broken = bytearray(protocol.encode(protocol.Heartbeat(), 3))
    broken[6] = 250
    d = protocol.Decoder()
    list(d.feed(bytes(broken), now=0.0))
    assert list(d.feed(protocol.encode(protocol.Heartbeat(), 4), now=0.04)) == []  # within 50 ms: waits


def test_a_frame_split_by_a_pause_shorter_than_the_timeout_is_kept():
    frame = protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 9)
    d = protocol.Decoder()
    assert list(d.feed(frame[:7], now=1.0)) == []
    (f,) = d.feed(frame[7:], now=1.049)
    assert f.seq == 9 and isinstance(f.message, protocol.SetTargets) and d.timeouts == 0


def test_the_firmware_acks_a_command_that_follows_a_corrupted_length():
    fw = Firmware()
    broken = bytearray(protocol.encode(protocol.Heartbeat(), 1))
    broken[6] = 200
    fw.receive(bytes(broken))
    fw.tick(0.06)
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 2))) == \
        [protocol.Ack(2, protocol.MsgType.SET_TARGETS)]


# ---- 14: sequence numbers ---------------------------------------------------------------------
def test_hello_request_resets_duplicate_detection():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 5))
    fw.receive(protocol.encode(protocol.HelloRequest(), 0))  # a restarted host, counting from 0 again
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.22, 0.014)}), 5))) == \
        [protocol.Ack(5, protocol.MsgType.SET_TARGETS)]
    assert fw.commands == 2 and fw.targets[0] == pytest.approx(0.22)


def test_a_duplicate_is_the_last_frame_of_that_type_not_the_last_frame():
    fw = Firmware()
    cmd = protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 5)
    fw.receive(cmd)
    fw.receive(protocol.encode(protocol.Heartbeat(), 6))  # heartbeats go out between a try and its retry
    assert replies(fw.receive(cmd)) == [protocol.Ack(5, protocol.MsgType.SET_TARGETS)]
    assert fw.commands == 1


def test_a_stop_with_the_seq_of_the_last_set_targets_is_not_a_duplicate():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.SetTargets({0: (0.25, 0.014)}), 5))
    fw.tick(0.5)
    assert replies(fw.receive(protocol.encode(protocol.Stop(), 5))) == [protocol.Ack(5, protocol.MsgType.STOP)]
    assert fw.targets[0] == fw.lengths[0] < 0.25  # it stopped


# ---- 15: NACK codes, precedence, replies ------------------------------------------------------
def test_every_documented_firmware_reply_is_what_the_reference_firmware_sends():
    lines = doc_block("firmware replies: meaning | host frame | reply")
    assert len(lines) >= 10
    for line in lines:
        meaning, frame, reply = (x.strip() for x in line.rsplit("|", 2))
        got = Firmware().receive(bytes.fromhex(frame))
        assert got == (b"" if reply == "-" else bytes.fromhex(reply)), meaning


@pytest.mark.parametrize("mask", [0x00, 0x40, 0x80, 0xC1])
def test_a_set_targets_mask_of_zero_or_with_bits_6_7_is_out_of_range(mask):
    n = bin(mask & 0x3F).count("1")
    (f,) = protocol.Decoder().feed(raw(1, protocol.MsgType.SET_TARGETS, 3, bytes([mask]) + target(2000) * n))
    assert isinstance(f.message, protocol.Invalid) and f.message.code == protocol.NackCode.OUT_OF_RANGE


@pytest.mark.parametrize("frame, code", [
    (raw(2, 0x7F, 1, b"\x00"), protocol.NackCode.BAD_VERSION),  # version beats type
    (raw(1, 0x7F, 1, b"\x00"), protocol.NackCode.UNKNOWN_TYPE),  # type beats length
    (raw(1, protocol.MsgType.SET_TARGETS, 1, b"\x03" + target(3000)), protocol.NackCode.BAD_LENGTH),  # > values
    (raw(1, protocol.MsgType.SET_TARGETS, 1, b"\x41" + target(3000)), protocol.NackCode.OUT_OF_RANGE),
], ids=["version>type", "type>length", "length>value", "value"])
def test_nack_precedence_is_version_type_length_value(frame, code):
    (r,) = replies(Firmware().receive(frame))
    assert r.code == code


def test_out_of_range_beats_fault_active():
    fw = Firmware()
    fw.faults |= protocol.Fault.ESTOP
    (r,) = replies(fw.receive(raw(1, protocol.MsgType.SET_TARGETS, 4, b"\x01" + target(3000))))
    assert r.code == protocol.NackCode.OUT_OF_RANGE


@pytest.mark.parametrize("msg", [protocol.State(0, (0.2,) * 6, 0, 0, 7.4), protocol.Ack(1, 0x10),
                                 protocol.Nack(1, 0x10, 3), protocol.Hello((1, 0, 0), 0)])
def test_a_firmware_only_type_sent_by_the_host_is_nacked_unknown_type(msg):
    assert replies(Firmware().receive(protocol.encode(msg, 8))) == \
        [protocol.Nack(8, int(msg.TYPE), protocol.NackCode.UNKNOWN_TYPE)]


def test_a_host_is_told_that_a_firmware_before_1_1_may_hide_watchdog_stops():
    assert replies(Firmware().receive(protocol.encode(protocol.HelloRequest(), 1)))[0].firmware == (1, 1, 0)
    assert protocol.hello_caveats(protocol.Hello((1, 1, 0), 0)) == []
    (caveat,) = protocol.hello_caveats(protocol.Hello((1, 0, 3), 0))  # ... a board flashed before is not
    assert caveat.startswith("firmware 1.0.3 clears WATCHDOG with the next heartbeat")
    assert protocol.check_hello(protocol.Hello((1, 0, 3), 0)) is None  # still compatible


def test_the_watchdog_is_armed_by_the_first_accepted_host_frame():
    fw = Firmware()
    fw.tick(2.0)  # no host yet: nothing to stop
    assert not fw.faults & protocol.Fault.WATCHDOG
    fw.receive(protocol.encode(protocol.HelloRequest(), 1))
    fw.tick(0.6)
    assert fw.faults & protocol.Fault.WATCHDOG


def test_nacked_frames_do_not_feed_the_watchdog():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.Heartbeat(), 0))  # a host is there: the watchdog is armed
    bad = raw(1, protocol.MsgType.SET_TARGETS, 1, b"\x01" + target(3000))
    for _ in range(60):  # 600 ms of nothing but rejected commands
        fw.receive(bad)
        fw.tick(0.01)
    assert fw.faults & protocol.Fault.WATCHDOG


def test_the_watchdog_bit_stays_set_while_its_hold_lasts_and_a_new_command_clears_it():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.Heartbeat(), 0))
    fw.tick(0.6)
    assert fw.faults & protocol.Fault.WATCHDOG
    fw.receive(protocol.encode(protocol.Heartbeat(), 1))  # the host is back: the watchdog is fed ...
    fw.tick(0.3)  # (less than its 500 ms: no second stop)
    # ... but the actuators still hold, and the bit says why, in every STATE until a command
    assert fw.faults & protocol.Fault.WATCHDOG
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 2))) == \
        [protocol.Ack(2, protocol.MsgType.SET_TARGETS)]
    assert not fw.faults & protocol.Fault.WATCHDOG
    fw.receive(protocol.encode(protocol.Heartbeat(), 3))
    fw.tick(0.4)  # fed by the heartbeat, the command runs on
    assert not fw.faults & protocol.Fault.WATCHDOG and fw.lengths[0] == pytest.approx(0.2 + 0.014 * 0.4)


def test_a_stop_also_ends_the_watchdog_hold_but_a_nacked_command_does_not():
    fw = Firmware()
    fw.receive(protocol.encode(protocol.Heartbeat(), 0))
    fw.tick(0.6)
    bad = raw(1, protocol.MsgType.SET_TARGETS, 1, b"\x01" + target(3000))  # out of range: NACKed
    assert isinstance(replies(fw.receive(bad))[0], protocol.Nack)
    assert fw.faults & protocol.Fault.WATCHDOG
    assert replies(fw.receive(protocol.encode(protocol.Stop(), 2))) == [protocol.Ack(2, protocol.MsgType.STOP)]
    assert not fw.faults & protocol.Fault.WATCHDOG


def test_a_retry_of_a_command_applied_before_the_watchdog_stop_does_not_end_the_hold():
    fw = Firmware()
    cmd = protocol.encode(protocol.SetTargets({0: (0.25, 0.014)}), 5)
    assert replies(fw.receive(cmd)) == [protocol.Ack(5, protocol.MsgType.SET_TARGETS)]
    fw.tick(0.6)  # silence: the watchdog holds A1 on its way
    held = fw.lengths[0]
    assert fw.faults & protocol.Fault.WATCHDOG and fw.targets[0] == held
    assert replies(fw.receive(cmd)) == [protocol.Ack(5, protocol.MsgType.SET_TARGETS)]  # answered again ...
    fw.tick(0.2)
    assert fw.faults & protocol.Fault.WATCHDOG and fw.lengths[0] == held  # ... not applied again


def test_estop_refuses_set_targets_with_fault_active_but_stop_is_acked():
    fw = Firmware()
    fw.faults |= protocol.Fault.ESTOP
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 1))) == \
        [protocol.Nack(1, protocol.MsgType.SET_TARGETS, protocol.NackCode.FAULT_ACTIVE)]
    assert replies(fw.receive(protocol.encode(protocol.Stop(), 2))) == [protocol.Ack(2, protocol.MsgType.STOP)]
    assert fw.targets == [0.2] * 6


def test_a_stall_refuses_only_that_actuator_until_a_stop_clears_it():
    fw = Firmware()
    fw.faults |= 1 << 0  # A1 stalled
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({1: (0.21, 0.014)}), 1))) == \
        [protocol.Ack(1, protocol.MsgType.SET_TARGETS)]
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 2))) == \
        [protocol.Nack(2, protocol.MsgType.SET_TARGETS, protocol.NackCode.FAULT_ACTIVE)]
    fw.receive(protocol.encode(protocol.Stop(), 3))
    assert replies(fw.receive(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 4))) == \
        [protocol.Ack(4, protocol.MsgType.SET_TARGETS)]


# ---- 15: HELLO and STATE values ---------------------------------------------------------------
@pytest.mark.parametrize("hello, why", [
    (protocol.Hello((2, 0, 0), 0), "major version 2"),
    (protocol.Hello((1, 0, 0), 0, n_actuators=5), "5 actuators"),
    (protocol.Hello((1, 0, 0), 0, state_rate_hz=10), "10 Hz"),
])
def test_the_host_refuses_an_incompatible_hello(hello, why):
    assert why in protocol.check_hello(hello)


def test_the_host_accepts_a_newer_minor_version_and_unknown_capabilities():
    assert protocol.check_hello(protocol.Hello((1, 7, 3), 0xFFFF)) is None


def test_a_six_byte_hello_is_a_bad_frame():
    (f,) = protocol.Decoder().feed(raw(1, protocol.MsgType.HELLO, 1, bytes([1, 0, 0, 5, 0, 6])))
    assert isinstance(f.message, protocol.Invalid) and f.message.code == protocol.NackCode.BAD_LENGTH


def state_payload(lengths=(2000,) * 6, moving=0, faults=0, imu=0) -> bytes:
    return struct.pack("<I6HBHHB3h", 1000, *lengths, moving, faults, 7400, imu, 0, 0, 0)


@pytest.mark.parametrize("payload, what", [
    (state_payload(moving=0x40), "moving"),
    (state_payload(faults=0x0800), "reserved"),
    (state_payload(faults=0x0040), "reserved"),
    (state_payload(imu=2), "IMU flag"),
    (state_payload(lengths=(0,) + (2000,) * 5), "A1 0.0 mm"),
    (state_payload(lengths=(2000,) * 5 + (0xFFFF,)), "A6 6553.5 mm"),
])
def test_a_state_that_breaks_the_value_rules_is_refused_with_the_reason(payload, what):
    (f,) = protocol.Decoder().feed(raw(1, protocol.MsgType.STATE, 1, payload))
    assert isinstance(f.message, protocol.Invalid) and what in f.message.reason


def test_a_state_at_the_edges_of_the_plausible_range_is_accepted():
    (f,) = protocol.Decoder().feed(raw(1, protocol.MsgType.STATE, 1, state_payload(
        lengths=(1500, 2620, 1560, 2560, 2000, 2000), moving=0x3F, faults=0x073F, imu=1)))
    assert isinstance(f.message, protocol.State)


# ---- 15: rounding -----------------------------------------------------------------------------
def test_the_documented_rounding_table():
    lines = doc_block("rounding: metres | wire")
    assert len(lines) >= 5
    for line in lines:
        metres, wire = (x.strip() for x in line.rsplit("|", 1))
        assert protocol.to_wire(float(metres), protocol.PER_LENGTH_UNIT) == int(wire), metres


def test_a_half_rounds_up_on_the_wire():
    frame = protocol.encode(protocol.SetTargets({0: (0.20005, 0.01405)}), 0)
    assert frame[9:13] == struct.pack("<HH", 2001, 141)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -0.001, 6.6])
def test_a_value_that_does_not_fit_is_an_encoding_error(bad):
    with pytest.raises(protocol.ProtocolError):
        protocol.encode(protocol.SetTargets({0: (bad, 0.014)}), 0)


def test_a_pipe_in_a_vector_meaning_is_part_of_the_meaning():
    text = PROTOCOL_DOC.read_text()
    assert "last** `|`" in text
    meanings = [line.rsplit("|", 1)[0] for line in doc_block("test vectors: meaning | hex")]
    assert any("IMU|BATTERY" in m for m in meanings)
