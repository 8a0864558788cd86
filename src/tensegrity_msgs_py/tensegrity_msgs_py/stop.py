"""Clean stop of a node process on SIGINT / SIGTERM: any number of them, in any phase.

rclpy's own signal handlers shut the context down from a signal thread (an
ExternalShutdownException in whatever thread spins, errors in threads that publish) and
are uninstalled with the context, so a second Ctrl-C raised KeyboardInterrupt in the
middle of the clean-up (``destroy_node`` -> ``TemporaryDirectory.cleanup``, leaving the
twin's temporary directories behind). The nodes therefore start rclpy with
``SignalHandlerOptions.NO`` and install :class:`StopSignals` instead:

* the first signal records a stop request (:attr:`StopSignals.requested`), which the
  node's loop polls (its executor waits are bounded, so it reacts within ~0.1 s);
  inside :meth:`StopSignals.raising` (the eval node's campaign) it also raises
  :class:`Interrupted` in the main thread, once;
* every later signal is only recorded: the clean-up runs to its end; after it
  (:func:`shutdown_rclpy`) they are ignored while the interpreter exits.

``main`` of each node is the process's entry point: it leaves SIGINT/SIGTERM ignored.

Exit codes: the sim and hardware nodes exit 0 after a signal (a normal stop); the eval
node exits ``128 + signal`` (130 for SIGINT, 143 for SIGTERM) after an interrupted
campaign, which resumes when started again.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A stop signal interrupted the work (a KeyboardInterrupt, so that no ``except
    Exception`` swallows it): raised in the main thread by :meth:`StopSignals.raising`
    (``signum`` the signal, the text its name), and in a campaign's trial threads by the
    backends' waits once the campaign was interrupted (``signum`` None, the text what
    was cut short)."""

    def __init__(self, signum: int | None = None, message: str | None = None):
        super().__init__(message if message is not None
                         else signal.Signals(signum).name if signum is not None else "interrupt")
        self.signum = signum


class StopSignals:
    """SIGINT/SIGTERM handlers of one process (install from the main thread)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.event = threading.Event()
        self._raise = False
        self._previous: dict[int, object] = {}

    def install(self) -> "StopSignals":
        for s in STOP_SIGNALS:
            self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced (a command run in-process, e.g.
        by a test, leaves the process as it found it)."""
        for s, h in self._previous.items():
            signal.signal(s, h)  # type: ignore[arg-type]
        self._previous.clear()

    @property
    def name(self) -> str:
        """The first stop signal's name (``SIGTERM``), or ``interrupt``."""
        return signal.Signals(self.signum).name if self.signum is not None else "interrupt"

    def _on_signal(self, signum, frame) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        self.event.set()
        if first and self._raise:
            self._raise = False
            raise Interrupted(signum)

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    @contextmanager
    def raising(self) -> Iterator[None]:
        """Within the block the first stop signal raises :class:`Interrupted` (at once if
        one came before it)."""
        if self.signum is not None:
            raise Interrupted(self.signum)
        self._raise = True
        try:
            yield
        finally:
            self._raise = False

    def exit_code(self, normal: int = 0) -> int:
        """``normal`` when no signal came, else 128 + the signal's number."""
        return normal if self.signum is None else 128 + int(self.signum)


def init_rclpy(args=None) -> StopSignals:
    """Install :class:`StopSignals`, then ``rclpy.init`` without rclpy's signal handlers."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


def ensure_rclpy() -> bool:
    """``rclpy.init`` without rclpy's signal handlers unless a context is already up;
    returns whether this call started it (the caller then shuts it down). Library code
    that needs a context calls this: the process's stop policy is its entry point's
    (:class:`StopSignals`), never rclpy's, whose SIGTERM handler would shut the context
    under a running campaign and leave its trials to run into their timeouts."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    if rclpy.ok():
        return False
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return True


def shutdown_rclpy(stop: StopSignals) -> None:
    """The last step of a node's ``main``: ``rclpy.shutdown`` (keeping our handlers:
    rclpy's uninstall would put the default ones back), then SIGINT/SIGTERM ignored for
    the rest of the process -- the clean-up is done, and the interpreter's finalisation
    resets Python-level handlers to the default, which a late Ctrl-C would die of."""
    import rclpy

    if rclpy.ok():
        rclpy.shutdown(uninstall_handlers=False)
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
