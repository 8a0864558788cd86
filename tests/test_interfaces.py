"""Interface dataclasses: validation of malformed messages and lossless conversions."""
from __future__ import annotations

import importlib
import math

import pytest
from sensor_msgs.msg import JointState

from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import (INTERFACES, ActuatorCommand, ActuatorState,
                                           InterfaceError, RobotState, TrialRecord)
from tensegrity_msgs_py.robot import robot_description


def js(names, positions, velocities=(), effort=()):
    m = JointState()
    m.name, m.position, m.velocity, m.effort = list(names), list(positions), list(velocities), list(effort)
    return m


@pytest.mark.parametrize("msg,reason", [
    (js(["A7"], [0.2]), "unknown actuator 'A7'"),
    (js(["A1", "A1"], [0.2, 0.21]), "duplicate actuator 'A1'"),
    (js(["A1"], [math.nan]), "must be finite"),
    (js(["A1"], [math.inf]), "must be finite"),
    (js(["A1"], [0.150]), "outside the mechanical range 156-256 mm"),
    (js(["A1"], [0.2561]), "outside the mechanical range 156-256 mm"),
    (js(["A1"], [0.2], [0.015]), "outside (0, 14] mm/s"),
    (js(["A1"], [0.2], [0.0]), "outside (0, 14] mm/s"),
    (js(["A1"], [0.2], [math.nan]), "must be finite"),
    (js(["A1", "A2"], [0.2]), "array size mismatch"),
    (js(["A1", "A2"], [0.2, 0.2], [0.01]), "array size mismatch"),
    (js([], []), "empty command"),
    (js(["A1"], [0.2], effort=[1.0]), "carry no effort"),
])
def test_malformed_commands_are_rejected_with_a_readable_reason(msg, reason):
    with pytest.raises(InterfaceError) as e:
        C.command_from_msg(msg)
    assert reason in str(e.value)


def test_command_limits_are_inclusive():
    cmd = C.command_from_msg(js(["A1", "A2"], [0.156, 0.256], [0.014, 0.001]))
    assert cmd.targets == {"A1": 0.156, "A2": 0.256}
    assert cmd.speed("A1") == 0.014 and cmd.speed("A2") == 0.001


def test_command_without_speeds_defaults_to_14_mm_per_s():
    cmd = C.command_from_msg(js(["A3"], [0.25]))
    assert cmd.speed("A3") == pytest.approx(0.014)


def test_command_round_trip_is_lossless():
    cmd = ActuatorCommand.create(["A2", "A5"], [0.1567891234567, 0.2501], [0.0123456789, 0.014],
                                 stamp_ns=1_234_567_890_123)
    assert C.command_from_msg(C.command_to_msg(cmd)) == cmd


def test_actuator_state_round_trip_is_lossless_and_reorders_names():
    st = ActuatorState(lengths=(0.2, 0.21, 0.19, 0.2000000001, 0.156, 0.256),
                       rates=(0.0, 0.014, -0.014, 1e-9, 0.0, 0.0),
                       forces=(20.1, 19.9, 21.0, 20.5, math.nan, 0.0), stamp_ns=42)
    back = C.actuator_state_from_msg(C.actuator_state_to_msg(st))
    assert back.lengths == st.lengths and back.rates == st.rates and back.stamp_ns == 42
    assert math.isnan(back.forces[4]) and back.forces[:4] == st.forces[:4]
    m = C.actuator_state_to_msg(st)
    m.name = list(reversed(m.name))
    m.position, m.velocity, m.effort = (list(reversed(a)) for a in (m.position, m.velocity, m.effort))
    assert C.actuator_state_from_msg(m).lengths == st.lengths


def test_actuator_state_with_missing_actuator_is_rejected():
    with pytest.raises(InterfaceError, match="A1..A6 exactly once"):
        C.actuator_state_from_msg(js(["A1"], [0.2], [0.0], [0.0]))


def test_robot_state_round_trip_is_lossless():
    nodes = tuple(tuple(float(c) for c in p) for p in robot_description().nodes + 0.1234567)
    st = RobotState(face="TO-11", settled=True, centroid=(0.1, -0.2, 0.0850000001),
                    travel=0.0731, nodes=nodes, source="sim", stamp_ns=3_000_000_001)
    assert C.robot_state_from_msg(C.robot_state_to_msg(st)) == st


def test_robot_state_without_nodes_as_from_hardware():
    st = RobotState(face="unknown", settled=False, source="hw", stamp_ns=5)
    assert C.robot_state_from_msg(C.robot_state_to_msg(st)) == st


def test_robot_state_carries_the_hardware_watchdog_stop_count_and_the_twin_none():
    st = RobotState(face="unknown", settled=False, source="hw", stamp_ns=5, watchdog_stops=3)
    msg = C.robot_state_to_msg(st)
    assert {kv.key: kv.value for kv in msg.status[0].values}["watchdog_stops"] == "3"
    assert C.robot_state_from_msg(msg) == st
    twin = C.robot_state_to_msg(RobotState(face="TC-1", settled=True))
    assert "watchdog_stops" not in {kv.key for kv in twin.status[0].values}
    assert C.robot_state_from_msg(twin).watchdog_stops is None


def test_robot_state_carries_the_robots_link_epochs_and_identity_and_the_twin_none():
    st = RobotState(face="TC-6", settled=True, source="hw", stamp_ns=7, watchdog_stops=0,
                    link_sessions=2, firmware_restarts=1, deactivations=2, activations=3,
                    firmware="firmware 1.1.0, capabilities 0x0005, 6 actuators, STATE 50 Hz",
                    robot_session="pid 7, started 5 ns")
    msg = C.robot_state_to_msg(st)
    values = {kv.key: kv.value for kv in msg.status[0].values}
    assert (values["link_sessions"], values["firmware_restarts"], values["activations"]) == \
        ("2", "1", "3")
    assert C.robot_state_from_msg(msg) == st
    assert st.epochs() == {"watchdog_stops": 0, "link_sessions": 2, "firmware_restarts": 1,
                           "deactivations": 2, "activations": 3}
    twin = C.robot_state_from_msg(C.robot_state_to_msg(RobotState(face="TC-1", settled=True)))
    assert twin.epochs() == {} and twin.firmware is None and twin.robot_session is None


def _hw_state(session: str = "pid 7, started 5 ns", **counts) -> RobotState:
    base = dict(watchdog_stops=0, link_sessions=1, firmware_restarts=0, deactivations=0,
                activations=1)
    return RobotState(face="TC-6", settled=True, source="hw", robot_session=session,
                      **{**base, **counts})


def test_a_rise_of_a_robots_counts_during_a_trial_is_what_interrupted_it():
    assert I.interruptions(_hw_state(), _hw_state()) == {}
    assert I.interruptions(_hw_state(), _hw_state(link_sessions=3, deactivations=1)) == \
        {"link_sessions": 2, "deactivations": 1}


def test_a_robot_node_that_restarted_during_a_trial_interrupted_it_whatever_its_counts():
    # a new node counts from 0 again: the same counts as the trial's base ...
    assert I.interruptions(_hw_state(), _hw_state(session="pid 9, started 8 ns")) == \
        {I.ROBOT_NODE_RESTART: 1}
    # ... or fewer, without a session to tell (a node of another version)
    assert I.interruptions(_hw_state(None, link_sessions=4), _hw_state(None)) == \
        {I.ROBOT_NODE_RESTART: 1}


@pytest.mark.parametrize("value", ["-1", "1.5", "two", "\u00b2"])
def test_robot_state_with_a_watchdog_stop_count_that_is_not_a_count_is_rejected(value):
    msg = C.robot_state_to_msg(RobotState(face="TC-1", settled=True, watchdog_stops=0))
    next(kv for kv in msg.status[0].values if kv.key == "watchdog_stops").value = value
    with pytest.raises(InterfaceError, match="'watchdog_stops' must be a count"):
        C.robot_state_from_msg(msg)


def test_robot_state_with_unknown_face_is_rejected():
    msg = C.robot_state_to_msg(RobotState(face="TC-1", settled=True))
    msg.status[0].values[0].value = "TC-42"
    with pytest.raises(InterfaceError, match="unknown face 'TC-42'"):
        C.robot_state_from_msg(msg)


def test_robot_state_with_garbled_number_is_rejected():
    msg = C.robot_state_to_msg(RobotState(face="TC-1", settled=True, centroid=(0, 0, 0)))
    next(kv for kv in msg.status[0].values if kv.key == "centroid").value = "0 zero 0"
    with pytest.raises(InterfaceError, match="not a number"):
        C.robot_state_from_msg(msg)


def test_trial_record_round_trip_through_metadata_and_status():
    rec = TrialRecord(campaign="robustness", trial_id="g03-s017-TC-6", gait_id=3,
                      start_face="TC-6", expected_face="TO-4", final_face="none",
                      parameters={"tendon_stiffness": 93.12345678901, "slope": 0.0872664626},
                      seed=20261212, outcome="failure", reason="final face none",
                      travel=0.04321, duration=1.5, sim_duration=12.004, code_version="0.1.0+abc",
                      backend="sim")
    assert C.trial_from_metadata(C.trial_to_metadata(rec)) == rec
    assert C.trial_from_status(C.trial_to_status(rec)) == rec


def test_trial_record_rejects_unknown_outcome():
    with pytest.raises(InterfaceError, match="unknown trial outcome"):
        TrialRecord(campaign="c", trial_id="t", gait_id=1, start_face="TC-6",
                    expected_face="TO-4", final_face="TO-4", parameters={}, seed=0,
                    outcome="maybe")


def test_markers_draw_struts_tendons_nodes_and_ground_face():
    arr = C.markers_msg(robot_description().nodes, "TC-6", 0)
    by_id = {m.id: m for m in arr.markers}
    assert len(by_id[0].points) == 12 and len(by_id[1].points) == 48
    assert len(by_id[2].points) == 12 and len(by_id[3].points) == 3
    assert all(m.header.frame_id == "odom" for m in arr.markers)


def test_every_interface_is_a_real_ros_type_with_a_direction_its_kind_allows():
    """Topics: a message type, published or subscribed, with a QoS; services: a service
    type the backend serves, without one; each on the sim or the hw backend (or both)."""
    names = [s.name for s in INTERFACES]
    assert len(names) == len(set(names))
    assert {"actuator_command", "actuator_state", "robot_state", "markers", "/diagnostics",
            "clock", "~/reset", "~/stop"} <= set(names)
    for s in INTERFACES:
        pkg, kind, name = s.type.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)  # raises if not real
        if s.kind == "topic":
            assert (kind, s.qos is not None) == ("msg", True), s
            assert s.direction in ("published", "subscribed"), s
            cls()  # a message of the type can be built
        else:
            assert (s.kind, kind, s.direction, s.qos) == ("service", "srv", "server", None), s
            assert hasattr(cls, "Request") and hasattr(cls, "Response"), s
        assert s.sim or s.hw, s


def test_a_trial_outcome_and_a_robot_kind_are_str_valued_enums_read_as_their_text():
    import json

    from tensegrity_msgs_py.interfaces import TRIAL_OUTCOMES, RobotKind, TrialOutcome, TrialRecord

    assert TRIAL_OUTCOMES == ("success", "failure", "timeout", "rejected", "aborted",
                              "infeasible", "diverged")
    assert TrialOutcome.SUCCESS == "success" and f"{TrialOutcome.DIVERGED}" == "diverged"
    assert json.dumps([TrialOutcome.ABORTED, RobotKind.HW]) == '["aborted", "hw"]'
    r = TrialRecord("c", "t", 1, "TC-6", "TO-11", "TO-11", {}, 0, TrialOutcome.SUCCESS)
    assert type(r.outcome) is str and r.outcome == "success" and r.success and r.counted
    with pytest.raises(InterfaceError, match="unknown trial outcome 'tipped'"):
        TrialRecord("c", "t", 1, "TC-6", "TO-11", "TO-11", {}, 0, "tipped")


def _literal_comparisons(values: set[str]):
    """(file:line, text) of every comparison in src/ with one of ``values`` as a literal."""
    import ast
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src"
    for f in sorted(src.glob("*/*/**/*.py")):
        if "build" in f.parts:
            continue
        for n in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(n, ast.Compare):
                for c in (n.left, *n.comparators):
                    elts = c.elts if isinstance(c, (ast.Tuple, ast.List, ast.Set)) else [c]
                    if any(isinstance(e, ast.Constant) and e.value in values for e in elts):
                        yield f"{f.relative_to(src)}:{n.lineno}", ast.unparse(n)


def test_every_comparison_of_an_outcome_or_a_robot_kind_uses_the_enum():
    from tensegrity_msgs_py.interfaces import TRIAL_OUTCOMES, RobotKind

    found = list(_literal_comparisons(set(TRIAL_OUTCOMES) | {k.value for k in RobotKind}))
    assert not found, "compare with TrialOutcome / RobotKind members:\n" + "\n".join(
        f"{where}: {text}" for where, text in found)
