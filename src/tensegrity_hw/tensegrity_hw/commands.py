"""What happens to an actuator command between the topic and the wire (pure logic).

* :class:`CommandSlot` -- latest wins: the node sends one SET_TARGETS at a time; a command
  that arrives while another is on the wire replaces the one waiting (if any), which is
  counted as superseded, never silently lost.
* :class:`Reconciler` -- a command whose ACK never came may have been applied (the ACK was
  lost) or not (the command was lost): STATE decides, in firmware time.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

from . import protocol

#: An actuator within this of its target is there [m] (5 wire units).
ARRIVAL_TOLERANCE = 5e-4
#: Firmware time after the first STATE past the last try before "nothing moves" counts [ms]
#: (the firmware applies a command at once, so its STATE already shows the moving bits).
STILL_GRACE_MS = 100
#: Extra firmware time allowed beyond distance / speed before giving up [ms].
TRAVEL_MARGIN_MS = 1000

Targets = dict[int, tuple[float, float]]


class CommandSlot:
    """A one-place, latest-wins queue between the command callback and the sender."""

    def __init__(self):
        self._cv = threading.Condition()
        self._item: Targets | None = None
        self.received = 0
        self.superseded = 0

    def put(self, targets: Targets) -> bool:
        """Offer a command; True when it replaced one still waiting (now superseded)."""
        with self._cv:
            self.received += 1
            replaced = self._item is not None
            if replaced:
                self.superseded += 1
            self._item = dict(targets)
            self._cv.notify_all()
            return replaced

    def take(self, timeout: float) -> Targets | None:
        with self._cv:
            if self._item is None:
                self._cv.wait(timeout)
            item, self._item = self._item, None
            return item

    def clear(self) -> bool:
        """Drop the waiting command (a STOP or reset overrides it); True if there was one."""
        with self._cv:
            dropped = self._item is not None
            if dropped:
                self.superseded += 1
            self._item = None
            return dropped


@dataclass
class Reconciler:
    """Decides from STATE frames whether an unconfirmed SET_TARGETS is in effect.

    ``observe`` returns None while undecided, then a verdict: ``"applied"`` when every
    addressed actuator is at its target; ``"not applied"`` when, at least
    ``STILL_GRACE_MS`` of firmware time after the first STATE it saw, an addressed
    actuator is away from its target and not moving, or the travel time has passed.
    """
    targets: Targets
    first_ms: int | None = None
    deadline_ms: int | None = None
    detail: str = field(default="", init=False)

    def observe(self, s: protocol.State) -> str | None:
        off = [i for i, (L, _) in self.targets.items()
               if abs(s.lengths[i] - L) > ARRIVAL_TOLERANCE]
        where = ", ".join(f"A{i + 1} at {s.lengths[i] * 1e3:.1f} mm (target "
                          f"{self.targets[i][0] * 1e3:.1f} mm)" for i in sorted(self.targets))
        if not off:
            self.detail = f"STATE shows {where}"
            return "applied"
        if self.first_ms is None:
            self.first_ms = s.time_ms
            travel = max(abs(s.lengths[i] - L) / max(v, protocol.SPEED_UNIT)
                         for i, (L, v) in self.targets.items())
            self.deadline_ms = s.time_ms + int(travel * 1e3) + TRAVEL_MARGIN_MS
        assert self.first_ms is not None and self.deadline_ms is not None  # set above
        elapsed = (s.time_ms - self.first_ms) & 0xFFFFFFFF
        still = not any(s.moving >> i & 1 for i in off)
        if (still and elapsed >= STILL_GRACE_MS) or \
                ((s.time_ms - self.deadline_ms) & 0xFFFFFFFF) < 0x80000000:
            self.detail = f"STATE shows {where}" + (", not moving" if still else "")
            return "not applied"
        return None
