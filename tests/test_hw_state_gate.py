"""hw_node and misbehaving firmware STATE (issue 21, item 11): a STATE whose time runs
backwards (the firmware restarted without the link dropping) is reported -- logged,
counted, on /diagnostics -- and a STATE flood is not republished frame for frame (the
``max_state_rate`` cap, 100 Hz by default, twice the documented 50 Hz; dropped frames
counted). The ROS tests drive a real hw_node process over TCP (pyserial socket://) from a
firmware written here with the project's protocol encoder, frame by frame.

No test asserts a duration: waits are generous upper bounds on events that must happen.
"""
from __future__ import annotations

import socket
import threading
import time

import pytest

from hwtools import Output, latest, start_hw_node, values
from simclient import SimClient, stop_process
from tensegrity_hw import protocol
from tensegrity_hw.firmware import Firmware
from tensegrity_hw.state_gate import StateGate
from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH


# ---- the gate (no I/O) -------------------------------------------------------------------------
def test_a_state_whose_time_runs_backwards_is_a_firmware_restart():
    g = StateGate()
    assert g.admit(12_340, 0.0).restart is None
    assert g.admit(12_360, 0.02).restart is None
    v = g.admit(20, 0.04)
    assert v.publish and v.restart is not None
    assert "firmware time ran backwards from 12.360 s to 0.020 s" in v.restart
    assert "restarted without the link dropping" in v.restart
    assert g.time_backwards == 1
    assert g.admit(40, 0.06).restart is None  # counting again from there


def test_the_u32_wrap_of_the_firmware_clock_is_not_a_restart():
    g = StateGate()
    g.admit((1 << 32) - 10, 0.0)
    assert g.admit(10, 0.02).restart is None
    assert g.admit(10, 0.04).restart is None  # the same time twice: not backwards either
    assert g.time_backwards == 0


def test_the_documented_rate_passes_whole_and_a_flood_is_capped_and_counted():
    g = StateGate(max_rate=100.0, burst=10)
    for k in range(500):  # 10 s at the documented 50 Hz
        assert g.admit(k * 20, k * 0.02).publish
    assert g.dropped == 0
    flood = StateGate(max_rate=100.0, burst=10)
    n = 20_000  # 20 kHz for 1 s
    passed = sum(flood.admit(k, k / n).publish for k in range(n))
    assert passed <= 100 + 10 + 1
    assert passed >= 100
    assert flood.dropped == n - passed and flood.received == n
    assert values_add_up(flood)


def values_add_up(g: StateGate) -> bool:
    v = g.values()
    return (int(v["states_received"]) == int(v["states_republished"])
            + int(v["states_dropped_by_rate_cap"]))


def test_a_burst_after_a_pause_passes_up_to_the_burst_size():
    g = StateGate(max_rate=100.0, burst=10)
    g.admit(0, 0.0)
    passed = sum(g.admit(k, 1.0).publish for k in range(1, 30))  # 29 frames bunched
    assert passed == 10


# ---- the reader's own time is not line silence (a large read under a flood) --------------------
def test_the_time_spent_handling_a_large_read_is_not_a_pause_inside_a_frame():
    """A flood read in one 64 KiB chunk ends inside a frame; handling the chunk's ~2000
    frames takes the reader longer than the 50 ms inter-byte timeout. The rest of the frame
    was waiting all along: it must complete the frame, not be taken as the end of a
    silence (before, one frame per such read was abandoned: 20048 of 20050 decoded)."""
    state = protocol.encode(protocol.State(7, (ACTUATOR_REST_LENGTH,) * 6, 0, 0, 7.4), 3)
    d = protocol.Decoder()
    assert list(d.feed(state[:9], now=0.0)) == []  # the chunk ended 9 bytes into a frame
    d.ready(0.3)  # the reader handled the chunk's other frames until t = 0.3 s
    got = list(d.feed(state[9:], now=0.31))  # the waiting bytes, read at once
    assert [f.message.time_ms for f in got] == [7] and d.timeouts == 0
    silent = protocol.Decoder()  # a real pause after the reader was ready still abandons it
    list(silent.feed(state[:9], now=0.0))
    silent.ready(0.3)
    assert list(silent.feed(state[9:], now=0.4)) == [] and silent.timeouts == 1


# ---- a firmware written frame by frame, over TCP -----------------------------------------------
class ScriptedFirmware:
    """Answers the host like the reference firmware (HELLO, ACK) and sends the STATE
    frames ``script(send)`` produces, on one TCP connection on 127.0.0.1."""

    def __init__(self, script):
        self.script = script
        self.fw = Firmware()
        self.lsock = socket.socket()
        self.lsock.bind(("127.0.0.1", 0))
        self.lsock.listen(1)
        self.url = f"socket://127.0.0.1:{self.lsock.getsockname()[1]}"
        self.sent = 0
        self.t_start = 0.0
        self.done = threading.Event()
        self._hello = threading.Event()
        self._stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def state(self, time_ms: int) -> bytes:
        return protocol.encode(protocol.State(time_ms, (ACTUATOR_REST_LENGTH,) * 6, 0, 0, 7.4), 1)

    def _serve(self) -> None:
        conn, _ = self.lsock.accept()
        self.conn = conn
        threading.Thread(target=self._read, daemon=True).start()
        self._hello.wait(30)
        try:
            self.script(self._send)
        except OSError:
            pass
        self.done.set()
        self._stop.wait(60)
        conn.close()

    def _send(self, data: bytes) -> None:
        self.conn.sendall(data)

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.conn.recv(4096)
            except OSError:
                return
            if not data:
                return
            reply = self.fw.receive(data)
            if reply:  # the first is the HELLO answering HELLO_REQUEST
                self.conn.sendall(reply)
                self._hello.set()

    def close(self) -> None:
        self._stop.set()
        self.lsock.close()


@pytest.mark.ros
def test_hw_node_reports_a_firmware_restart_without_hang_up(ros):
    def script(send):
        fw_time = 5_000
        for _ in range(100):  # 2 s at 50 Hz ...
            send(fw.state(fw_time))
            fw_time += 20
            time.sleep(0.02)
        fw_time = 20  # ... then the firmware reboots: uptime from 0, the link stays open
        for _ in range(100):
            send(fw.state(fw_time))
            fw_time += 20
            time.sleep(0.02)

    fw = ScriptedFirmware(script)
    node = start_hw_node("/hwreboot", fw.url)
    out = Output(node)
    client = SimClient(ros, "/hwreboot", name="reboot_client", node_name="hw_node")
    try:
        assert out.wait_for("firmware time ran backwards from 6.", 60), out.text
        assert "to 0.020 s: the firmware restarted without the link dropping" in out.text

        def reported() -> bool:  # on the periodic status (the one-shot ": hw" message may
            c = latest(client, ": commands")  # come before this client is matched)
            return c is not None and values(c)["firmware_time_backwards"] == "1"

        assert client.spin(reported, 30)
        last = values(latest(client, ": commands"))["firmware_last_restart"]
        assert last.startswith("firmware time ran backwards from 6.")
        assert node.poll() is None
    finally:
        client.close()
        stop_process(node)
        fw.close()


@pytest.mark.ros
def test_a_state_flood_is_not_republished_frame_for_frame(ros):
    """Whatever the machine's speed: over the T seconds from the first frame sent until
    the node has decoded them all, it republishes at most 100 Hz x T plus one burst (10),
    and what it received is what it republished plus what it dropped."""
    n_flood = 20_000

    def script(send):
        fw.t_start = time.monotonic()
        for k in range(50):  # 1 s at the documented rate first
            send(fw.state(1_000 + 20 * k))
            time.sleep(0.02)
        send(b"".join(fw.state(3_000 + k) for k in range(n_flood)))  # as fast as it goes
        fw.sent = 50 + n_flood

    fw = ScriptedFirmware(script)
    node = start_hw_node("/hwflood", fw.url)
    client = SimClient(ros, "/hwflood", name="flood_client", node_name="hw_node")
    try:
        assert fw.done.wait(120)

        def counters() -> dict[str, str] | None:
            c = latest(client, ": commands")
            return values(c) if c is not None and "states_received" in values(c) else None

        seen = {"n": -1, "since": time.monotonic()}

        def settled() -> bool:  # every frame decoded (or nothing more for 5 s)
            v = counters()
            if v is None:
                return False
            n = int(v["states_received"])
            if n != seen["n"]:
                seen["n"], seen["since"] = n, time.monotonic()
            return n >= fw.sent or time.monotonic() - seen["since"] > 5.0

        assert client.spin(settled, 300)
        elapsed = time.monotonic() - fw.t_start
        client.spin_for(1.5)  # the last diagnostics and states arrive
        v = counters()
        assert v is not None
        received, republished = int(v["states_received"]), int(v["states_republished"])
        dropped = int(v["states_dropped_by_rate_cap"])
        assert received == republished + dropped
        assert received == fw.sent  # every frame decoded: none lost in the flood
        assert republished <= 100.0 * elapsed + 10 + 1  # the cap, with one burst
        assert v["max_state_rate_Hz"] == "100"
        assert len(client.states) <= republished
        assert node.poll() is None
        print(f"flood: {received} STATE received, {republished} republished, {dropped} "
              f"dropped in {elapsed:.1f} s, {len(client.states)} arrived at a subscriber")
    finally:
        client.close()
        stop_process(node)
        fw.close()
