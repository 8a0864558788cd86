"""When hw_node's HEARTBEAT goes out: while the node's executor is alive.

The firmware stops the actuators 500 ms after the last host frame (its watchdog). What it
guards against is a host that can no longer command the robot: a crashed or frozen
process, a lost link -- and a node whose executor no longer runs its callbacks (a
deadlock, a callback that never returns), which can no longer serve ``~/stop`` or a new
command. An executor *timer* sending the heartbeat covers all of these, but also trips on
every executor stall over 500 ms (a loaded machine, a burst of callbacks), and a watchdog
stop mid-gait counts against the trial as the robot's fault. A heartbeat *thread* does
not stall with the executor, but on its own it would keep a robot running under a dead
executor.

So the heartbeat is sent from a thread of its own, gated by the executor's liveness: the
executor ticks the gate (a timer), and the thread sends while the last tick is at most
:data:`EXECUTOR_STALL_LIMIT` old. A stall shorter than that sends every heartbeat; a hung
executor withholds them, and the firmware's watchdog stops the robot
``EXECUTOR_STALL_LIMIT`` + 0.5 s after the hang began.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

#: How long the executor may go without a tick before heartbeats are withheld [s]: four
#: times the firmware's 500 ms watchdog, longer than the stalls a loaded 2-core machine
#: was seen to give (about 0.5-1 s), short enough that a hung node stops its robot within
#: 2.5 s.
EXECUTOR_STALL_LIMIT = 2.0


@dataclass
class LivenessGate:
    """The executor's last tick (monotonic time [s]) and whether a heartbeat may go out.

    Thread-safe: the executor ticks it, the heartbeat thread asks it."""

    limit: float = EXECUTOR_STALL_LIMIT
    last_tick: float = -math.inf
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 0.0):
            raise ValueError(f"the stall limit must be a positive time [s], got {self.limit!r}")

    def tick(self, now: float) -> None:
        """The executor ran a callback at ``now``."""
        with self._lock:
            self.last_tick = max(self.last_tick, now)

    def stalled_for(self, now: float) -> float:
        """Seconds since the last tick at ``now`` (inf: never ticked)."""
        with self._lock:
            return now - self.last_tick

    def alive(self, now: float) -> bool:
        """Whether a heartbeat may go out at ``now``: the last tick is at most
        :attr:`limit` old."""
        return self.stalled_for(now) <= self.limit
