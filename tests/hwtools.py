"""Helpers the hardware tests share (the ``hw`` fixture built from them is in conftest.py):
the firmware emulator and the hw node as processes, a process's output as it comes, the
hw node's diagnostics, the firmware's replies decoded, and the documented blocks of
docs/stm32_protocol.md."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

from tensegrity_hw import protocol

PROTOCOL_DOC = Path(__file__).resolve().parents[1] / "docs" / "stm32_protocol.md"


def start_emulator(*args: str) -> tuple[subprocess.Popen, str]:
    """The firmware emulator (``python -m tensegrity_hw.emulator ARGS``) and the pty path
    it printed."""
    proc = subprocess.Popen([sys.executable, "-m", "tensegrity_hw.emulator", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    path = proc.stdout.readline().strip()
    assert path, proc.stderr.read()
    return proc, path


def start_hw_node(namespace: str, port: str, *params: str) -> subprocess.Popen:
    """The hw node in ``namespace`` on serial ``port``, with ``name:=value`` parameters."""
    cmd = [sys.executable, "-m", "tensegrity_hw.hw_node", "--ros-args", "-r", f"__ns:={namespace}",
           "-p", f"port:={port}"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def frames(data: bytes):
    """The messages in ``data`` (bytes a firmware sent), decoded."""
    return [f.message for f in protocol.Decoder().feed(data)]


class Output:
    """Collects a process's output lines as they come."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line)

    def wait_for(self, text: str, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            time.sleep(0.05)
        return False

    def join(self, timeout: float = 30.0) -> None:
        """Wait until the stream ended (the process and every holder of its pipe exited),
        so that ``text`` has all of it."""
        self._t.join(timeout)

    @property
    def text(self) -> str:
        return "".join(self.lines)


def values(status) -> dict[str, str]:
    """A DiagnosticStatus's key/value pairs."""
    return {kv.key: kv.value for kv in status.values}


def latest(client, suffix: str):
    """The last diagnostic status ``client`` (a SimClient) saw whose name ends in
    ``suffix``, or None."""
    found = [d for d in client.diagnostics if d.name.endswith(suffix)]
    return found[-1] if found else None


def doc_block(marker: str) -> list[str]:
    """The lines of the code block after ``<!-- marker -->`` in docs/stm32_protocol.md."""
    text = PROTOCOL_DOC.read_text().split(f"<!-- {marker} -->", 1)[1]
    return text.split("```", 2)[1].strip().splitlines()
