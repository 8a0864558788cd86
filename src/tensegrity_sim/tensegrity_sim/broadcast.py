"""The messages a sim node sends for the twin's state at its current time.

One home for what the sim node publishes and what an in-process trial logs: both call
:meth:`Broadcast.messages` on the same physics state, so the two carry the same messages
(the same conversions, hence the same CDR bytes).
"""
from __future__ import annotations

from typing import Callable, Iterator

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.conversions import (actuator_state_to_msg, clock_msg, markers_msg,
                                            robot_state_to_msg, robot_state_typed)

#: Two stamps closer than this are the same time [ns] (1 us, far below a physics step).
_EPS_NS = 1000


def stamp_ns(physics) -> int:
    """The twin's time as a message stamp [ns]."""
    return int(round(physics.time * 1e9))


class Broadcast:
    """Builds the state messages of one sim node; keeps its marker schedule (markers at
    ``marker_rate`` Hz of sim time, restarted by a forced set, e.g. after a reset)."""

    def __init__(self) -> None:
        self._next_marker_ns = 0
        #: the observation the last :meth:`messages` built its robot state from, and
        #: that robot state (the domain value its robot_state message encodes)
        self.observation: object | None = None
        self.state: I.RobotState | None = None
        #: the actuator state the last :meth:`messages` read (wanted on the wire or not:
        #: a lock-stepped node's phase rule looks at it)
        self.actuators: I.ActuatorState | None = None

    def messages(self, physics, marker_rate: float, force_markers: bool = False,
                 wanted: Callable[[str], bool] | None = None
                 ) -> Iterator[tuple[str, object]]:
        """(topic, message) pairs for the state now: clock, actuator state, robot state
        and its typed forms, and the markers when they are due -- made as they are taken,
        so a publisher that sends each at once has the states a lock-stepping client
        waits for on the wire while the typed forms and the markers are still being
        built (take them all: the marker schedule advances when the markers are made).

        ``wanted(topic)``: only those topics are built (default: all). The marker
        schedule advances whether or not the markers are wanted, so it is the same for
        any ``wanted``, and every message built is the same."""
        want = wanted if wanted is not None else _every
        ns = stamp_ns(physics)
        state = self.actuators = I.ActuatorState(lengths=tuple(physics.actuator_lengths()),
                                                 rates=tuple(physics.actuator_rates()),
                                                 forces=tuple(physics.actuator_forces()),
                                                 stamp_ns=ns)
        obs = self.observation = physics.observe()
        rs = self.state = obs.robot_state()
        if want(I.CLOCK_TOPIC):
            yield I.CLOCK_TOPIC, clock_msg(ns)
        if want(I.ACTUATOR_STATE_TOPIC):
            yield I.ACTUATOR_STATE_TOPIC, actuator_state_to_msg(state)
        if want(I.ROBOT_STATE_TOPIC):
            yield I.ROBOT_STATE_TOPIC, robot_state_to_msg(rs)
        typed = [t for t in TYPED_TOPICS if want(t)]
        if typed:
            forms = robot_state_typed(rs)
            for t in typed:
                yield t, forms[t]
        if force_markers or (marker_rate > 0 and ns >= self._next_marker_ns - _EPS_NS):
            self._next_marker_ns = ns + (int(round(1e9 / marker_rate)) if marker_rate > 0
                                         else 1 << 62)
            if want(I.MARKERS_TOPIC):
                yield I.MARKERS_TOPIC, markers_msg(obs.nodes, obs.face, ns)


def _every(topic: str) -> bool:
    return True


#: the robot state's typed forms, in the order they are built (conversions.robot_state_typed)
TYPED_TOPICS = tuple(t for t in I.ROBOT_STATE_TOPICS if t != I.ROBOT_STATE_TOPIC)
