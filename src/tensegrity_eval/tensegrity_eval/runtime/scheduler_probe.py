"""Is ``--scheduler`` a Dask scheduler? A check that answers within seconds, before
``distributed.Client`` is given the address.

``distributed.Client(address, timeout=...)`` bounds only the TCP connect: a service that
accepts the connection and then says nothing (an HTTP server, the Dask *dashboard* on
:8787) keeps it waiting for the handshake for ever; one that sends other bytes has them
read as a Dask frame length (``Unable to allocate 3.07 EiB``); ``garbage`` or
``inproc://x`` end in a ValueError traceback. :func:`probe_scheduler` instead

1. parses the address: ``tcp://HOST:PORT``, ``HOST:PORT`` or ``tcp://HOST`` (Dask's
   port 8786); ``tls://HOST:PORT`` is passed on after a TCP connect (its handshake
   needs the user's Dask security configuration); anything else is refused;
2. connects with one deadline for everything (``timeout``, 5 s by default);
3. reads what the peer sends first: a Dask scheduler sends its handshake at once (an
   8-byte little-endian length, then msgpack frames holding a dict with ``python`` and
   ``pickle-protocol``, :meth:`distributed.comm.core.Listener.on_connection`), so a
   peer that sends nothing, closes, or sends anything else is not one.

Every refusal is a :class:`SchedulerProbeError` whose text is one line naming the
address and what was found there.
"""
from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

#: Dask's default scheduler port (``dask scheduler``), used for ``tcp://HOST``.
DASK_SCHEDULER_PORT = 8786
#: Seconds the whole check may take (resolve, connect, handshake) [s].
PROBE_TIMEOUT = 5.0
#: Largest handshake accepted [bytes]; a real one is ~100 bytes.
MAX_HANDSHAKE = 64 * 1024


class SchedulerProbeError(ValueError):
    """The address is not a Dask scheduler this campaign can use; one line says why."""


@dataclass(frozen=True)
class SchedulerAddress:
    scheme: str  #: "tcp" or "tls"
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


_HINT = "expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786"


def parse_scheduler_address(address: str) -> SchedulerAddress:
    """``tcp://HOST:PORT`` / ``HOST:PORT`` / ``tcp://HOST`` / ``tls://HOST:PORT`` ->
    :class:`SchedulerAddress`; anything else raises :class:`SchedulerProbeError`."""
    text = address.strip()
    if not text:
        raise SchedulerProbeError(f"--scheduler is empty: {_HINT}")
    if "://" not in text:
        if ":" not in text:
            raise SchedulerProbeError(f"--scheduler {address!r} is not a scheduler address: "
                                      f"{_HINT}")
        text = "tcp://" + text
    parts = urlsplit(text)
    scheme = parts.scheme.lower()
    if scheme == "inproc":
        raise SchedulerProbeError(
            f"--scheduler {address!r}: an inproc:// scheduler lives inside the process that "
            f"made it and cannot be reached from this one; {_HINT}")
    if scheme not in ("tcp", "tls"):
        raise SchedulerProbeError(f"--scheduler {address!r}: the {scheme}:// protocol is not "
                                  f"supported here; {_HINT}")
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise SchedulerProbeError(f"--scheduler {address!r} is not a scheduler address "
                                  f"(it has a path, query or user part): {_HINT}")
    try:
        port = parts.port
    except ValueError:
        raise SchedulerProbeError(f"--scheduler {address!r}: the port is not a number in "
                                  f"1..65535; {_HINT}") from None
    host = parts.hostname or ""
    if not host:
        raise SchedulerProbeError(f"--scheduler {address!r} names no host: {_HINT}")
    if port == 0:
        raise SchedulerProbeError(f"--scheduler {address!r}: port 0 is not a listening port; "
                                  f"{_HINT}")
    return SchedulerAddress(scheme, host, port or DASK_SCHEDULER_PORT)


def _recv_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    """Up to ``n`` bytes, fewer when the peer closes or the deadline passes."""
    buf = b""
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(buf))
        except socket.timeout:
            break
        if not chunk:
            break
        buf += chunk
    return buf


def _is_dask_handshake(payload: bytes) -> bool:
    """True when ``payload`` (after the 8-byte length) decodes as Dask frames holding the
    handshake dict."""
    try:
        from distributed.protocol import loads
        from distributed.protocol.utils import unpack_frames

        msg = loads(unpack_frames(payload), deserialize=False)
    except Exception:  # noqa: BLE001 - any decode failure means "not a Dask handshake"
        return False
    return isinstance(msg, dict) and "python" in msg and "pickle-protocol" in msg


def probe_scheduler(address: str, timeout: float = PROBE_TIMEOUT) -> str:
    """Check that a Dask scheduler answers at ``address`` within ``timeout`` seconds in
    all; returns the normalised address (``tcp://HOST:PORT``) for ``distributed.Client``.
    Raises :class:`SchedulerProbeError` (one line) for anything else."""
    addr = parse_scheduler_address(address)
    url = addr.url
    deadline = time.monotonic() + timeout
    try:
        infos = socket.getaddrinfo(addr.host, addr.port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise SchedulerProbeError(f"no Dask scheduler at {url}: cannot resolve host "
                                  f"{addr.host!r} ({e.strerror})") from None
    family, kind, proto, _, sockaddr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.settimeout(max(0.1, deadline - time.monotonic()))
        try:
            sock.connect(sockaddr)
        except socket.timeout:
            raise SchedulerProbeError(f"no Dask scheduler answered at {url}: no TCP answer "
                                      f"within {timeout:g} s") from None
        except OSError as e:
            raise SchedulerProbeError(f"no Dask scheduler answered at {url}: "
                                      f"{e.strerror or e} (is `dask scheduler` running "
                                      f"there?)") from None
        if addr.scheme == "tls":
            return url  # the TLS handshake needs the user's Dask security settings
        head = _recv_exactly(sock, 8, deadline)
        if not head:
            late = time.monotonic() >= deadline
            what = (f"accepted the connection but sent no Dask handshake within {timeout:g} s"
                    if late else "closed the connection without a Dask handshake")
            raise SchedulerProbeError(
                f"the service at {url} is not a Dask scheduler: it {what} (an HTTP server? "
                f"the Dask dashboard is on :8787, the scheduler on :{DASK_SCHEDULER_PORT})")
        if len(head) < 8:
            raise SchedulerProbeError(f"the service at {url} is not a Dask scheduler: it sent "
                                      f"{head!r} and no more")
        (n,) = struct.unpack("<Q", head)
        if not 0 < n <= MAX_HANDSHAKE:
            raise SchedulerProbeError(f"the service at {url} is not a Dask scheduler: it sent "
                                      f"{head!r}... instead of a Dask handshake")
        payload = _recv_exactly(sock, n, deadline)
        if len(payload) < n or not _is_dask_handshake(payload):
            raise SchedulerProbeError(
                f"the service at {url} is not a compatible Dask scheduler: its first "
                f"{8 + len(payload)} bytes ({(head + payload)[:24]!r}...) are not a Dask "
                f"handshake")
        return url
    finally:
        sock.close()
