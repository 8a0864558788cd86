"""``--scheduler`` that is not a Dask scheduler (issue 21, item 8): real servers on
127.0.0.1 (an http.server, a service that greets with its own banner, one that sends
junk, a closed port) and addresses Dask cannot use. Each is refused with one line naming
the address, in seconds; a real scheduler is accepted."""
from __future__ import annotations

import http.server
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tensegrity_eval.runtime.scheduler_probe import SchedulerProbeError, probe_scheduler

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
#: a generous bound for "it answered" (the probe's own deadline is 5 s): a hang fails it
HANG = 90


@pytest.fixture
def http_server():
    """A real HTTP server on 127.0.0.1 (it waits for a request: it never speaks first)."""
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()
    srv.server_close()


def _talker(payload: bytes):
    """A TCP service on 127.0.0.1 that sends ``payload`` to each client and keeps the
    connection open (as an SSH or SMTP server greets)."""
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(8)
    conns: list[socket.socket] = []

    def serve():
        while True:
            try:
                c, _ = lsock.accept()
            except OSError:
                return
            conns.append(c)
            try:
                c.sendall(payload)
            except OSError:
                pass

    threading.Thread(target=serve, daemon=True).start()
    return lsock, conns


@pytest.fixture
def banner_service():
    lsock, conns = _talker(b"SSH-2.0-OpenSSH_9.6p1 Ubuntu-3ubuntu13\r\n")
    yield f"tcp://127.0.0.1:{lsock.getsockname()[1]}"
    lsock.close()
    for c in conns:
        c.close()


@pytest.fixture
def junk_service():
    lsock, conns = _talker(bytes(range(256)) * 4)
    yield f"127.0.0.1:{lsock.getsockname()[1]}"
    lsock.close()
    for c in conns:
        c.close()


@pytest.fixture
def closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    return f"tcp://127.0.0.1:{port}"


def _campaign(scheduler: str, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness", "--executor",
         "dask", "--scheduler", scheduler, "--samples", "1", "--gaits", "1", "--workers", "1",
         "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=HANG, cwd=ROOT, env=dict(os.environ))


def _one_line(p: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in p.stderr, p.stderr
    assert len(lines) == 1, p.stderr
    return lines[0]


def test_an_http_server_as_scheduler_is_refused_in_seconds_with_one_line(http_server, tmp_path):
    p = _campaign(http_server, tmp_path / "out")
    assert p.returncode == 1
    line = _one_line(p)
    assert line.startswith("tensegrity-eval campaign: the service at " + http_server)
    assert "not a Dask scheduler" in line and "sent no Dask handshake" in line
    assert not list((tmp_path / "out").glob("trials/*.mcap"))


def test_another_tcp_service_as_scheduler_is_refused_naming_what_it_sent(banner_service,
                                                                           tmp_path):
    p = _campaign(banner_service, tmp_path / "out")
    assert p.returncode == 1
    line = _one_line(p)
    assert f"the service at {banner_service} is not a Dask scheduler" in line
    assert "SSH-2.0" in line and "EiB" not in line


def test_a_service_sending_junk_is_not_a_dask_scheduler(junk_service):
    with pytest.raises(SchedulerProbeError, match="is not a Dask scheduler: it sent"):
        probe_scheduler(junk_service)


@pytest.mark.parametrize("address, says", [
    ("garbage", "'garbage' is not a scheduler address: expected tcp://HOST:PORT"),
    ("inproc://x", "an inproc:// scheduler lives inside the process that made it"),
    ("tcp://127.0.0.1:99999", "the port is not a number in 1..65535"),
    ("http://127.0.0.1:8787/status", "the http:// protocol is not supported"),
    ("tcp://", "names no host"),
])
def test_an_address_dask_cannot_use_is_one_line_naming_it(address, says, tmp_path):
    p = _campaign(address, tmp_path / "out")
    assert p.returncode == 1
    line = _one_line(p)
    assert says in line, line


def test_a_closed_port_is_refused_naming_the_address(closed_port, tmp_path):
    p = _campaign(closed_port, tmp_path / "out")
    assert p.returncode == 1
    line = _one_line(p)
    assert f"no Dask scheduler answered at {closed_port}: Connection refused" in line


def test_an_unresolvable_host_is_refused_naming_it():
    with pytest.raises(SchedulerProbeError, match="cannot resolve host 'no-such-host.invalid'"):
        probe_scheduler("tcp://no-such-host.invalid:8786")


def test_a_real_dask_scheduler_passes_the_check():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        assert probe_scheduler(address) == address
        assert probe_scheduler(address.removeprefix("tcp://")) == address
