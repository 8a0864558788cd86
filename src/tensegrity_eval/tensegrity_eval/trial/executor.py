"""The gait executor: runs one rolling gait through a :class:`~.backend.Backend`.

It speaks only the actuator-command and state interfaces, so the same code runs a gait
on the twin (in-process or as a ROS node) and on the hardware node. Phases:

1. ``actuate`` -- command the used actuators to 200 mm + dL at 14 mm/s; wait until the
   actuators have moved and every one has stopped again (|rate| < 0.1 mm/s), then until
   the robot reports settled (if nothing moves within 1 s, it stops waiting for motion);
2. ``return`` -- command all six actuators to 200 mm; wait the same way;
3. read the touching-ground face. Success iff it is the gait's expected final face.

Waiting for "stopped" rather than "reached the commanded length" keeps the executor
ignorant of the actuation-length error the backend may model. Every phase has a timeout
(its slew time plus ``settle_timeout``); a timeout is a failure with its reason. The rule
is :class:`tensegrity_msgs_py.phase.PhaseRule`: the executor looks at the robot itself
(every ``poll`` s) unless its backend runs the phase where the physics is (a lock-stepped
sim node: :meth:`~.backend.Backend.run_phase`), with the same looks and decisions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from tensegrity_msgs_py import phase as PH
from tensegrity_msgs_py.interfaces import ActuatorCommand, InterfaceError, TrialOutcome
from tensegrity_msgs_py.parameters import ACTUATOR_MAX_SPEED, ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES

from tensegrity_eval.trial.backend import Backend, LinkLost, fault_reason
from tensegrity_eval.trial.gait import Gait

#: The executor's defaults: it looks at the robot every POLL s of backend time (a
#: campaign's state rate) and waits at most SETTLE_TIMEOUT s after a slew.
POLL = 0.2
SETTLE_TIMEOUT = 15.0


@dataclass(frozen=True)
class ExecutorSettings:
    """How the executor runs a gait, one group taken from the campaign config (its
    ``poll`` and ``settle_timeout`` fields): the campaigns, the gait search, the
    transition model, the convergence and the navigation studies all run gaits with the
    settings of the campaign they serve, so a gait is searched, modelled and evaluated
    alike.

    ``poll`` [s]: how often the executor looks at the robot (backend time);
    ``settle_timeout`` [s]: the longest wait of a phase after its slew time."""

    poll: float = POLL
    settle_timeout: float = SETTLE_TIMEOUT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.poll) and self.poll > 0.0):
            raise ValueError(f"poll must be a positive time [s], got {self.poll!r}")
        if not (math.isfinite(self.settle_timeout) and self.settle_timeout > 0.0):
            raise ValueError(f"settle_timeout must be a positive time [s], got "
                             f"{self.settle_timeout!r}")


@dataclass
class TrialResult:
    """Outcome of one gait execution (times in backend seconds)."""

    outcome: str  # success | failure | timeout | rejected | aborted
    reason: str
    final_face: str
    travel: float = math.nan  # centroid travel in the ground plane [m]
    duration: float = 0.0  # backend time of the trial [s]
    phases: list[tuple[str, float, float]] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.outcome == TrialOutcome.SUCCESS


class _Timeout(Exception):
    pass


class _Rejected(Exception):
    pass


class GaitExecutor:
    """Runs gaits on a backend with ``settings`` (:class:`ExecutorSettings`: every
    caller passes the campaign's)."""

    def __init__(self, backend: Backend, settings: ExecutorSettings):
        self.backend = backend
        self.settings = settings
        self.settle_timeout = settings.settle_timeout
        self.poll = settings.poll

    def _wait_stopped_and_settled(self, phase: str, limit: float, t_cmd: float) -> None:
        b = self.backend
        rule = PH.PhaseRule(t_cmd, limit)
        ended = b.run_phase(rule, self.poll)
        if ended is None:  # the backend does not run phases: look here
            ended = look_until(b, rule, self.poll)
        verdict, reason = ended
        if verdict == PH.REJECTED:
            raise _Rejected(f"phase {phase}: {reason}")
        if verdict in (PH.MOVING, PH.UNSETTLED):
            rs = b.robot_state()
            face = rs.face if rs is not None else "unknown"
            what = "actuators still moving" if verdict == PH.MOVING else "robot not settled"
            raise _Timeout(f"phase {phase} timed out after {limit:.1f} s ({what}; "
                           f"face {face})")

    def run(self, gait: Gait) -> TrialResult:
        b = self.backend
        try:
            targets = gait.targets()
            cmd = ActuatorCommand.create(list(targets), list(targets.values()))
            home = ActuatorCommand.create(list(ACTUATOR_NAMES), [ACTUATOR_REST_LENGTH] * 6)
        except InterfaceError as e:
            return TrialResult("rejected", f"command rejected before sending: {e}", "none")
        b.take_rejection()  # forget rejections from before this trial
        t0 = b.now()
        start = b.robot_state()
        c0 = start.centroid if start is not None else None
        phases = []
        slew = max((abs(d) for d in gait.delta), default=0.0) / ACTUATOR_MAX_SPEED
        try:
            for name, command in (("actuate", cmd), ("return", home)):
                t_cmd = b.now()
                b.send(command)
                self._wait_stopped_and_settled(name, slew + self.settle_timeout, t_cmd)
                phases.append((name, t_cmd, b.now()))
        except _Timeout as e:
            rs = b.robot_state()
            return TrialResult("timeout", str(e), rs.face if rs else "unknown",
                               _travel(c0, rs), b.now() - t0, phases)
        except _Rejected as e:
            rs = b.robot_state()
            return TrialResult("rejected", str(e), rs.face if rs else "unknown",
                               _travel(c0, rs), b.now() - t0, phases)
        except LinkLost as e:
            return TrialResult("aborted", fault_reason(e), "unknown", math.nan,
                               b.now() - t0, phases)
        rs = b.robot_state()
        face = rs.face if rs is not None else "unknown"
        travel = _travel(c0, rs)
        if face == gait.expected_face:
            return TrialResult("success", "", face, travel, b.now() - t0, phases)
        return TrialResult("failure", f"final face {face}, expected {gait.expected_face}",
                           face, travel, b.now() - t0, phases)


def look_until(b: Backend, rule: PH.PhaseRule, poll: float) -> tuple[str, str]:
    """Look at the robot behind ``b`` every ``poll`` s of backend time until ``rule``
    ends the phase: (verdict, the rejection's reason or "")."""
    while True:
        b.wait(poll)
        rejection = b.take_rejection()
        if rejection:
            return PH.REJECTED, rejection
        now = b.now()
        verdict = rule.look_at(now, b.actuator_state(), b.robot_state())
        if verdict is not None:
            return verdict, ""


def _travel(c0, rs) -> float:
    if c0 is None or rs is None or rs.centroid is None:
        return math.nan
    return float(math.hypot(rs.centroid[0] - c0[0], rs.centroid[1] - c0[1]))
