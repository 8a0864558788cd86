"""The STM32 protocol codec: documented test vectors, fuzzing, resynchronisation."""
from __future__ import annotations

import random
from pathlib import Path

import pytest

from tensegrity_hw import protocol

DOC = Path(__file__).resolve().parents[1] / "docs" / "stm32_protocol.md"

EXPECTED = {
    "HELLO_REQUEST, seq 0": (protocol.HelloRequest(), 0),
    "HELLO fw 1.2.3, caps IMU|BATTERY, 6 actuators, 50 Hz, seq 1":
        (protocol.Hello((1, 2, 3), protocol.Capability.IMU | protocol.Capability.BATTERY, 6, 50), 1),
    "SET_TARGETS seq 2: A1 -> 256.0 mm at 14.0 mm/s, A4 -> 156.0 mm at 14.0 mm/s":
        (protocol.SetTargets({0: (0.256, 0.014), 3: (0.156, 0.014)}), 2),
    "STOP seq 3": (protocol.Stop(), 3),
    "HEARTBEAT seq 4": (protocol.Heartbeat(), 4),
    "STATE seq 5: t=1000 ms, lengths 200.0 mm x6, none moving, no faults, 7.400 V, no IMU":
        (protocol.State(1000, (0.2,) * 6, 0, 0, 7.4, None), 5),
    "STATE seq 6: t=2500 ms, A1 212.3 mm moving, others 200.0, faults WATCHDOG, 7.212 V, "
    "accel (0, 0, +1 g)": (protocol.State(2500, (0.2123, 0.2, 0.2, 0.2, 0.2, 0.2), 1, protocol.Fault.WATCHDOG,
                                   7.212, (0.0, 0.0, 9.80665)), 6),
    "ACK seq 7 of seq 2 (SET_TARGETS)": (protocol.Ack(2, protocol.MsgType.SET_TARGETS), 7),
    "NACK seq 8 of seq 9 (SET_TARGETS): OUT_OF_RANGE":
        (protocol.Nack(9, protocol.MsgType.SET_TARGETS, protocol.NackCode.OUT_OF_RANGE), 8),
}


def doc_vectors() -> dict[str, bytes]:
    text = DOC.read_text().split("<!-- test vectors: meaning | hex -->", 1)[1]
    block = text.split("```", 2)[1]
    out = {}
    for line in block.strip().splitlines():
        meaning, hexes = line.rsplit("|", 1)
        out[meaning.strip()] = bytes.fromhex(hexes.strip())
    return out


def approx_equal(a: protocol.Message, b: protocol.Message) -> bool:
    """Decoded values equal to the wire resolution (0.1 mm, 0.1 mm/s, 1 mV, 1 mg)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, protocol.State):
        return (a.time_ms == b.time_ms and a.moving == b.moving and a.faults == b.faults
                and all(abs(x - y) < 5e-5 for x, y in zip(a.lengths, b.lengths, strict=True))
                and abs(a.battery - b.battery) < 5e-4
                and (a.accel is None) == (b.accel is None)
                and (a.accel is None or all(abs(x - y) < 0.01 for x, y in zip(a.accel, b.accel, strict=True))))
    if isinstance(a, protocol.SetTargets):
        return a.targets.keys() == b.targets.keys() and all(
            abs(a.targets[k][0] - b.targets[k][0]) < 5e-5 and abs(a.targets[k][1] - b.targets[k][1]) < 5e-5
            for k in a.targets)
    return a == b


def test_crc_is_ccitt_false():
    assert protocol.crc16_ccitt_false(b"123456789") == 0x29B1


def test_the_document_lists_every_expected_vector():
    assert set(doc_vectors()) == set(EXPECTED)


@pytest.mark.parametrize("meaning", sorted(EXPECTED))
def test_documented_vector_encodes_and_decodes(meaning):
    frame = doc_vectors()[meaning]
    msg, seq = EXPECTED[meaning]
    assert protocol.encode(msg, seq) == frame
    decoded = list(protocol.Decoder().feed(frame))
    assert len(decoded) == 1 and decoded[0].seq == seq
    assert approx_equal(decoded[0].message, msg)


def test_frames_split_across_reads_are_reassembled():
    stream = b"".join(doc_vectors().values())
    d = protocol.Decoder()
    got = []
    for i in range(len(stream)):
        got += list(d.feed(stream[i:i + 1]))
    assert len(got) == len(EXPECTED)


def test_random_bytes_never_crash_and_rarely_make_a_frame():
    rng = random.Random(1)
    d = protocol.Decoder()
    frames = []
    for _ in range(200):
        frames += list(d.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))))
    # a valid frame needs the sync, a length <= 256 and a matching 16-bit CRC
    assert len(frames) <= 2


def test_mutated_frames_are_never_decoded_as_something_else():
    rng = random.Random(2)
    vectors = list(doc_vectors().values())
    for _ in range(3000):
        good = bytearray(rng.choice(vectors))
        bad = bytearray(good)
        for _ in range(rng.randrange(1, 4)):
            bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
        if bad == good:
            continue
        for frame in protocol.Decoder().feed(bytes(bad)):
            # whatever survives must be a frame that is byte-identical once re-encoded
            if not isinstance(frame.message, protocol.Invalid):
                assert protocol.encode(frame.message, frame.seq) in bytes(bad)


def test_decoder_resynchronises_after_garbage():
    rng = random.Random(3)
    vectors = list(doc_vectors().values())
    stream = b""
    for v in vectors:
        stream += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 30))) + v
    d = protocol.Decoder()
    got = [f.seq for f in d.feed(stream) if not isinstance(f.message, protocol.Invalid)]
    assert got == list(range(len(vectors)))
    assert d.discarded > 0


def test_a_corrupted_frame_costs_only_itself():
    v = doc_vectors()
    bad = bytearray(v["STOP seq 3"])
    bad[-1] ^= 0xFF
    d = protocol.Decoder()
    got = list(d.feed(bytes(bad) + v["HEARTBEAT seq 4"]))
    assert [type(f.message) for f in got] == [protocol.Heartbeat] and d.crc_errors == 1


def test_good_crc_with_unknown_type_becomes_a_nack_candidate():
    body = protocol.HEADER.pack(protocol.VERSION, 0x7F, 9, 0)
    frame = protocol.SYNC + body + protocol.crc16_ccitt_false(body).to_bytes(2, "little")
    (f,) = protocol.Decoder().feed(frame)
    assert isinstance(f.message, protocol.Invalid) and f.message.code == protocol.NackCode.UNKNOWN_TYPE


def test_out_of_range_values_cannot_be_encoded():
    with pytest.raises(protocol.ProtocolError):
        protocol.encode(protocol.SetTargets({0: (7.0, 0.014)}), 0)
    with pytest.raises(protocol.ProtocolError):
        protocol.encode(protocol.SetTargets({}), 0)
