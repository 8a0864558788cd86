"""Firmware in the loop: the ARM build of the firmware (src/tensegrity_hw/firmware, `make
firmware`) in ``qemu-system-arm -M netduinoplus2`` (an emulated STM32F405), its Bluetooth
UART on a pty, the simulated actuator plant compiled into the image. Driven over that pty
by a serial client and by ``hw_node``: HELLO, the documented replies, commands and STATE,
garbage, the watchdog, link loss, and a library gait through ``tensegrity-eval campaign
--backend hw``.

Needs gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm (``make test``
installs them as root); elsewhere the module is skipped with the install command, except
where TENSEGRITY_REQUIRE_FIRMWARE=1 (.ci/run) makes a missing tool a failure. Every QEMU is
stopped by its test (and dies with the test process: setpriv --pdeathsig).

Measurements (printed; the figures are in docs/firmware.md, no speed is asserted):
``test_the_command_to_pwm_time_in_instructions`` (QEMU -icount shift=0: one instruction per
virtual ns, read through SysTick) and the round trips of
``test_a_command_slews_the_emulated_actuator_and_the_watchdog_stops_it`` (serial) and
``test_hw_node_drives_the_emulated_mcu`` (through hw_node).
"""
from __future__ import annotations

import os
import random
import signal
import statistics
import subprocess
import sys
import threading
import time

import pytest
import serial

import fwcore
from hwtools import doc_block, start_hw_node
from simclient import SimClient, stop_process
from tensegrity_hw import protocol

pytestmark = [pytest.mark.slow]

_missing = fwcore.missing_tools()
if _missing:
    if os.environ.get("TENSEGRITY_REQUIRE_FIRMWARE") == "1":
        raise RuntimeError(f"{', '.join(_missing)} missing and TENSEGRITY_REQUIRE_FIRMWARE=1: "
                           f"{fwcore.INSTALL}")
    pytest.skip(f"{', '.join(_missing)} not installed: {fwcore.INSTALL}", allow_module_level=True)


@pytest.fixture(scope="module")
def image():
    return fwcore.build_arm()


@pytest.fixture()
def mcu(image, tmp_path):
    q = fwcore.Qemu(tmp_path / "debug.log")
    try:
        yield q
    finally:
        q.close()
        assert not q.alive()


class Wire:
    """The host end of the pty: frames out, decoded firmware frames in (host time).

    QEMU moves the bytes between the pty and the emulated USART one at a time through its
    main loop; on a loaded machine it can be descheduled inside a frame for longer than the
    50 ms inter-byte timeout, and the receiver then rightly abandons that frame. So this
    host does what the protocol's host does -- HELLO_REQUEST until a HELLO, a command
    resent (same seq) until its answer, heartbeats at 10 Hz -- and its own decoder, which
    needs no timeout to find the firmware's frames, runs without one."""

    def __init__(self, path: str):
        self.port = serial.serial_for_url(path, timeout=0.01)
        self.decoder = protocol.Decoder(accept=protocol.FIRMWARE_TYPES)
        self.seq = 0
        self.got: list[tuple[float, protocol.Frame]] = []
        self.heartbeats: list[float] = []  #: when each heartbeat went out (host time)

    def send(self, msg_or_frame) -> int:
        """Sends a message (the next seq) or raw frame bytes; the seq used."""
        if isinstance(msg_or_frame, bytes):
            self.port.write(msg_or_frame)
            return -1
        seq = self.seq
        self.port.write(protocol.encode(msg_or_frame, seq))
        self.seq = (self.seq + 1) & 0xFFFF
        return seq

    def poll(self) -> list[tuple[float, protocol.Frame]]:
        data = self.port.read(max(1, self.port.in_waiting))  # returns at the first byte
        now = time.monotonic()
        new = [(now, f) for f in self.decoder.feed(data)]
        self.got += new
        return new

    def command(self, msg, try_s: float = 0.2, tries: int = 10):
        """SET_TARGETS / STOP resent (same seq) every ``try_s`` until its ACK/NACK; (answer,
        time of the first write, time of the answer, tries)."""
        seq = self.seq
        frame = protocol.encode(msg, seq)
        self.seq = (self.seq + 1) & 0xFFFF
        mine = (seq, int(msg.TYPE))
        t0 = time.monotonic()
        for k in range(1, tries + 1):
            self.port.write(frame)
            try:
                t, f = self.until(lambda f: isinstance(f.message, (protocol.Ack, protocol.Nack)) and
                                  (f.message.seq, f.message.msg_type) == mine, try_s, None)
                return f.message, t0, t, k
            except AssertionError:
                continue
        raise AssertionError(f"no answer to {msg} after {tries} tries")

    def until(self, predicate, timeout: float, heartbeat: float | None = 0.1):
        """Polls (sending heartbeats) until ``predicate(frame)``; that (time, frame)."""
        deadline = time.monotonic() + timeout
        next_hb = time.monotonic()
        while time.monotonic() < deadline:
            for t, f in self.poll():
                if predicate(f):
                    return t, f
            if heartbeat is not None and time.monotonic() >= next_hb:
                self.send(protocol.Heartbeat())
                self.heartbeats.append(time.monotonic())
                next_hb += heartbeat
        raise AssertionError(f"nothing matched in {timeout} s")

    def run(self, seconds: float, heartbeat: float | None = 0.1) -> list[protocol.Message]:
        """Polls for ``seconds`` (with heartbeats); the messages received meanwhile."""
        k = len(self.got)
        try:
            self.until(lambda f: False, seconds, heartbeat)
        except AssertionError:
            pass
        return [f.message for _, f in self.got[k:]]

    def run_until_ms(self, time_ms: int, heartbeat: float | None = 0.1,
                     timeout: float = 20.0) -> list[protocol.Message]:
        """Polls until a STATE of firmware time >= ``time_ms`` (the emulated clock need not
        keep pace with this machine's); the messages received meanwhile."""
        k = len(self.got)
        self.until(lambda f: isinstance(f.message, protocol.State) and f.message.time_ms >= time_ms,
                   timeout, heartbeat)
        return [f.message for _, f in self.got[k:]]

    def move(self, i: int, length: float, speed: float, within_ms: int, tries: int = 3):
        """SET_TARGETS for actuator ``i`` and the STATEs of the next ``within_ms`` of
        firmware time, sent again only while the last STATE shows a watchdog stop (the
        host's part by the protocol; on a loaded machine QEMU's clock can outrun the
        heartbeats): (the STATEs of the last try, the watchdog stops seen)."""
        stops = 0
        for _ in range(tries):
            assert isinstance(self.command(protocol.SetTargets({i: (length, speed)}))[0], protocol.Ack)
            t0 = self.fw_ms()
            s = states(self.run_until_ms(t0 + within_ms))
            if not s[-1].faults & protocol.Fault.WATCHDOG:
                return s, stops
            stops += 1
        raise AssertionError(f"a watchdog stop after each of {tries} commands")

    def fw_ms(self) -> int:
        """The firmware time of the next STATE [ms]."""
        return self.until(lambda f: isinstance(f.message, protocol.State), 10.0, None)[1].message.time_ms

    def hello(self, timeout: float = 10.0) -> protocol.Hello:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:  # the host's rule: HELLO_REQUEST every 0.5 s
            self.send(protocol.HelloRequest())
            try:
                return self.until(lambda f: isinstance(f.message, protocol.Hello), 0.5, None)[1].message
            except AssertionError:
                continue
        raise AssertionError("no HELLO")

    def close(self):
        self.port.close()


@pytest.fixture()
def wire(mcu):
    w = Wire(mcu.path)
    yield w
    w.close()


def states(messages) -> list[protocol.State]:
    return [m for m in messages if isinstance(m, protocol.State)]


# ---- the emulated MCU over its pty ------------------------------------------------------------
def test_the_emulated_mcu_says_hello_and_streams_state_at_50_hz(wire, mcu):
    assert wire.hello() == protocol.Hello((1, 1, 0), int(protocol.Capability.BATTERY), 6, 50)
    t0 = wire.fw_ms()
    s = states(wire.run_until_ms(t0 + 1500))
    dt = [b.time_ms - a.time_ms for a, b in zip(s, s[1:], strict=False)]
    rate = (len(s) - 1) / ((s[-1].time_ms - s[0].time_ms) / 1000)
    assert rate == pytest.approx(50, rel=0.03) and max(dt) <= 50  # the HELLO's rate; >= 20 Hz
    assert all(x.lengths == (0.2,) * 6 and x.moving == 0 and x.battery == 7.4 for x in s)
    assert s[-1].faults & ~protocol.Fault.WATCHDOG == 0
    if s[-1].faults & protocol.Fault.WATCHDOG:
        # the heartbeats keep the watchdog quiet where the emulated clock keeps pace with
        # this machine's (tests/test_hw_link_protocol.py shows it in firmware time). A
        # watchdog stop here needs one of: a gap over 0.2 s between the heartbeats sent
        # (this process descheduled), a heartbeat lost (a frame the MCU abandoned or
        # found damaged), or QEMU's clock running ahead of real time by 0.3 s or more
        # (-icount auto adjusts to real time only by steps; a starved QEMU overshoots)
        wire.run_until_ms(s[-1].time_ms + 1100)  # the next status line
        status = mcu.status()
        sent = wire.heartbeats
        gap = max(b - a for a, b in zip(sent, sent[1:], strict=False))
        lost = status.get("timeouts", 0) + status.get("crc_errors", 0)
        ahead = [x.time_ms / 1000 - t for t, f in wire.got if isinstance(x := f.message, protocol.State)]
        lead = max(b - min(ahead[:k + 1]) for k, b in enumerate(ahead))
        assert gap > 0.2 or lost > 0 or lead >= 0.3, (
            f"a watchdog stop with heartbeats at most {gap:.3f} s apart, none lost, and the "
            f"emulated clock at most {lead:.3f} s ahead of this machine's")
        print(f"\nwatchdog stop: longest heartbeat gap {gap:.2f} s, {lost} frames lost, "
              f"emulated clock up to {lead:.2f} s ahead of real time")


def test_every_documented_firmware_reply_comes_back_from_the_emulated_mcu(wire):
    wire.hello()
    # hello() repeats its request every 0.5 s of host time: on a loaded machine a second
    # HELLO can still be on its way; it lands here, not as the first line's reply
    wire.run_until_ms(wire.fw_ms() + 200)
    lines = doc_block("firmware replies: meaning | host frame | reply")
    assert len(lines) >= 10
    for line in lines:
        meaning, frame, reply = (x.strip() for x in line.rsplit("|", 2))
        # the MCU has sent frames since boot: its seq is not 0, the message is the same
        want = [f.message for f in protocol.Decoder().feed(bytes.fromhex(reply))] if reply != "-" else []
        k = len(wire.got)
        for _ in range(10):  # resent until answered (a frame QEMU split is abandoned)
            t0 = wire.fw_ms()
            wire.send(bytes.fromhex(frame))
            wire.run_until_ms(t0 + 200, heartbeat=None)  # a reply comes before that STATE
            got = [f.message for _, f in wire.got[k:] if not isinstance(f.message, protocol.State)]
            if got or not want:
                break
        assert got[:1] == want, meaning


def test_a_command_slews_the_emulated_actuator_and_the_watchdog_stops_it(wire, mcu):
    wire.hello()
    rtt, tries = [], []
    for k in range(20):  # the serial round trip of a command: first write -> its ACK
        answer, t0, t1, n = wire.command(protocol.SetTargets({5: (0.2 + 0.0001 * (k % 2), 0.014)}))
        assert isinstance(answer, protocol.Ack)
        rtt.append(t1 - t0)
        tries.append(n)
    wire.run(0.3)
    assert isinstance(wire.command(protocol.SetTargets({2: (0.25, 0.010)}))[0], protocol.Ack)
    t0 = wire.fw_ms()
    s = states(wire.run_until_ms(t0 + 1000))
    moving = [x for x in s if x.moving & 0x04]
    rate = (moving[-1].lengths[2] - moving[0].lengths[2]) / \
        ((moving[-1].time_ms - moving[0].time_ms) / 1000)
    assert rate == pytest.approx(0.010, rel=0.02)  # in firmware time (STATE.time_ms)
    silent_since = s[-1].time_ms  # the host goes silent: no heartbeat from here on
    quiet = states(wire.run_until_ms(silent_since + 1000, heartbeat=None))
    (t_wd, stop_at) = next((x.time_ms, x.lengths[2]) for x in quiet
                           if x.faults & protocol.Fault.WATCHDOG)
    # at most 500 ms after the last heartbeat (sent before that STATE; a few ms in flight)
    assert t_wd <= silent_since + 500 + 40
    # it moved on at 10 mm/s until then, and from then on it holds
    assert stop_at == pytest.approx(s[-1].lengths[2] + 0.010 * (t_wd - silent_since) / 1000,
                                    abs=3e-4)
    assert all(x.lengths[2] == stop_at and x.moving == 0 for x in quiet if x.time_ms >= t_wd)
    # heartbeats again: the actuators still hold, and every STATE says why ...
    back = states(wire.run_until_ms(quiet[-1].time_ms + 600))
    assert back and all(x.faults & protocol.Fault.WATCHDOG and x.lengths[2] == stop_at for x in back)
    # ... until a new command ends the hold
    assert isinstance(wire.command(protocol.SetTargets({2: (stop_at, 0.010)}))[0], protocol.Ack)
    _, f = wire.until(lambda f: isinstance(f.message, protocol.State)
                      and not f.message.faults & protocol.Fault.WATCHDOG, 10.0)
    assert f.message.lengths[2] == stop_at and f.message.moving == 0
    print(f"\nserial round trip SET_TARGETS -> ACK over the pty: median "
          f"{statistics.median(rtt) * 1e3:.2f} ms, max {max(rtt) * 1e3:.2f} ms (20 commands, "
          f"{sum(tries) - len(tries)} resent)")
    assert mcu.status()["commands"] >= 21


def test_garbage_and_damaged_frames_cost_the_emulated_mcu_nothing(wire, mcu):
    wire.hello()
    rng = random.Random(26)
    for _ in range(40):
        wire.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))))
        bad = bytearray(protocol.encode(protocol.SetTargets({0: (0.21, 0.014)}), 999))
        bad[rng.randrange(2, len(bad))] ^= 1 << rng.randrange(8)
        wire.send(bytes(bad))
    wire.send(protocol.SYNC + b"\x01\x12\x00\x00\xff\x00")  # a header announcing 255 bytes, then quiet
    wire.run_until_ms(wire.fw_ms() + 100)  # 50 ms of silence abandon it
    s, stops = wire.move(0, 0.21, 0.014, 1000)
    assert s[-1].lengths[0] == pytest.approx(0.21, abs=1e-4)
    assert wire.decoder.crc_errors == 0  # nothing it sent was damaged
    wire.run_until_ms(s[-1].time_ms + 1100)  # the next status line
    status = mcu.status()
    # no damaged frame is ever accepted (one command: the good one). How many failures are
    # counted apart depends on how the garbage lines up with them in time: a bogus length
    # in the garbage can swallow several damaged frames into one failed frame, and a QEMU
    # pause over 50 ms inside one (a loaded machine) abandons it by the timeout instead
    # (measured in CI: 14 CRC errors for the 40; 30+ on an idle machine)
    assert status["crc_errors"] + status["timeouts"] >= 1 and status["commands"] == 1 + stops
    assert status["rx_overruns"] == 0 and status["tx_dropped"] == 0


def test_the_command_to_pwm_time_in_instructions(image, tmp_path):
    """QEMU -icount shift=0: virtual time is one nanosecond per instruction, and SysTick
    (168 MHz of virtual time) stamps the RX interrupt of a frame's last byte and the end of
    the PWM writes: instructions = cycles x 1e9 / 168e6."""
    q = fwcore.Qemu(tmp_path / "debug.log", icount="0")
    w = Wire(q.path)
    try:
        w.hello()
        n = 0
        rng = random.Random(26)
        for k in range(100):  # one to six actuators, at random phases of the 1 ms loop
            mask = (1 << (k % 6 + 1)) - 1
            answer = w.command(protocol.SetTargets({i: (0.2 + 0.001 * (k % 5), 0.014)
                                             for i in range(6) if mask >> i & 1}))[0]
            assert isinstance(answer, protocol.Ack)
            w.run(rng.uniform(0.005, 0.03))
            n += 1
        w.run_until_ms(w.fw_ms() + 1100)  # the next status line
        status = q.status()
    finally:
        w.close()
        q.close()
    assert status["commands"] == n and status["rx2pwm_n"] == n
    cycles = status["rx2pwm_max_cycles"]
    insns = cycles * 1e9 / fwcore.SYSCLK_HZ
    assert 0 < insns < 1e6  # within the 1 ms control period (a sanity bound, not a target)
    best = status["rx2pwm_min_cycles"]
    print(f"\nreceived command frame -> PWM written, {n} commands (QEMU -icount shift=0): "
          f"worst {cycles} SysTick cycles = {insns:.0f} instructions, best {best} cycles = "
          f"{best * 1e9 / fwcore.SYSCLK_HZ:.0f} instructions; longest control period "
          f"{status['tick_max_cycles']} cycles = "
          f"{status['tick_max_cycles'] * 1e9 / fwcore.SYSCLK_HZ:.0f} instructions")


# ---- hw_node and the campaign ------------------------------------------------------------------
@pytest.fixture()
def robot(ros, mcu):
    ns = f"/fwq{os.getpid() % 1000}"
    node = start_hw_node(ns, mcu.path, "stale_timeout:=0.3")
    client = SimClient(ros, ns, name="fwq_client", node_name="hw_node")
    try:
        assert client.spin(lambda: len(client.states) > 5, 30), stop_process(node)
        yield ns, client, node, mcu
    finally:
        client.close()
        if node.poll() is None:
            os.kill(node.pid, signal.SIGCONT)
        stop_process(node)


def link_diags(client):
    return [d for d in client.diagnostics if d.name.endswith(": link")]


def watchdog_stops(client) -> int:
    """The robot's watchdog-stop count in hw_node's latest robot state."""
    return client.robot[-1].watchdog_stops if client.robot else 0


def command_a5(client, target: float) -> tuple[float, int]:
    """Command A5 to ``target`` [m] once and follow it until it is there (within 0.05 mm)
    or hw_node reports a watchdog stop: (the time [s] from the command to the first state
    showing the motion, the watchdog stops meanwhile)."""
    before = watchdog_stops(client)
    at = client.states[-1].lengths[4]
    t0 = time.monotonic()
    client.command({"A5": target})

    def stopped() -> bool:
        return watchdog_stops(client) > before

    assert client.spin(lambda: abs(client.states[-1].lengths[4] - at) > 5e-5 or stopped(),
                       10), f"A5 did not move from {at * 1e3:.1f} mm towards {target * 1e3} mm"
    trip = time.monotonic() - t0
    client.spin(lambda: abs(client.states[-1].lengths[4] - target) < 5e-5 or stopped(), 10)
    if abs(client.states[-1].lengths[4] - target) < 5e-5:
        return trip, 0  # there (a stop reported after it got there changes nothing)
    robot = [d for d in client.diagnostics if d.name.endswith(": robot")]
    assert stopped(), (f"A5 stopped at {client.states[-1].lengths[4] * 1e3:.1f} mm, short of "
                       f"{target * 1e3} mm, and no watchdog stop was reported (robot: "
                       f"{robot[-1].message if robot else 'no diagnostic'}; link: "
                       f"{ {kv.key: kv.value for kv in link_diags(client)[-1].values} })")
    return trip, watchdog_stops(client) - before


def move_a5(client, target: float, stops: list[int], tries: int = 3) -> float:
    """Command A5 to ``target`` [m] until the state shows it there; the time [s] from the
    last command to the first state showing the motion. A command is sent again only
    after a reported watchdog stop: on a loaded machine QEMU's clock can jump by more than
    the firmware's 500 ms watchdog, which then holds the actuators until the next command,
    as documented (docs/stm32_protocol.md, Timing; docs/reliability.md). The stops are
    appended to ``stops``; a stop short of the target without one fails the test."""
    for _ in range(tries):
        trip, n = command_a5(client, target)
        if not n:
            return trip
        stops.append(n)
    raise AssertionError(f"A5 never reached {target * 1e3} mm in {tries} commands "
                         f"({sum(stops)} watchdog stops)")


@pytest.mark.ros
def test_hw_node_drives_the_emulated_mcu(robot):
    ns, client, node, mcu = robot
    # a command: its round trip through hw_node to the emulated MCU and back as STATE
    assert client.spin(lambda: client.robot and client.robot[-1].watchdog_stops is not None, 10)
    client.states.clear()
    assert client.spin(lambda: len(client.states) > 1, 10)
    stops: list[int] = []
    trips = [move_a5(client, 0.214, stops)]
    t = [s.stamp_ns * 1e-9 for s in client.states]
    assert len(t) > 20 and statistics.median(b - a for a, b in zip(t, t[1:], strict=False)) < 0.05  # >= 20 Hz
    # (the slew rate is checked in firmware time over the serial link above: this machine's
    # clock and the emulated one agree only as far as its load lets QEMU keep pace)
    for k in range(1, 8):  # more round trips: 1 mm steps, each from rest
        trips.append(move_a5(client, 0.214 + 0.001 * (k % 2), stops))
        client.spin_for(0.1)
    ups = [d for d in link_diags(client) if d.level == b"\x00"]
    values = {kv.key: kv.value for kv in ups[-1].values}
    assert int(values["crc_errors"]) == 0 and int(values["unconfirmed"]) == 0
    print(f"\nhw_node round trip, command published -> first STATE showing the motion "
          f"(8 commands): median {statistics.median(trips) * 1e3:.0f} ms, "
          f"min {min(trips) * 1e3:.0f} ms, max {max(trips) * 1e3:.0f} ms; link {values}; "
          f"watchdog stops (QEMU behind this machine's clock) {sum(stops)}")

    # the firmware watchdog stops the robot when hw_node freezes mid-motion
    client.command({"A6": 0.256})
    assert client.spin(lambda: client.states[-1].lengths[5] > 0.203, 10)
    before = watchdog_stops(client)
    os.kill(node.pid, signal.SIGSTOP)
    time.sleep(1.5)
    os.kill(node.pid, signal.SIGCONT)
    client.spin_for(1.5)
    client.states.clear()
    assert client.spin(lambda: len(client.states) > 10, 10)
    held = [s.lengths[5] for s in client.states[-10:]]
    assert max(held) - min(held) < 1e-4 and held[-1] < 0.2 + 0.014 * 2.5
    # hw_node counts the stop, and says the robot holds (heartbeats again or not)
    assert watchdog_stops(client) >= before + 1
    assert client.spin(lambda: any(d.name.endswith(": robot") and "held by the firmware watchdog"
                                   in d.message for d in client.diagnostics[-6:]), 5)

    # link loss: the MCU's UART goes away; ERROR on /diagnostics, no state invented
    k = len(client.diagnostics)
    mcu.close()
    assert client.spin(lambda: any(d.name.endswith(": link") and d.level == b"\x02"
                                   for d in client.diagnostics[k:]), 15)
    seen_ns = time.time_ns()  # hw_node stamps STATE with the system clock (same machine)
    n = len(client.states)
    client.spin_for(1.0)
    # what still arrives was on its way before the link went down; nothing is stamped
    # after it, before the first reconnect try (0.2 s: the pty's number is free then, and
    # may be another program's by the time hw_node opens it again)
    late = [s for s in client.states[n:] if seen_ns < s.stamp_ns < seen_ns + 150_000_000]
    assert not late


class StateRecorder:
    """Subscribes to the robot's actuator_state only: a campaign refuses to run while
    another node publishes on its robot's topics (its trial logs would mix)."""

    def __init__(self, ros, namespace: str):
        from sensor_msgs.msg import JointState

        from tensegrity_msgs_py import conversions as C
        from tensegrity_msgs_py import interfaces as I

        self.node = ros.create_node("fwq_recorder", namespace=namespace)
        self.states: list = []
        self.node.create_subscription(JointState, I.ACTUATOR_STATE_TOPIC,
                                      lambda m: self.states.append(C.actuator_state_from_msg(m)),
                                      I.STATE_QOS.to_rclpy())

    def spin_for(self, seconds: float) -> None:
        from conftest import spin_until

        end = time.monotonic() + seconds
        spin_until(self.node, lambda: time.monotonic() > end, seconds + 1)

    def close(self) -> None:
        self.node.destroy_node()


@pytest.mark.ros
def test_a_library_gait_runs_through_the_campaign_cli_on_the_emulated_mcu(ros, mcu, tmp_path):
    ns = f"/fwqc{os.getpid() % 1000}"
    node = start_hw_node(ns, mcu.path, "start_face:=TO-5")
    client = StateRecorder(ros, ns)
    try:
        _run_gait_12(ns, client, mcu, tmp_path)
    finally:
        client.close()
        stop_process(node)


def _run_gait_12(ns, client, mcu, tmp_path):
    from conftest import spin_until

    assert spin_until(client.node, lambda: len(client.states) > 5, 30), "hw_node: no STATE"
    out = tmp_path / "campaign"
    # a trial that a watchdog stop interrupted (QEMU's clock jumping past the firmware's
    # 500 ms on a loaded machine) is tainted and the run exits non-zero: run again, as
    # its message says, and the trial runs again (docs/reliability.md, watchdog stops);
    # a stop during the reset's homing leaves an actuator short of home, which the
    # reset names (``actuators not home``): the same jump, the same rerun
    for attempt in range(3):
        returncode, text = _campaign_cli(ns, client, out)
        if returncode == 0 or ("watchdog stop" not in text and "not home" not in text):
            break
        assert len(list((out / "trials" / "tainted").glob("*.mcap"))) == attempt + 1
        print(f"\ncampaign attempt {attempt + 1}: trial tainted by a watchdog stop; resumed")
    assert returncode == 0, text[-3000:]
    assert "1 trials in" in text
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[1].startswith("12,TO-TC,3,0.60,") and rows[1].split(",")[5] == "1"  # 1 trial
    # the library's gait 12 (a TO-5 -> TC-2 gait at scale 0.6), executed by the firmware:
    # each used actuator reaches its target, an unused one stays at 200 mm
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    delta = GaitLibrary.load(default_library_path()).get(12).delta
    L = [s.lengths for s in client.states]
    for i, d in enumerate(delta):
        if d < 0:
            assert min(x[i] for x in L) == pytest.approx(0.2 + d, abs=5e-4)
        elif d > 0:
            assert max(x[i] for x in L) == pytest.approx(0.2 + d, abs=5e-4)
        else:
            assert 0.1998 < min(x[i] for x in L) and max(x[i] for x in L) < 0.2002
    assert mcu.status()["commands"] >= 3


def _campaign_cli(ns, client, out) -> tuple[int, str]:
    """``tensegrity-eval campaign robustness --backend hw`` for gait 12, one trial, with
    the operator's answers on its console: (exit code, transcript)."""
    cli = subprocess.Popen(
        [sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness", "--backend", "hw",
         "--namespace", ns, "--gaits", "12", "--samples", "1", "--out", str(out),
         "--no-progress"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        bufsize=1)
    transcript: list[str] = []

    def operator():  # answers the prompts the CLI shows, as a person at the console would
        for line in cli.stdout:
            transcript.append(line)
            if "[robot] Place the robot" in line:
                cli.stdin.write("ok\n")
                cli.stdin.flush()
            elif "[robot] Which face" in line:
                cli.stdin.write("TC-2\n")
                cli.stdin.flush()

    th = threading.Thread(target=operator, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 240
        while cli.poll() is None and time.monotonic() < deadline:
            client.spin_for(0.2)  # records the actuator states the gait produces
        assert cli.poll() is not None, "campaign did not finish in 240 s"
    finally:
        if cli.poll() is None:
            cli.kill()
        cli.wait()
        th.join(5)
    return cli.returncode, "".join(transcript)
