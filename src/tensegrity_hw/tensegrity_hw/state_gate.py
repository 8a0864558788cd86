"""Which firmware STATE frames hw_node republishes, and what their clock says. No ROS,
no I/O: :class:`StateGate` is fed each decoded STATE's ``time_ms`` and
the host's monotonic time.

**Rate cap.** The protocol documents STATE at >= 20 Hz (the emulator and the reference
firmware: 50 Hz, announced in HELLO). A firmware that floods STATE (measured in the audit:
7524 frames in 5 s, all republished, 2.95 s of CPU) is republished at most at
``max_rate`` (hw_node's ``max_state_rate``, default 100 Hz: twice the documented rate),
through a token bucket that lets a short burst of ``burst`` frames through (Bluetooth
delivers frames bunched after a stall) and drops the rest, counted. Every frame is still
decoded and seen by the node (latest state, reconciliation of unconfirmed commands):
only the republishing is capped.

**Time running backwards.** ``time_ms`` is the firmware's uptime (u32, wraps after 49.7
days). A STATE whose time is behind the previous one -- by less than half the u32 range,
so a wrap is not mistaken for it -- means the firmware restarted (a brown-out, a watchdog
reset, a reflash) while the serial link stayed open: its targets and faults were reset,
and any command in flight was lost. Counted (``firmware_time_backwards``) and returned as
a one-line reason for the node to log and put on /diagnostics.
"""
from __future__ import annotations

from dataclasses import dataclass, field

U32 = 1 << 32


@dataclass(frozen=True)
class Verdict:
    publish: bool  #: republish this frame (False: dropped by the rate cap, counted)
    restart: str | None = None  #: why the firmware looks restarted (time ran backwards)


@dataclass
class StateGate:
    max_rate: float = 100.0  #: [Hz] republished STATE frames, at most
    burst: int = 10  #: frames that may pass back to back after a pause
    received: int = 0
    republished: int = 0
    dropped: int = 0
    time_backwards: int = 0
    last_restart: str = ""
    _tokens: float = field(default=-1.0, repr=False)
    _last_now: float | None = field(default=None, repr=False)
    _last_time_ms: int | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.max_rate > 0:
            raise ValueError(f"max_rate must be > 0 Hz, got {self.max_rate}")
        self.burst = max(1, int(self.burst))
        self._tokens = float(self.burst)

    def admit(self, time_ms: int, now: float) -> Verdict:
        """One STATE frame with firmware time ``time_ms`` [ms] arrived at host time ``now``
        [s, monotonic]."""
        self.received += 1
        restart = None
        prev = self._last_time_ms
        if prev is not None:
            back = (prev - time_ms) % U32
            if 0 < back < U32 // 2:
                self.time_backwards += 1
                restart = (f"firmware time ran backwards from {prev / 1000:.3f} s to "
                           f"{time_ms / 1000:.3f} s: the firmware restarted without the link "
                           f"dropping (its targets, faults and any command in flight are gone)")
                self.last_restart = restart
        self._last_time_ms = time_ms
        if self._last_now is not None:
            self._tokens = min(float(self.burst),
                               self._tokens + max(0.0, now - self._last_now) * self.max_rate)
        self._last_now = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            self.republished += 1
            return Verdict(True, restart)
        self.dropped += 1
        return Verdict(False, restart)

    def values(self) -> dict[str, str]:
        """Counters for /diagnostics."""
        return {"states_received": str(self.received),
                "states_republished": str(self.republished),
                "states_dropped_by_rate_cap": str(self.dropped),
                "max_state_rate_Hz": f"{self.max_rate:g}",
                "firmware_time_backwards": str(self.time_backwards),
                "firmware_last_restart": self.last_restart or "none"}
