"""The emulated robot's placement channel: how a program playing the operator puts the
emulator's twin on a face, as a person puts the physical robot down (docs/hardware.md).

A Unix socket the emulator listens on (``stm32_emulator --twin --operator-socket
PATH``), one text line per request and per reply:

* ``place FACE`` -> ``placed FACE`` once the twin rests on FACE (the hidden robot, if
  any, has drawn that trial), or ``error REASON``;
* ``face`` -> ``face FACE``: the face the twin rests on, what an operator sees.

The serial link stays the only path of commands and state: this channel does only what
an operator's hands and eyes do.
"""
from __future__ import annotations

import os
import socket
import time
from typing import Callable

#: The longest request or reply line [bytes].
MAX_LINE = 256


class PlacementError(RuntimeError):
    """The emulator refused a request, or did not answer in time."""


class PlacementServer:
    """The emulator's end: non-blocking, polled from its loop (``fileno()`` for select)."""

    def __init__(self, path: str):
        self.path = path
        if os.path.exists(path):
            os.unlink(path)  # a socket a previous emulator left behind
        self._server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._server.bind(path)
        self._server.listen(4)
        self._server.setblocking(False)
        self._clients: dict[socket.socket, bytes] = {}

    def filenos(self) -> list[int]:
        return [self._server.fileno(), *(c.fileno() for c in self._clients)]

    def poll(self, handle: Callable[[str], str]) -> None:
        """Accept, read what has come, and answer every complete line with
        ``handle(line)`` (the reply, without its newline)."""
        try:
            conn, _ = self._server.accept()
            conn.setblocking(False)
            self._clients[conn] = b""
        except BlockingIOError:
            pass
        for conn in list(self._clients):
            try:
                data = conn.recv(4096)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(conn)
                continue
            buf = self._clients[conn] + data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                reply = handle(line.decode("utf-8", "replace").strip())
                try:
                    conn.setblocking(True)
                    conn.sendall(reply.encode()[:MAX_LINE - 1] + b"\n")
                    conn.setblocking(False)
                except OSError:
                    self._drop(conn)
                    break
            else:
                if len(buf) > MAX_LINE:
                    self._drop(conn)  # not this protocol
                    continue
                self._clients[conn] = buf

    def _drop(self, conn: socket.socket) -> None:
        self._clients.pop(conn, None)
        conn.close()

    def close(self) -> None:
        for conn in list(self._clients):
            self._drop(conn)
        self._server.close()
        try:
            os.unlink(self.path)
        except OSError:
            pass


def handle_request(line: str, place: Callable[[str], None], face: Callable[[], str],
                   faces: frozenset[str]) -> str:
    """The emulator's answer to one request line (see the module)."""
    words = line.split()
    if words == ["face"]:
        return f"face {face()}"
    if len(words) == 2 and words[0] == "place":
        if words[1] not in faces:
            return f"error no face {words[1]!r} (one of {', '.join(sorted(faces))})"
        try:
            place(words[1])
        except Exception as e:  # noqa: BLE001 - the twin's own failure, said to the operator
            return f"error placing on {words[1]}: {e}"
        return f"placed {words[1]}"
    return f"error unknown request {line[:40]!r} (place FACE, face)"


class PlacementClient:
    """The operator's end, a context manager: :meth:`place` and :meth:`face` block until
    the emulator answers, at most ``timeout`` s [s]."""

    def __init__(self, path: str, timeout: float = 60.0):
        self.path, self.timeout = path, timeout
        self._sock: socket.socket | None = None
        self._buf = b""

    def __enter__(self) -> "PlacementClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _request(self, line: str) -> str:
        try:
            if self._sock is None:
                self._sock = self._connect()
            self._sock.sendall(line.encode() + b"\n")
            while b"\n" not in self._buf:
                data = self._sock.recv(4096)
                if not data:
                    raise PlacementError(f"the emulator at {self.path} closed the channel")
                self._buf += data
        except OSError as e:
            self.close()
            raise PlacementError(f"no answer from the emulator at {self.path}: {e}") from None
        reply, self._buf = self._buf.split(b"\n", 1)
        text = reply.decode("utf-8", "replace")
        if text.startswith("error "):
            raise PlacementError(text[len("error "):])
        return text

    def _connect(self) -> socket.socket:
        """A connection, retried while the emulator is still starting (no socket yet)."""
        deadline = time.monotonic() + self.timeout
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.settimeout(self.timeout)
            try:
                sock.connect(self.path)
                return sock
            except (FileNotFoundError, ConnectionRefusedError):
                sock.close()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def place(self, face: str) -> None:
        """Put the robot on ``face``; returns once it rests there."""
        reply = self._request(f"place {face}")
        if reply != f"placed {face}":
            raise PlacementError(f"unexpected reply {reply!r}")

    def face(self) -> str:
        """The face the robot rests on."""
        reply = self._request("face")
        if not reply.startswith("face "):
            raise PlacementError(f"unexpected reply {reply!r}")
        return reply[len("face "):]

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._buf = b""
