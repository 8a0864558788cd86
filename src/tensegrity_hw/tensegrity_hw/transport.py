"""Host side of the serial link, on pyserial's ``serial_for_url``: one code path for
``/dev/rfcomm0`` (Bluetooth SPP), ``/dev/ttyUSB*``, ``/dev/pts/N``, ``socket://host:port``
and ``loop://``.

A reader thread decodes frames and hands STATE/HELLO to a callback; commands that need an
answer (SET_TARGETS, STOP) wait for their ACK and are resent (same seq) up to
``retries`` times; the link reconnects with exponential back-off after an I/O error.
Use as a context manager.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable

import serial

from . import protocol as P


class LinkError(RuntimeError):
    """The link is down, or a command was not acknowledged."""


class CommandRejected(LinkError):
    """The firmware answered a command with NACK."""

    def __init__(self, code: int, msg_type: int):
        self.code = code
        try:
            name = P.NackCode(code).name
        except ValueError:
            name = f"code {code}"
        super().__init__(f"firmware rejected {P.MsgType(msg_type).name}: {name}")


@dataclass
class LinkStats:
    frames: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    discarded: int = 0
    retries: int = 0
    reconnects: int = 0


class SerialLink:
    def __init__(self, url: str, on_frame: Callable[[P.Frame], None], baudrate: int = 115200,
                 ack_timeout: float = 0.1, retries: int = 3, on_state_change=None):
        self.url = url
        self.baudrate = baudrate
        self.on_frame = on_frame
        self.on_state_change = on_state_change or (lambda up, why: None)
        self.ack_timeout = ack_timeout
        self.retries = retries
        self.stats = LinkStats()
        self._port = None
        self._seq = 0
        self._lock = threading.Lock()
        self._acks: dict[int, P.Message] = {}
        self._ack_cv = threading.Condition()
        self._stop = threading.Event()
        self._up = False
        self._decoder = P.Decoder()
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
        return self._up

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a broken port may fail any way
                pass

    def _set_up(self, up: bool, why: str) -> None:
        if up != self._up:
            self._up = up
            self._guard(self.on_state_change, up, why)

    @staticmethod
    def _guard(fn, *args) -> None:
        """Run a user callback; its bugs must not kill the link thread."""
        try:
            fn(*args)
        except Exception:  # noqa: BLE001
            import traceback

            traceback.print_exc()

    def _run(self) -> None:
        backoff = 0.2
        while not self._stop.is_set():
            if self._port is None:
                try:
                    self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05)
                    self._decoder = P.Decoder()
                    self._set_up(True, f"connected to {self.url}")
                    backoff = 0.2
                    self.send(P.HelloRequest())
                except (serial.SerialException, OSError, ValueError) as e:
                    self._set_up(False, f"cannot open {self.url}: {e}")
                    self._stop.wait(backoff)
                    backoff = min(5.0, backoff * 2)
                    self.stats.reconnects += 1
                    continue
            try:
                data = self._port.read(4096)
            except (serial.SerialException, OSError, TypeError) as e:
                self._close_port()
                self._set_up(False, f"link lost: {e}")
                continue
            if not data:
                continue
            for frame in self._decoder.feed(data):
                self.stats.frames += 1
                m = frame.message
                if isinstance(m, (P.Ack, P.Nack)):
                    with self._ack_cv:
                        self._acks[m.seq] = m
                        self._ack_cv.notify_all()
                else:
                    self._guard(self.on_frame, frame)
            d = self._decoder
            self.stats.crc_errors, self.stats.bad_frames, self.stats.discarded = \
                d.crc_errors, d.bad_frames, d.discarded

    # ---- sending --------------------------------------------------------------------------
    def send(self, msg: P.Message) -> int:
        """Send without waiting for an answer; returns the seq used."""
        with self._lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            self._write(P.encode(msg, seq))
        return seq

    def _write(self, frame: bytes) -> None:
        port = self._port
        if port is None:
            raise LinkError(f"link to {self.url} is down")
        try:
            port.write(frame)
        except (serial.SerialException, OSError) as e:
            raise LinkError(f"write to {self.url} failed: {e}") from None

    def command(self, msg: P.Message) -> None:
        """Send a command and wait for its ACK, resending the same frame on silence.

        Raises CommandRejected on NACK and LinkError when no ACK came after the retries."""
        with self._lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
        frame = P.encode(msg, seq)
        for attempt in range(1 + self.retries):
            if attempt:
                self.stats.retries += 1
            with self._lock:
                self._write(frame)
            deadline = time.monotonic() + self.ack_timeout
            with self._ack_cv:
                while seq not in self._acks:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._ack_cv.wait(left)
                answer = self._acks.pop(seq, None)
            if isinstance(answer, P.Ack):
                return
            if isinstance(answer, P.Nack):
                raise CommandRejected(answer.code, answer.msg_type)
        raise LinkError(f"no ACK for {type(msg).__name__} after {1 + self.retries} tries")
