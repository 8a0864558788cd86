"""Worker processes that die with their driver, and a pool that stops at once.

One lifetime policy for every process pool of the project (:class:`.pool.Pool`, which
the local campaign executor, the gait search, the transition model and the studies run
on; the graph executor's sim workers have their own in :mod:`.graph`, the Dask cluster is
closed by the pool):

* a worker ignores SIGINT: a Ctrl-C at the terminal reaches the whole foreground
  process group, but only the driver decides what stops (it kills its workers);
* a worker dies with its driver, whatever killed the driver (kill -9 included): the
  kernel's parent-death signal (``PR_SET_PDEATHSIG``, SIGKILL: a worker blocked writing
  a pipe its dead driver never reads dies too) and, as a second line, a watchdog thread
  that exits the process when its parent is no longer the driver (checked every
  :data:`WATCHDOG_PERIOD` s);
* :func:`kill_pool` ends a pool at once -- its workers killed, pending work cancelled --
  instead of ``shutdown(wait=True)``, which waits for the running trials and, when a
  second Ctrl-C lands inside it, hangs in ``do_wait`` for ever.

No ROS here: the local and Dask executors import no rclpy.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any


#: How often a worker's watchdog checks that its driver is alive [s].
WATCHDOG_PERIOD = 0.5


class LifetimeError(RuntimeError):
    """A worker process could not be started or stopped."""


def _prctl_pdeathsig(sig: int) -> bool:
    """PR_SET_PDEATHSIG for this process; False where it is not available."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(1, int(sig)) == 0  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return False


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCHDOG_PERIOD)
    os._exit(1)  # the driver is gone: nobody will read what this worker makes


def worker_init(parent: int) -> None:
    """Initializer of every pool worker (runs in the worker): ignore SIGINT, die with
    the driver ``parent`` (its pid)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _prctl_pdeathsig(signal.SIGKILL)
    if os.getppid() != parent:  # the driver died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="driver-watchdog").start()


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes (PyBullet state never forks) that ignore
    SIGINT and die with this process."""
    return ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                               initializer=worker_init, initargs=(os.getpid(),))


def kill_pool(ex: Any) -> None:
    """End a ProcessPoolExecutor now: kill its worker processes, cancel what is pending,
    and reap them (the finished results the driver already took are unaffected)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError):  # already gone
            pass
    ex.shutdown(wait=True, cancel_futures=True)
    for p in procs:
        p.join(5.0)
