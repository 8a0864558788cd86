"""The settle rule of a gait phase (tensegrity_msgs_py.phase): when a phase has ended,
looked at one state at a time, and the wire form of a lock-step phase request and reply."""
from __future__ import annotations

import pytest

from tensegrity_msgs_py import phase as PH

STILL = (0.0,) * 6
SLEWING = (0.014,) + (0.0,) * 5  # A1 at 14 mm/s [m/s]


def _looks(rule: PH.PhaseRule, states, poll: float = 0.2, first: int = 1):
    """The rule's verdict after each look at (rates, settled), one every ``poll`` s from
    the command on (the first at ``first`` x poll)."""
    out = []
    for k, (rates, settled) in enumerate(states, start=first):
        t = rule.t_cmd + k * poll
        ns = PH.ns(t)
        out.append(rule.look(t, ns, rates, settled, ns))
    return out


def test_a_phase_ends_once_the_actuators_moved_stopped_and_the_robot_settled():
    rule = PH.PhaseRule(t_cmd=10.0, limit=5.0)
    verdicts = _looks(rule, [(SLEWING, False), (SLEWING, False), (STILL, False), (STILL, True)])
    assert verdicts == [None, None, None, PH.DONE]


def test_a_robot_settled_before_its_actuators_stopped_has_not_ended_the_phase():
    rule = PH.PhaseRule(t_cmd=0.0, limit=5.0)
    assert _looks(rule, [(SLEWING, True), (SLEWING, True)]) == [None, None]


def test_stillness_right_after_the_command_waits_for_motion_until_the_grace_period():
    """A command takes a moment to reach the robot: before NO_MOTION_GRACE (1 s) stillness
    without any motion seen is not "stopped"; after it, it is."""
    rule = PH.PhaseRule(t_cmd=0.0, limit=5.0)
    verdicts = _looks(rule, [(STILL, True)] * 5)  # looks at 0.2 .. 1.0 s
    assert verdicts == [None, None, None, None, PH.DONE]  # at 1.0 s, the grace period's end


def test_motion_after_a_stop_starts_the_stillness_again():
    rule = PH.PhaseRule(t_cmd=0.0, limit=5.0)
    _looks(rule, [(SLEWING, False), (STILL, False)])
    assert rule.t_stop == PH.ns(0.4)
    _looks(rule, [(SLEWING, False)], first=3)
    assert rule.t_stop is None
    _looks(rule, [(STILL, False)], first=4)
    assert rule.t_stop == PH.ns(0.8)


def test_a_phase_past_its_limit_times_out_saying_what_it_waited_for():
    moving = PH.PhaseRule(t_cmd=0.0, limit=0.5)
    assert _looks(moving, [(SLEWING, False)] * 3) == [None, None, PH.MOVING]
    unsettled = PH.PhaseRule(t_cmd=0.0, limit=0.5)
    assert _looks(unsettled, [(SLEWING, False), (STILL, False), (STILL, False)]) == \
        [None, None, PH.UNSETTLED]


def test_a_state_stamped_before_the_command_is_not_looked_at():
    rule = PH.PhaseRule(t_cmd=1.0, limit=5.0)
    before = PH.ns(0.5)
    assert rule.look(1.2, before, SLEWING, False, before) is None
    assert rule.moved is False


def test_a_phase_request_round_trips_through_its_floats():
    req = PH.PhaseRequest(poll=0.2, commands=3, t_cmd=12.345678901, limit=19.0, looks=5, id=7,
                         resume=True)
    assert PH.PhaseRequest.parse(req.data()) == req


@pytest.mark.parametrize("data, why", [
    ([0.2, 1.0, 0.0, 19.0, 5.0, 1.0], "7 values"),
    ([0.2, 1.5, 0.0, 19.0, 5.0, 1.0, 0.0], "commands must be a whole number"),
    ([0.2, 1.0, 0.0, 19.0, 0.0, 1.0, 0.0], "looks must be a whole number >= 1"),
    ([0.0, 1.0, 0.0, 19.0, 5.0, 1.0, 0.0], "poll must be a positive time"),
    ([0.2, 1.0, 0.0, -1.0, 5.0, 1.0, 0.0], "limit must be a positive time"),
    ([0.2, 1.0, float("nan"), 19.0, 5.0, 1.0, 0.0], "finite"),
    ([0.2, 1.0, 0.0, 19.0, 5.0, 1.0, 2.0], "resume must be 0 or 1"),
])
def test_a_malformed_phase_request_is_refused_naming_the_field(data, why):
    with pytest.raises(PH.PhaseError, match=why):
        PH.PhaseRequest.parse(data)


def test_a_phase_reply_round_trips_and_an_unknown_verdict_is_refused():
    reply = PH.PhaseReply(id=4, verdict=PH.REJECTED, end_ns=1_200_000_000, looks=1,
                         reason="rejected actuator command: A7 is no actuator")
    assert PH.PhaseReply.parse(reply.text()) == reply
    with pytest.raises(PH.PhaseError, match="verdict"):
        PH.PhaseReply.parse('{"id": 1, "verdict": "maybe", "end_ns": 0, "looks": 0}')
    with pytest.raises(PH.PhaseError, match="unreadable"):
        PH.PhaseReply.parse("not json")
