"""The host side of the serial link (tensegrity_hw.transport.SerialLink) over real serial
devices: a pty pair whose firmware end the test scripts, the emulator, and a TCP peer
that resets every connection (issue 11, items 9 and 10, and the HELLO rules of 15).

No test asserts a duration: waits are generous upper bounds on events that must happen.
"""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import termios
import threading
import time
import tty
from typing import Callable

import pytest

from hwtools import start_emulator
from tensegrity_hw import protocol
from tensegrity_hw.transport import (CommandRejected, CommandUnconfirmed, LinkError,
                                     SerialLink)

GOOD_HELLO = protocol.Hello((1, 0, 0), protocol.Capability.BATTERY, 6, 50)
_BODY = protocol.HEADER.pack(1, protocol.MsgType.HELLO, 0, 6) + bytes([1, 0, 0, 0, 0, 6])
SIX_BYTE_HELLO = protocol.SYNC + _BODY + protocol.crc16_ccitt_false(_BODY).to_bytes(2, "little")


def wait_for(predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class PtyPeer:
    """The firmware end of a real pty pair, played by the test: ``hello`` answers every
    HELLO_REQUEST (None: stay silent), ``respond(seq, msg)`` every other host frame."""

    def __init__(self, respond: Callable[[int, protocol.Message], bytes] = lambda seq, m: b"",
                 hello: bytes | protocol.Hello | None = GOOD_HELLO):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        self.path = os.ttyname(self._slave)
        self.respond, self.hello = respond, hello
        self.received: list[tuple[int, protocol.Message]] = []
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, msg: protocol.Message) -> None:
        os.write(self.master, protocol.encode(msg, self._seq))
        self._seq += 1

    def of_type(self, cls) -> list[tuple[int, protocol.Message]]:
        return [(s, m) for s, m in self.received if isinstance(m, cls)]

    def _run(self) -> None:
        d = protocol.Decoder(accept=protocol.HOST_TYPES)
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            for f in d.feed(data):
                self.received.append((f.seq, f.message))
                if isinstance(f.message, protocol.HelloRequest):
                    if isinstance(self.hello, protocol.Hello):
                        self.send(self.hello)
                    elif isinstance(self.hello, bytes):
                        os.write(self.master, self.hello)
                else:
                    out = self.respond(f.seq, f.message)
                    if out:
                        os.write(self.master, out)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture()
def peer_link(request):
    """(peer, link) with the link up on the peer, ack_timeout 50 ms, no retries. The
    write timeout is 10 s: the Python peer drains 65535 frames in the seq-wrap tests,
    and on a loaded machine it may fall behind by more than the link's 0.5 s default
    (not what these tests check)."""
    respond = getattr(request, "param", lambda seq, m: b"")
    peer = PtyPeer(respond)
    link = SerialLink(peer.path, lambda f: None, ack_timeout=0.05, retries=0,
                      write_timeout=10.0).start()
    try:
        assert wait_for(lambda: link.up), link.status
        yield peer, link
    finally:
        link.close()
        peer.close()


def ack_as(msg_type: int) -> Callable[[int, protocol.Message], bytes]:
    return lambda seq, m: protocol.encode(protocol.Ack(seq, msg_type), 100)


# ---- 9: an ACK confirms only the command it answers -------------------------------------------
@pytest.mark.parametrize("peer_link", [ack_as(protocol.MsgType.SET_TARGETS)], indirect=True)
def test_an_ack_with_the_commands_seq_and_type_confirms_it(peer_link):
    peer, link = peer_link
    seq = link.command(protocol.SetTargets({0: (0.21, 0.014)}))
    assert peer.of_type(protocol.SetTargets)[0][0] == seq


@pytest.mark.parametrize("peer_link", [ack_as(protocol.MsgType.STOP)], indirect=True)
def test_an_ack_of_another_type_with_the_same_seq_does_not_confirm(peer_link):
    peer, link = peer_link
    with pytest.raises(CommandUnconfirmed):
        link.command(protocol.SetTargets({0: (0.21, 0.014)}))
    assert wait_for(lambda: link.stats.unmatched_acks == 1)
    assert link.stats.acks == 0  # what hw_node reads as "a command was applied"


@pytest.mark.parametrize("peer_link", [ack_as(protocol.MsgType.SET_TARGETS)], indirect=True)
def test_only_an_ack_that_confirms_a_command_is_counted_as_one(peer_link):
    peer, link = peer_link
    link.command(protocol.SetTargets({0: (0.21, 0.014)}))
    link.command(protocol.SetTargets({0: (0.22, 0.014)}))
    assert link.stats.acks == 2  # counted before command() returns: in the wire's order
    peer.send(protocol.Ack(peer.of_type(protocol.SetTargets)[0][0], protocol.MsgType.SET_TARGETS))
    assert wait_for(lambda: link.stats.unmatched_acks == 1)  # a repeat confirms nothing
    assert link.stats.acks == 2


@pytest.mark.slow
def test_a_late_ack_is_dropped_and_cannot_confirm_a_stop_after_the_seq_wraps(peer_link):
    peer, link = peer_link  # the peer never answers a command
    with pytest.raises(CommandUnconfirmed):
        link.command(protocol.SetTargets({0: (0.21, 0.014)}))
    (s, _), = peer.of_type(protocol.SetTargets)
    peer.send(protocol.Ack(s, protocol.MsgType.SET_TARGETS))  # the ACK arrives after the host gave up
    assert wait_for(lambda: link.stats.unmatched_acks == 1)
    for _ in range(65535):  # the host's seq goes once round, back to s
        link.send(protocol.Heartbeat())
    with pytest.raises(CommandUnconfirmed):  # the peer sent no ACK for this STOP
        link.command(protocol.Stop())
    assert wait_for(lambda: peer.of_type(protocol.Stop))
    assert peer.of_type(protocol.Stop)[0][0] == s  # the STOP really reused the stale ACK's seq


@pytest.mark.slow
def test_a_new_command_never_gets_the_seq_of_the_last_command_of_its_type(peer_link):
    peer, link = peer_link
    with pytest.raises(CommandUnconfirmed):
        link.command(protocol.Stop())
    for _ in range(65535):
        link.send(protocol.Heartbeat())
    with pytest.raises(CommandUnconfirmed):
        link.command(protocol.Stop())
    assert wait_for(lambda: len(peer.of_type(protocol.Stop)) == 2)
    (a, _), (b, _) = peer.of_type(protocol.Stop)
    assert b == (a + 1) & 0xFFFF  # it skipped the number that would look like a retry


def test_retries_resend_the_same_seq():
    peer = PtyPeer()
    with SerialLink(peer.path, lambda f: None, ack_timeout=0.05, retries=2) as link:
        assert wait_for(lambda: link.up)
        with pytest.raises(CommandUnconfirmed) as e:
            link.command(protocol.SetTargets({2: (0.2, 0.01)}))
        assert e.value.tries == 3
        assert wait_for(lambda: len(peer.of_type(protocol.SetTargets)) == 3)
        assert len({s for s, _ in peer.of_type(protocol.SetTargets)}) == 1
    peer.close()


@pytest.mark.parametrize("peer_link", [
    lambda seq, m: protocol.encode(protocol.Nack(seq, int(m.TYPE), protocol.NackCode.FAULT_ACTIVE), 7)],
    indirect=True)
def test_a_nack_is_a_rejection_with_its_code(peer_link):
    _, link = peer_link
    with pytest.raises(CommandRejected, match="FAULT_ACTIVE"):
        link.command(protocol.SetTargets({0: (0.21, 0.014)}))


# ---- 15: HELLO before anything else -----------------------------------------------------------
@pytest.mark.parametrize("hello, why", [
    (protocol.Hello((2, 0, 0), 0), "major version 2"),
    (protocol.Hello((1, 0, 0), 0, n_actuators=5), "5 actuators"),
    (SIX_BYTE_HELLO, "bad HELLO"),
    (None, "waiting for HELLO"),
], ids=["major-2", "five-actuators", "six-byte-payload", "no-hello"])
def test_the_link_is_not_up_and_sends_no_command_without_a_compatible_hello(hello, why):
    peer = PtyPeer(hello=hello)
    frames: list[protocol.Frame] = []
    link = SerialLink(peer.path, frames.append).start()
    try:
        assert wait_for(lambda: why in link.status), link.status
        assert not link.up
        with pytest.raises(LinkError, match="not up"):
            link.command(protocol.SetTargets({0: (0.21, 0.014)}))
        assert not peer.of_type(protocol.SetTargets) and not peer.of_type(protocol.Heartbeat)
        peer.send(protocol.State(1000, (0.2,) * 6, 0, 0, 7.4))  # its STATE is not used either
        assert wait_for(lambda: link.stats.before_hello >= 1)
        assert not [f for f in frames if isinstance(f.message, protocol.State)]
    finally:
        link.close()
        peer.close()


def test_hello_request_is_repeated_until_a_hello_comes():
    peer = PtyPeer(hello=None)
    link = SerialLink(peer.path, lambda f: None).start()
    try:
        assert wait_for(lambda: len(peer.of_type(protocol.HelloRequest)) >= 3)
        peer.send(GOOD_HELLO)
        assert wait_for(lambda: link.up), link.status
    finally:
        link.close()
        peer.close()


# ---- 10: the link thread survives anything ----------------------------------------------------
RESETTER = r"""
import socket, struct, sys
srv = socket.socket(); srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
srv.bind(("127.0.0.1", 0)); srv.listen(8); print(srv.getsockname()[1], flush=True)
for _ in range(int(sys.argv[1])):
    c, _ = srv.accept()
    c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    c.close()  # RST right after accept
srv.close()
"""


@pytest.mark.slow
def test_the_link_survives_a_peer_that_resets_the_connection_right_after_accept():
    resetter = subprocess.Popen([sys.executable, "-c", RESETTER, "3"], stdout=subprocess.PIPE,
                                text=True)
    port = int(resetter.stdout.readline())
    events: list[str] = []

    def slow_observer(up: bool, why: str) -> None:
        events.append(why)
        if "waiting for HELLO" in why:
            time.sleep(0.05)  # a slow callback: the RST is in before the HELLO_REQUEST write

    link = SerialLink(f"socket://127.0.0.1:{port}", lambda f: None,
                      on_state_change=slow_observer).start()
    emulator = None
    try:
        resetter.wait(30)  # all three connections were reset
        emulator = subprocess.Popen([sys.executable, "-m", "tensegrity_hw.emulator", "--tcp",
                                     str(port), "--reconnectable"], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
        assert emulator.stdout.readline().strip().endswith(f":{port}")
        assert wait_for(lambda: link.up, 60), events[-5:]
        link.command(protocol.SetTargets({0: (0.21, 0.014)}))  # and it works
        assert link.alive
        # each reset cost a connection (in the open or in the first write), not the thread
        assert link.stats.reconnects >= 3, events
    finally:
        link.close()
        if resetter.poll() is None:
            resetter.kill()
        if emulator is not None:
            emulator.terminate()
            emulator.wait(5)


def test_heartbeats_racing_a_hang_up_raise_only_link_errors():
    proc, path = start_emulator("--linger", "0.1")
    link = SerialLink(path, lambda f: None).start()
    errors: list[BaseException] = []
    stop = threading.Event()

    def heartbeats():
        while not stop.is_set():
            try:
                link.send(protocol.Heartbeat())
            except LinkError:
                pass
            except BaseException as e:  # noqa: BLE001 - what must never happen
                errors.append(e)

    t = threading.Thread(target=heartbeats, daemon=True)
    try:
        assert wait_for(lambda: link.up)
        t.start()
        os.kill(proc.pid, signal.SIGUSR1)  # the robot hangs up under the heartbeats
        assert wait_for(lambda: not link.up and "cannot open" in link.status, 30), link.status
        stop.set()
        t.join(5)
        assert errors == [] and link.alive
    finally:
        stop.set()
        link.close()
        if proc.poll() is None:
            proc.terminate()
        proc.wait(5)


def test_a_command_while_the_link_is_down_is_not_delivered():
    link = SerialLink("/dev/does-not-exist", lambda f: None).start()
    try:
        assert wait_for(lambda: "cannot open /dev/does-not-exist" in link.status)
        with pytest.raises(LinkError, match="not up") as e:
            link.command(protocol.Stop())
        assert not isinstance(e.value, CommandUnconfirmed)
        assert wait_for(lambda: "retry 2" in link.status)  # it keeps trying, with back-off
        assert link.alive
    finally:
        link.close()


@pytest.mark.slow
def test_a_bad_frame_callback_does_not_kill_the_link():
    def broken(frame):
        raise TypeError("a bug in the user's callback")

    proc, path = start_emulator()
    link = SerialLink(path, broken).start()
    try:
        assert wait_for(lambda: link.up)
        n = link.stats.frames
        assert wait_for(lambda: link.stats.frames > n + 10)  # STATE keeps flowing
        link.command(protocol.Stop())
    finally:
        link.close()
        proc.terminate()
        proc.wait(5)
