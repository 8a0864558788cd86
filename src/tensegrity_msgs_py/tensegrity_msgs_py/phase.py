"""When a gait phase has ended: the executor's settle rule, and its form on the wire.

A phase is one actuator command and the wait after it. The gait executor looks at the
robot every ``poll`` s of backend time; the phase has ended when the actuators have
moved and stopped again (|rate| < :data:`STOPPED_RATE`; if nothing moves within
:data:`NO_MOTION_GRACE`, it stops waiting for motion) and the robot reports settled at
or after that instant; it has timed out once the time since the command passes the
phase's limit. :class:`PhaseRule` is that rule, looked at one state at a time.

One home for it: the executor evaluates it on what the backend reports after each look
(in-process twin, hardware node, a free-running sim node), and a lock-stepped sim node
evaluates it on the very states it publishes, at the same instants, when a client asks
it to run a whole phase (:data:`PHASE_REQUEST_FIELDS` on ``~/step``): one request per
window of looks instead of one per look, with the same decisions, since both sides feed
the rule the same floats (the states' messages carry them as float64).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

from .interfaces import ActuatorState, RobotState

#: An actuator with |rate| below this has stopped [m/s].
STOPPED_RATE = 1e-4
#: An actuator faster than this is moving [m/s].
MOVING_RATE = 1e-3
#: If no actuator moves within this time after a command, the phase does not wait for
#: motion any longer (actuation factor ~0, or a robot that ignored the command) [s].
NO_MOTION_GRACE = 1.0
#: Times are compared as integer nanoseconds, equal within this [ns]: a decision must not
#: depend on where the trial sits on the backend's clock (1 us, far below a physics step).
TIME_EPS_NS = 1000

#: What a look decides (None: the phase goes on).
DONE = "done"  #: the actuators stopped and the robot settled
MOVING = "moving"  #: timed out: the actuators were still moving
UNSETTLED = "unsettled"  #: timed out: the actuators stopped, the robot did not settle
REJECTED = "rejected"  #: the robot rejected the phase's command
#: (wire only) a window of looks ran out before the phase ended: ask again to go on
CONTINUE = "continue"
#: (wire only) the node cannot go on with the phase named (none in progress: it was reset,
#: or lock-step was switched on again); the reason says so
REFUSED = "refused"
VERDICTS = (DONE, MOVING, UNSETTLED, REJECTED, CONTINUE, REFUSED)


class PhaseError(ValueError):
    """A phase request or reply that breaks the wire form; the text says what to fix."""


def ns(t: float) -> int:
    """A backend time [s] as integer nanoseconds (how every side rounds it)."""
    return int(round(t * 1e9))


@dataclass
class PhaseRule:
    """The settle rule of one phase: the command went out at ``t_cmd`` [s, backend time],
    the phase may last ``limit`` [s]. :meth:`look` takes the state after each look."""

    t_cmd: float
    limit: float
    moved: bool = False  #: an actuator was seen moving since the command
    t_stop: int | None = None  #: [ns] since when every actuator has stood still

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_cmd) and self.t_cmd >= 0.0):
            raise PhaseError(f"a phase's command time must be a time >= 0 [s], got {self.t_cmd!r}")
        if not (math.isfinite(self.limit) and self.limit > 0.0):
            raise PhaseError(f"a phase's limit must be a positive time [s], got {self.limit!r}")
        self._cmd_ns = ns(self.t_cmd)
        self._deadline_ns = self._cmd_ns + ns(self.limit)
        self._grace_ns = self._cmd_ns + ns(NO_MOTION_GRACE)

    def look(self, now: float, rates_stamp_ns: int | None, rates, settled: bool | None,
             settled_stamp_ns: int | None) -> str | None:
        """What the look at backend time ``now`` [s] decides: None (go on), DONE, MOVING
        or UNSETTLED. ``rates`` [m/s] are the actuator rates stamped ``rates_stamp_ns``,
        ``settled`` the robot's word stamped ``settled_stamp_ns`` (None: no state yet)."""
        eps = TIME_EPS_NS
        now_ns = ns(now)
        if rates_stamp_ns is not None and rates_stamp_ns >= self._cmd_ns - eps:
            speeds = [abs(r) for r in rates]
            self.moved = self.moved or any(s > MOVING_RATE for s in speeds)
            # a command takes a moment to reach the robot: "stopped" only counts after
            # motion was seen, or once the grace period passed without any
            if all(s < STOPPED_RATE for s in speeds) and (self.moved or now_ns >= self._grace_ns - eps):
                self.t_stop = self.t_stop if self.t_stop is not None else rates_stamp_ns
            else:
                self.t_stop = None
        if (self.t_stop is not None and settled_stamp_ns is not None and settled
                and settled_stamp_ns >= self.t_stop - eps):
            return DONE
        if now_ns > self._deadline_ns + eps:
            return MOVING if self.t_stop is None else UNSETTLED
        return None

    def look_at(self, now: float, actuators: ActuatorState | None,
                robot: RobotState | None) -> str | None:
        """:meth:`look` at the robot's actuator and robot state (None: none yet), as a
        backend reports them and a sim node publishes them."""
        return self.look(now, actuators.stamp_ns if actuators is not None else None,
                         actuators.rates if actuators is not None else (),
                         robot.settled if robot is not None else None,
                         robot.stamp_ns if robot is not None else None)

    def same_phase(self, t_cmd: float, limit: float) -> bool:
        return t_cmd == self.t_cmd and limit == self.limit


# ---- on the wire: a lock-step phase request on ~/step, its reply on ~/phase --------------
#: A phase request on ``~/step`` (std_msgs/Float64MultiArray), in this order: the look
#: period [s], the commands sent so far (whole), the phase's command time [s], its limit
#: [s], the most looks to run before replying (whole >= 1), the request's id (whole), and
#: 1 to go on with the phase in progress (0: a new phase). A plain step is the first two.
PHASE_REQUEST_FIELDS = ("poll", "commands", "t_cmd", "limit", "looks", "id", "resume")


@dataclass(frozen=True)
class PhaseRequest:
    poll: float
    commands: int
    t_cmd: float
    limit: float
    looks: int
    id: int
    resume: bool

    def data(self) -> list[float]:
        return [float(self.poll), float(self.commands), float(self.t_cmd), float(self.limit),
                float(self.looks), float(self.id), 1.0 if self.resume else 0.0]

    @classmethod
    def parse(cls, data: list[float]) -> PhaseRequest:
        """From the request's floats; raises PhaseError naming what is wrong."""
        if len(data) != len(PHASE_REQUEST_FIELDS):
            raise PhaseError(f"a phase request has {len(PHASE_REQUEST_FIELDS)} values "
                             f"[{', '.join(PHASE_REQUEST_FIELDS)}], got {len(data)}")
        if not all(math.isfinite(x) for x in data):
            raise PhaseError(f"a phase request's values must be finite, got {data!r}")
        poll, commands, t_cmd, limit, looks, rid, resume = data
        for name, v, least in (("commands", commands, 0), ("looks", looks, 1), ("id", rid, 0)):
            if v != int(v) or v < least:
                raise PhaseError(f"a phase request's {name} must be a whole number >= {least}, "
                                 f"got {v!r}")
        if poll <= 0:
            raise PhaseError(f"a phase request's poll must be a positive time [s], got {poll!r}")
        if resume not in (0.0, 1.0):
            raise PhaseError(f"a phase request's resume must be 0 or 1, got {resume!r}")
        PhaseRule(t_cmd, limit)  # the same checks as the rule's
        return cls(poll, int(commands), t_cmd, limit, int(looks), int(rid), resume == 1.0)


@dataclass(frozen=True)
class PhaseReply:
    """The sim node's answer to a phase request (std_msgs/String, JSON): the request's
    ``id``, the ``verdict`` (one of :data:`VERDICTS`), the stamp [ns] of the state it
    ended at (the last look's), the looks it ran, and for REJECTED and REFUSED the
    reason."""

    id: int
    verdict: str
    end_ns: int
    looks: int
    reason: str = ""

    def text(self) -> str:
        return json.dumps({"id": self.id, "verdict": self.verdict, "end_ns": self.end_ns,
                           "looks": self.looks, "reason": self.reason})

    @classmethod
    def parse(cls, text: str) -> PhaseReply:
        try:
            d = json.loads(text)
            reply = cls(int(d["id"]), str(d["verdict"]), int(d["end_ns"]), int(d["looks"]),
                        str(d.get("reason", "")))
        except (ValueError, TypeError, KeyError) as e:
            raise PhaseError(f"unreadable phase reply {text[:80]!r}: {e}") from None
        if reply.verdict not in VERDICTS:
            raise PhaseError(f"phase reply verdict {reply.verdict!r} is none of {VERDICTS}")
        return reply
