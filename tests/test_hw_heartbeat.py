"""hw_node's heartbeat goes out while its executor is alive (tensegrity_hw.heartbeat):
a stall shorter than the limit sends every heartbeat, a hung executor withholds them so
the firmware's watchdog stops the robot."""
from __future__ import annotations

import math

import pytest

from tensegrity_hw.heartbeat import EXECUTOR_STALL_LIMIT, LivenessGate


def test_the_stall_limit_is_longer_than_the_firmware_watchdog():
    from tensegrity_hw.firmware import WATCHDOG_S

    assert EXECUTOR_STALL_LIMIT >= 4 * WATCHDOG_S


def test_a_gate_that_was_never_ticked_sends_no_heartbeat():
    gate = LivenessGate()
    assert not gate.alive(100.0) and gate.stalled_for(100.0) == math.inf


def test_an_executor_stall_shorter_than_the_limit_keeps_the_heartbeat():
    gate = LivenessGate(limit=2.0)
    gate.tick(10.0)
    # 0.9 s without a tick (a loaded machine): every heartbeat of that time still goes out
    assert all(gate.alive(10.0 + dt) for dt in (0.1, 0.5, 0.9, 2.0))


def test_a_hung_executor_withholds_the_heartbeat_until_it_ticks_again():
    gate = LivenessGate(limit=2.0)
    gate.tick(10.0)
    assert not gate.alive(12.01)
    assert gate.stalled_for(12.5) == pytest.approx(2.5)
    gate.tick(12.6)
    assert gate.alive(12.7)


def test_a_late_tick_never_moves_the_last_tick_back():
    gate = LivenessGate(limit=2.0)
    gate.tick(10.0)
    gate.tick(9.0)  # a tick that read the clock before another thread's later one
    assert gate.stalled_for(11.0) == pytest.approx(1.0)


@pytest.mark.parametrize("limit", [0.0, -1.0, math.inf, math.nan])
def test_a_stall_limit_that_is_not_a_positive_time_is_refused(limit):
    with pytest.raises(ValueError, match="positive time"):
        LivenessGate(limit=limit)
