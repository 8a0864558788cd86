"""The local and Dask executors: the in-process twin off the ROS graph, with the same logs."""
from __future__ import annotations

import pytest

from tensegrity_eval.campaigns.loading import load_config


@pytest.mark.slow
def test_a_local_executor_trial_is_logged_in_strict_cdr_an_independent_reader_accepts(tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from tensegrity_eval.runtime.executors import run_executor
    from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files

    config = load_config("robustness", overrides={"samples": 1, "gaits": [1], "workers": 1})
    outcomes, files = run_executor(config, tmp_path, "local", progress=False)
    assert [o.record.trial_id for o in outcomes] == ["g01-s000"]
    (path,) = trial_files(tmp_path / "trials")
    record, extra = read_trial_metadata(path)
    assert extra["engine"] == "local" and record.outcome == outcomes[0].record.outcome
    store = get_typestore(Stores.ROS2_JAZZY)
    topics = set()
    with Reader(path) as r:
        for conn, _, raw in r.messages():
            store.deserialize_cdr(raw, conn.msgtype)  # raises on trailing bytes
            topics.add(conn.topic)
    assert {"/actuator_state", "/robot_state", "/markers", "/actuator_command"} <= topics
    assert files["results"].exists()


def test_a_dask_scheduler_that_is_not_there_is_refused_with_the_address(tmp_path):
    from tensegrity_eval.runtime.executors import ExecutorError, run_executor

    config = load_config("robustness", overrides={"samples": 1, "gaits": [1], "workers": 1})
    with pytest.raises(ExecutorError, match="no Dask scheduler answered at tcp://127.0.0.1:9"):
        run_executor(config, tmp_path, "dask", scheduler="tcp://127.0.0.1:9", progress=False)
    assert not list((tmp_path / "trials").glob("*.mcap"))


def test_the_robot_cannot_run_on_an_in_process_executor(tmp_path):
    from tensegrity_eval.runtime.executors import ExecutorError, run_executor

    config = load_config("robustness", overrides={"samples": 1, "gaits": [1], "backend": "hw"})
    with pytest.raises(ExecutorError, match="--executor graph --backend hw"):
        run_executor(config, tmp_path, "local", progress=False)


def test_a_scheduler_without_the_dask_executor_is_a_usage_error():
    from tensegrity_eval.cli import main

    assert main(["campaign", "robustness", "--scheduler", "tcp://127.0.0.1:8786"]) == 2


@pytest.mark.slow
def test_search_trials_on_a_dask_cluster_equal_the_local_ones():
    from tensegrity_eval.trial.gait import Gait
    from tensegrity_eval.planning.measure import response_trial
    from tensegrity_eval.runtime.pool import Pool
    from tensegrity_msgs_py import parameters as P

    g = Gait(101, "TC-6", "TO-11", (0.056, 0.0, 0.0, -0.044, 0.0, -0.044))
    tasks = [(g, 0.0, P.design_values()), (g, 1.5, {**P.design_values(), "actuation_factor": 0.8})]
    with Pool(1) as local:
        here = local.map(response_trial, tasks)
    with Pool(2, mode="dask") as dask:
        there = dask.map(response_trial, tasks)
    assert here == there and here[0][0] == "success"


def _plain(msg):
    """An rclpy message as the attribute tree mcap-ros2-support's encoder reads."""
    from types import SimpleNamespace

    if not hasattr(msg, "get_fields_and_field_types"):
        return msg
    out = {}
    for name, kind in msg.get_fields_and_field_types().items():
        v = getattr(msg, name)
        if kind == "octet":
            v = v[0] if isinstance(v, (bytes, bytearray)) else int(v)
        elif kind.startswith("sequence<") or kind.endswith("]"):
            v = [_plain(x) for x in v]
        else:
            v = _plain(v)
        out[name] = v
    return SimpleNamespace(**out)


def test_in_process_log_bytes_equal_an_independent_cdr_encoder():
    """Every message an in-process trial logs, encoded by ros2msg.cdr_bytes, is byte for
    byte what mcap-ros2-support's encoder makes of it (zero padding, payload padded to
    4 bytes), for the markers of a face and of no face too; and what rclpy's serialiser
    makes of it once its padding is zeroed."""
    from mcap_ros2._dynamic import serialize_dynamic

    from tensegrity_msgs_py.conversions import command_to_msg, markers_msg
    from tensegrity_msgs_py.interfaces import ActuatorCommand
    from tensegrity_msgs_py.ros import interface
    from tensegrity_sim.broadcast import Broadcast
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics
    from tensegrity_eval.logs.ros2msg import cdr_bytes, rclpy_cdr_bytes, ros2msg_schema

    with TensegrityPhysics(SimConfig()) as ph:
        ph.run(0.1)
        msgs = [(interface(t).type, m) for t, m in Broadcast().messages(ph, 5.0, True)]
        msgs.append(("visualization_msgs/msg/MarkerArray", markers_msg(ph.P, "none", 7)))
    # a command without speeds: rclpy serialises it with bytes after the payload
    msgs.append(("sensor_msgs/msg/JointState",
                 command_to_msg(ActuatorCommand(targets={"A1": 0.22, "A4": 0.18}, stamp_ns=5))))
    assert len(msgs) >= 8
    for kind, msg in msgs:
        encode = serialize_dynamic(kind, ros2msg_schema(kind))[kind]
        want = encode(_plain(msg))
        want += b"\0" * ((-len(want)) % 4)
        assert cdr_bytes(msg, kind) == want, kind
        # and what rclpy's C serialiser makes of it, its padding zeroed (the long way)
        assert rclpy_cdr_bytes(msg, kind) == want, kind


def _edge_messages():
    """Messages whose fields are the encoder's edge cases: a byte >= 128, a message
    without fields, non-ASCII strings, NaN and infinities, empty and nested sequences,
    colours, a char, bytes."""
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Byte, Char, ColorRGBA, Empty
    from visualization_msgs.msg import Marker

    marker = Marker(ns="ét€", id=-3, type=Marker.TEXT_VIEW_FACING, text="A1 °",
                    points=[Point(x=float("nan"), y=-0.0, z=5e-324)],
                    colors=[ColorRGBA(r=1.0, g=0.5, b=float("inf"), a=0.0)],
                    lifetime=Duration(sec=-1, nanosec=999_999_999), frame_locked=True,
                    mesh_resource="package://x/ÿ.stl", mesh_use_embedded_materials=True)
    return [
        ("diagnostic_msgs/msg/DiagnosticStatus", DiagnosticStatus(
            level=bytes([200]), name="né", message="", hardware_id="hw",
            values=[KeyValue(key="k", value="€")])),
        ("std_msgs/msg/Byte", Byte(data=bytes([255]))),
        ("std_msgs/msg/Char", Char(data=65)),
        ("std_msgs/msg/Empty", Empty()),
        ("visualization_msgs/msg/Marker", marker),
        ("sensor_msgs/msg/JointState", JointState(name=[], position=[], velocity=[float("nan")])),
        ("sensor_msgs/msg/Image", Image(height=1, width=3, encoding="mono8", step=3,
                                        data=bytes([0, 128, 255]))),
    ]


@pytest.mark.parametrize("kind, msg", _edge_messages(), ids=lambda v: str(v)[:40])
def test_the_direct_encoder_writes_rclpys_bytes_for_every_kind_of_field(kind, msg):
    from tensegrity_eval.logs.ros2msg import cdr_bytes, rclpy_cdr_bytes

    assert cdr_bytes(msg, kind) == rclpy_cdr_bytes(msg, kind)


@pytest.mark.slow
def test_a_script_without_a_main_guard_gets_told_why_its_local_workers_died(tmp_path):
    import subprocess
    import sys

    script = tmp_path / "campaign_script.py"
    script.write_text(
        "from tensegrity_eval.campaigns.loading import load_config\n"
        "from tensegrity_eval.runtime.executors import run_executor\n"
        "config = load_config('robustness', overrides={'samples': 1, 'gaits': [1], "
        "'workers': 1})\n"
        f"run_executor(config, {str(tmp_path / 'out')!r}, 'local', progress=False)\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode != 0
    assert "ExecutorError" in r.stderr and "__main__" in r.stderr


def test_a_broadcast_builds_only_the_wanted_topics_with_the_same_messages_and_marker_times():
    """What a sim node without subscribers to a topic (or an in-process log) leaves out
    is only left out: the messages built are byte for byte those of a full broadcast, and
    the markers fall due at the same sim times whether they were wanted or not."""
    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py.ros import interface
    from tensegrity_sim.broadcast import Broadcast
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics
    from tensegrity_eval.logs.ros2msg import cdr_bytes

    logged = {I.ACTUATOR_STATE_TOPIC, I.ROBOT_STATE_TOPIC}
    full, part = Broadcast(), Broadcast()
    marker_times: dict[str, list[int]] = {"full": [], "part": []}
    with TensegrityPhysics(SimConfig()) as ph:
        for k in range(20):
            ph.run(0.1)
            every = dict(full.messages(ph, 2.0))
            # markers unwanted for the first half, wanted after: their schedule is the same
            some = dict(part.messages(ph, 2.0, wanted=lambda t, k=k: t in logged or
                                      (t == I.MARKERS_TOPIC and k >= 8)))
            assert set(some) == logged | ({I.MARKERS_TOPIC} & set(every) if k >= 8 else set())
            for t, m in some.items():
                kind = interface(t).type
                assert cdr_bytes(m, kind) == cdr_bytes(every[t], kind), t
            if I.MARKERS_TOPIC in every and k >= 8:
                marker_times["full"].append(k)
            if I.MARKERS_TOPIC in some:
                marker_times["part"].append(k)
    assert marker_times["full"] == marker_times["part"] == [10, 15]  # 2 Hz, from 0.1 s
    # what was left out: the clock and the typed forms
    assert set(every) - logged == {I.CLOCK_TOPIC, *I.ROBOT_STATE_TOPICS[1:]}
