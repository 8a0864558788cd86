"""Host side of the serial link, on pyserial's ``serial_for_url``: one code path for
``/dev/rfcomm0`` (Bluetooth SPP), ``/dev/ttyUSB*``, ``/dev/pts/N``, ``socket://host:port``
and ``loop://``.

A link thread opens the port, asks for HELLO (every ``hello_retry`` seconds until one
comes) and checks it (:func:`protocol.check_hello`); only then is the link *up* and
commands are sent. It decodes frames (with the inter-byte timeout) and hands HELLO, and
after an accepted HELLO also STATE and invalid frames, to a callback. Commands that need
an answer (SET_TARGETS, STOP) wait
for the ACK that matches their (seq, type) and are resent (same seq) up to ``retries``
times; an ACK nobody waits for is counted and dropped, never kept. Any exception in the
link thread closes the port and reconnects with exponential back-off: the thread never
dies while the link is open. Use as a context manager.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Callable

import serial

from . import protocol

HELLO_RETRY_S = 0.5  #: HELLO_REQUEST repeat period while no HELLO came [s]
REFUSED_RETRY_S = 5.0  #: ... and after an incompatible HELLO [s]
BACKOFF_S = (0.2, 5.0)  #: first and longest reconnect delay [s]
#: A link status starting with this: a firmware answered and was refused (incompatible,
#: another robot); the link stays down until that changes.
REFUSED = "firmware refused"
#: A write the device has not taken after this long breaks the link [s] (a Bluetooth
#: serial port whose peer is gone blocks writes instead of failing them).
WRITE_TIMEOUT_S = 0.5


class LinkError(RuntimeError):
    """The link is down: the command was not sent."""


class CommandRejected(LinkError):
    """The firmware answered a command with NACK (it was not applied)."""

    def __init__(self, code: int, msg_type: int):
        self.code = code
        try:
            name = protocol.NackCode(code).name
        except ValueError:
            name = f"code {code}"
        super().__init__(f"firmware rejected {protocol.MsgType(msg_type).name}: {name}")


class CommandUnconfirmed(LinkError):
    """The command was written but no ACK came: the firmware may have applied it (an ACK
    lost on the way back) or not (the command lost on the way out)."""

    def __init__(self, msg_type: int, seq: int, tries: int):
        self.msg_type, self.seq, self.tries = msg_type, seq, tries
        super().__init__(f"{protocol.MsgType(msg_type).name} seq {seq} unconfirmed: no ACK after "
                         f"{tries} tries; it may have been applied")


@dataclass
class LinkStats:
    frames: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    discarded: int = 0
    timeouts: int = 0  #: partial frames abandoned after the inter-byte timeout
    retries: int = 0
    reconnects: int = 0
    unmatched_acks: int = 0  #: ACK/NACK for no outstanding (seq, type): late or stray
    unconfirmed: int = 0
    link_errors: int = 0  #: exceptions that cost the connection
    hello_requests: int = 0
    before_hello: int = 0  #: firmware frames ignored because no compatible HELLO came yet
    #: ACKs that confirmed a command; counted as they are read, in the wire's order, so a
    #: STATE read after one was sent after the firmware applied that command
    acks: int = 0


class SerialLink:
    def __init__(self, url: str, on_frame: Callable[[protocol.Frame], None], baudrate: int = 115200,
                 ack_timeout: float = 0.1, retries: int = 3, on_state_change=None,
                 hello_retry: float = HELLO_RETRY_S, write_timeout: float = WRITE_TIMEOUT_S,
                 vet_hello: Callable[[protocol.Hello], str | None] | None = None):
        self.url = url
        self.baudrate = baudrate
        self.on_frame = on_frame
        self.on_state_change = on_state_change or (lambda up, why: None)
        self.ack_timeout = ack_timeout
        self.retries = retries
        self.hello_retry = hello_retry
        self.write_timeout = write_timeout
        #: the caller's own check of a compatible HELLO (why to refuse it, or None): the
        #: hardware node refuses, after a reconnect, a firmware that is not the one it
        #: connected to first
        self.vet_hello = vet_hello or (lambda hello: None)
        self.stats = LinkStats()
        self.hello: protocol.Hello | None = None  #: the accepted HELLO of this connection
        self.status = "starting"
        self._port: serial.SerialBase | None = None  #: open between _open() and _close_port()
        self._seq = 0
        self._lock = threading.Lock()  # seq counter and writes
        self._cmd_locks = {int(t): threading.Lock() for t in (protocol.MsgType.SET_TARGETS,
                                                              protocol.MsgType.STOP)}
        self._last_cmd_seq: dict[int, int] = {}
        self._pending: dict[tuple[int, int], protocol.Message | None] = {}
        self._ack_cv = threading.Condition()
        self._stop = threading.Event()
        self._up = False
        self._reported: tuple[bool, str] | None = None
        self._broken = ""
        self._next_hello = 0.0
        self._decoder = protocol.Decoder(accept=protocol.FIRMWARE_TYPES)
        self._thread = threading.Thread(target=self._run, daemon=True, name="serial-link")

    # ---- lifecycle ----------------------------------------------------------------------
    def start(self) -> "SerialLink":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._close_port()

    def __enter__(self) -> "SerialLink":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def up(self) -> bool:
        """Connected and a compatible HELLO received: commands can be sent."""
        return self._up

    @property
    def alive(self) -> bool:
        """The link thread runs (it only ends with close())."""
        return self._thread.is_alive()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a broken port may fail any way
                pass

    def _report(self, up: bool, why: str) -> None:
        self._up = up
        self.status = why
        if (up, why) != self._reported:
            self._reported = (up, why)
            self._guard(self.on_state_change, up, why)

    @staticmethod
    def _guard(fn, *args) -> None:
        """Run a user callback; its bugs must not kill the link thread."""
        try:
            fn(*args)
        except Exception:  # noqa: BLE001
            traceback.print_exc()

    def _run(self) -> None:
        backoff, attempt = BACKOFF_S[0], 0
        while not self._stop.is_set():
            if self._port is None:
                try:
                    self._open()
                except Exception as e:  # noqa: BLE001 - any failure to open: retry
                    attempt += 1
                    backoff = self._back_off(f"cannot open {self.url}: {e}; retry {attempt}",
                                             backoff)
                    continue
            try:
                self._poll()
                if self._up:
                    backoff, attempt = BACKOFF_S[0], 0
            except Exception as e:  # noqa: BLE001 - the link thread must never die
                self.stats.link_errors += 1
                self._close_port()
                attempt += 1
                backoff = self._back_off(f"link lost: {type(e).__name__}: {e}; reconnect "
                                         f"{attempt}", backoff)

    def _back_off(self, what: str, backoff: float) -> float:
        """Report ``what`` with the wait, wait ``backoff`` s (or until stopped), count the
        reconnect; returns the next, doubled back-off (at most BACKOFF_S[1])."""
        self._report(False, f"{what} in {backoff:.1f} s")
        self._stop.wait(backoff)
        self.stats.reconnects += 1
        return min(BACKOFF_S[1], backoff * 2)

    def _open(self) -> None:
        self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05,
                                           write_timeout=self.write_timeout)
        self._decoder = protocol.Decoder(accept=protocol.FIRMWARE_TYPES)
        self._broken = ""
        self.hello = None
        self._next_hello = 0.0
        self._report(False, f"connected to {self.url}, waiting for HELLO")

    def _poll(self) -> None:
        if self._broken:
            raise LinkError(self._broken)
        now = time.monotonic()
        if self.hello is None and now >= self._next_hello:
            self.stats.hello_requests += 1
            self._send_now(protocol.HelloRequest())
            self._next_hello = now + self.hello_retry
        port = self._port
        assert port is not None  # _run() opens the port before it polls
        data = port.read(max(1, port.in_waiting))  # returns on the first byte: fresh times
        if data and port.in_waiting:
            data += self._read_waiting(port)
        if not data:
            return
        for frame in self._decoder.feed(data, time.monotonic()):
            self.stats.frames += 1
            self._dispatch(frame)
        self._decoder.ready(time.monotonic())  # our time on this read is not line silence
        d = self._decoder
        self.stats.crc_errors, self.stats.bad_frames, self.stats.discarded, self.stats.timeouts = \
            d.crc_errors, d.bad_frames, d.discarded, d.timeouts

    def _read_waiting(self, port) -> bytes:
        """The bytes waiting now, without blocking. A serial device's ``in_waiting`` is a
        byte count; pyserial's ``socket://`` one is only 1 for "readable", which read the
        line two bytes per poll (a STATE flood over TCP cost ~0.7 ms of CPU per frame):
        there, a non-blocking read of up to 64 KiB."""
        if not self.url.startswith("socket://"):
            return port.read(port.in_waiting)
        old = port.timeout
        port.timeout = 0
        try:
            return port.read(1 << 16)
        finally:
            port.timeout = old

    def _dispatch(self, frame: protocol.Frame) -> None:
        m = frame.message
        if isinstance(m, (protocol.Ack, protocol.Nack)):
            key = (m.seq, int(m.msg_type))
            with self._ack_cv:
                if key in self._pending and self._pending[key] is None:
                    self._pending[key] = m
                    if isinstance(m, protocol.Ack):
                        self.stats.acks += 1
                    self._ack_cv.notify_all()
                else:
                    self.stats.unmatched_acks += 1
            return
        if isinstance(m, protocol.Hello):
            problem = protocol.check_hello(m) or self.vet_hello(m)
            if problem is None:
                self.hello = m
                self._report(True, f"connected to {self.url}: firmware "
                                   f"{'.'.join(map(str, m.firmware))}, {m.n_actuators} "
                                   f"actuators, STATE {m.state_rate_hz} Hz")
            else:
                self.hello = None
                self._next_hello = time.monotonic() + REFUSED_RETRY_S
                self._report(False, f"{REFUSED}: {problem}")
        elif isinstance(m, protocol.Invalid) and m.msg_type == protocol.MsgType.HELLO:
            self.hello = None
            self._report(False, f"{REFUSED}: bad HELLO: {m.reason}")
        elif self.hello is None:  # STATE of a firmware not (yet) known to speak this protocol
            self.stats.before_hello += 1
            return
        self._guard(self.on_frame, frame)

    # ---- sending --------------------------------------------------------------------------
    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        return seq

    def _send_now(self, msg: protocol.Message) -> int:
        with self._lock:
            seq = self._next_seq()
            self._write(protocol.encode(msg, seq))
        return seq

    def send(self, msg: protocol.Message) -> int:
        """Send without waiting for an answer (HEARTBEAT); returns the seq used."""
        if not self._up:
            raise LinkError(f"link to {self.url} is not up: {self.status}")
        return self._send_now(msg)

    def _write(self, frame: bytes) -> None:
        port = self._port
        if port is None:
            raise LinkError(f"link to {self.url} is down")
        try:
            port.write(frame)
        except Exception as e:  # noqa: BLE001 - a port closing under us fails any way
            self._broken = f"write to {self.url} failed: {type(e).__name__}: {e}"
            raise LinkError(self._broken) from None

    def command(self, msg: protocol.Message) -> int:
        """Send a command and wait for its ACK, resending the same frame on silence;
        returns the seq used. One command of each type is in flight at a time.

        Raises LinkError (not sent: the link is down), CommandRejected (NACK: not
        applied) or CommandUnconfirmed (sent, no ACK: applied or not, unknown)."""
        t = int(msg.TYPE)
        frame = None
        with self._cmd_locks[t]:
            if not self._up:
                raise LinkError(f"link to {self.url} is not up: {self.status}")
            with self._lock:
                seq = self._next_seq()
                if self._last_cmd_seq.get(t) == seq:  # never the seq of the last of its type
                    seq = self._next_seq()
                self._last_cmd_seq[t] = seq
            frame = protocol.encode(msg, seq)
            key = (seq, t)
            with self._ack_cv:
                self._pending[key] = None
            written = 0
            try:
                for attempt in range(1 + self.retries):
                    if attempt:
                        self.stats.retries += 1
                    try:
                        with self._lock:
                            self._write(frame)
                    except LinkError:
                        if not written:
                            raise
                        break
                    written += 1
                    deadline = time.monotonic() + self.ack_timeout
                    with self._ack_cv:
                        while self._pending.get(key) is None:
                            left = deadline - time.monotonic()
                            if left <= 0:
                                break
                            self._ack_cv.wait(left)
                        answer = self._pending.get(key)
                    if isinstance(answer, protocol.Ack):
                        return seq
                    if isinstance(answer, protocol.Nack):
                        raise CommandRejected(answer.code, answer.msg_type)
            finally:
                with self._ack_cv:
                    self._pending.pop(key, None)  # a late answer finds nobody waiting
            self.stats.unconfirmed += 1
            raise CommandUnconfirmed(t, seq, written)
