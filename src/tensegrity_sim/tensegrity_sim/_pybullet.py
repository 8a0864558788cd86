"""PyBullet, imported without its "pybullet build time: ..." line.

The extension module prints its build date on C-level stderr when it is imported; every
command of this project would start with that line (and a campaign's logs with one per
worker). Import it here, with file descriptor 2 sent to /dev/null for the import only.
"""
from __future__ import annotations

import ctypes
import os
import sys
from contextlib import contextmanager


@contextmanager
def quiet_c_stderr():
    """Send file descriptor 2 to /dev/null for the duration; Python's own buffered stderr
    is flushed first and kept, what C buffered meanwhile is flushed into /dev/null."""
    try:
        libc = ctypes.CDLL(None)
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, AttributeError, ValueError):  # pragma: no cover - no stdout / libc
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                libc.fflush(None)
    finally:
        os.dup2(saved, 2)
        os.close(saved)


with quiet_c_stderr():
    import pybullet as pb

__all__ = ["pb", "quiet_c_stderr"]
