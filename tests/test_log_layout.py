"""Trial logs replay under the robot's canonical names, carry the typed state topics and
/tf, have log times bag tools show as dates, and the metadata Jazzy's rosbag2 MCAP storage
writes -- checked with readers we did not write (rosbags, mcap) and against what
rosbag2_storage_mcap (jazzy) writes: profile ``ros2``, ``ros2msg`` schemas, ``cdr``
channels with ``offered_qos_profiles`` and ``topic_type_hash``, a metadata record
``rosbag2`` whose ``serialized_metadata`` is the bag metadata (version 9). Logs written
in the earlier layout still read."""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

from tensegrity_eval.logs.mcaplog import (TIME_BASE, TrialLog, channel_types, iter_messages,
                                     read_trial_metadata, relative_topic)
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.frames import STRUT_FRAMES
from tensegrity_msgs_py.robot import robot_description

NS = "/tensegrity_abcd_ef01_w0"
SIM0 = 7_000_000_000  #: the worker's sim time when the trial starts [ns]
STEPS = 20


def _nodes(k: int) -> np.ndarray:
    """Nodes of a robot that rolls and deforms a little (metres)."""
    a = 0.05 * k
    r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return robot_description().nodes @ r.T * (1 + 0.002 * k) + [0.01 * k, 0.0, 0.12]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    from rclpy.serialization import serialize_message

    from tensegrity_msgs_py.conversions import (actuator_state_to_msg, diagnostic_array,
                                                robot_state_to_msg)

    path = tmp_path_factory.mktemp("layout") / "g01-s000.mcap"
    before = time.time_ns()
    with TrialLog(path) as lg:
        for k in range(STEPS):
            ns = SIM0 + k * 100_000_000
            st = I.ActuatorState((0.2,) * 6, (0.0,) * 6, (1.0,) * 6, ns)
            lg.write(f"{NS}/actuator_state", "sensor_msgs/msg/JointState", I.STATE_QOS,
                     serialize_message(actuator_state_to_msg(st)), ns)
            nodes = _nodes(k)
            rs = I.RobotState(face="TC-6", settled=k > 10, centroid=tuple(nodes.mean(0)),
                              travel=0.01 * k, nodes=tuple(map(tuple, nodes)), source="sim",
                              stamp_ns=ns)
            lg.write(f"{NS}/robot_state", "diagnostic_msgs/msg/DiagnosticArray",
                     I.ROBOT_STATE_QOS, serialize_message(robot_state_to_msg(rs)), ns)
        lg.write(I.DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", I.DIAGNOSTICS_QOS,
                 serialize_message(diagnostic_array(SIM0, [])), SIM0)
        lg.commit(I.TrialRecord("layout", "g01-s000", 1, "TC-6", "TC-6", "TC-6", {}, 0,
                                "success"), {"namespace": NS})
    after = time.time_ns()
    return path, before, after


def _rosbag2_meta(path) -> dict:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        (rec,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        header = reader.get_header()
    assert header.profile == "ros2"
    return yaml.safe_load(rec.metadata["serialized_metadata"])


def test_robot_topics_are_logged_under_their_canonical_names_and_the_namespace_in_metadata(log):
    path, _, _ = log
    assert set(channel_types(path)) == {"/actuator_state", "/robot_state", "/diagnostics",
                                        "/robot_nodes", "/robot_centroid", "/robot_face", "/tf"}
    assert read_trial_metadata(path)[1]["namespace"] == NS
    assert _rosbag2_meta(path)["custom_data"]["robot_namespace"] == NS


def test_every_robot_state_comes_with_its_typed_topics_and_tf_at_its_stamp(log):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path, _, _ = log
    store = get_typestore(Stores.ROS2_JAZZY)
    by_topic: dict[str, list] = {}
    with Reader(path) as r:  # rosbags: the independent reader
        for conn, _, raw in r.messages():
            by_topic.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert all(len(by_topic[t]) == STEPS for t in ("/robot_state", "/robot_nodes",
                                                    "/robot_centroid", "/robot_face", "/tf"))
    struts = robot_description().struts
    for k, (poses, tf) in enumerate(zip(by_topic["/robot_nodes"], by_topic["/tf"], strict=True)):
        stamp = SIM0 + k * 100_000_000
        assert poses.header.stamp.sec * 10**9 + poses.header.stamp.nanosec == stamp
        assert poses.header.frame_id == "odom"
        nodes = np.array([[p.position.x, p.position.y, p.position.z] for p in poses.poses])
        assert np.allclose(nodes, _nodes(k), atol=1e-12)
        tfs = {t.child_frame_id: t for t in tf.transforms}
        assert set(tfs) == {"base_link", *STRUT_FRAMES}
        assert all(t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == stamp
                   for t in tf.transforms)

        def pose(name, tfs=tfs):
            t = tfs[name].transform
            q = t.rotation
            x, y, z, w = q.x, q.y, q.z, q.w
            m = np.eye(4)
            m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
            m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
            return m

        base = pose("base_link")
        for i, name in enumerate(STRUT_FRAMES):
            assert tfs[name].header.frame_id == "base_link"
            m = base @ pose(name)
            pos, neg = struts[i]
            half = np.linalg.norm(nodes[pos] - nodes[neg]) / 2
            assert m[:3, :3] @ [half, 0, 0] + m[:3, 3] == pytest.approx(nodes[pos], abs=1e-9)
            assert m[:3, :3] @ [-half, 0, 0] + m[:3, 3] == pytest.approx(nodes[neg], abs=1e-9)


def test_the_typed_topics_and_tf_are_the_same_bytes_from_the_state_as_from_its_message(
        tmp_path, monkeypatch):
    """An in-process trial hands the log each robot state beside its bytes, and the log
    derives the typed forms and /tf from the state without decoding the bytes: the same
    messages as a graph trial's log, which has only the bytes."""
    from tensegrity_eval.logs.ros2msg import cdr_bytes
    from tensegrity_msgs_py.conversions import robot_state_to_msg

    rng = np.random.default_rng(7)
    shapes = [_nodes(k) + rng.normal(0, 1e-3, (12, 3)) for k in range(STEPS)]
    written = {}
    for given in (False, True):
        path = tmp_path / f"given-{given}.mcap"
        if given:  # the bytes are not decoded at all
            import rclpy.serialization

            def no_decode(*_):
                raise AssertionError("decoded a robot state the log was given")

            monkeypatch.setattr(rclpy.serialization, "deserialize_message", no_decode)
        with TrialLog(path) as lg:
            for k, nodes in enumerate(shapes):
                ns = SIM0 + k * 100_000_000
                # numpy floats, as an observation gives them
                rs = I.RobotState(face="TO-11" if k % 2 else "TC-6", settled=k > 10,
                                  centroid=tuple(nodes.mean(0)), travel=0.01 * k,
                                  nodes=tuple(map(tuple, nodes)), source="sim", stamp_ns=ns)
                kind = "diagnostic_msgs/msg/DiagnosticArray"
                data = cdr_bytes(robot_state_to_msg(rs), kind)  # zero padding: comparable
                lg.write(f"{NS}/robot_state", kind,
                         I.ROBOT_STATE_QOS, data, ns, state=rs if given else None)
            lg.commit(I.TrialRecord("layout", "g01-s000", 1, "TC-6", "TC-6", "TC-6", {}, 0,
                                    "success"), {"namespace": NS})
        written[given] = [(t, d, n) for t, _, d, n, _ in iter_messages(path)]
    assert {t for t, _, _ in written[True]} == {"/robot_state", "/robot_nodes",
                                                 "/robot_centroid", "/robot_face", "/tf"}
    assert [(t, d) for t, d, _ in written[True]] == [(t, d) for t, d, _ in written[False]]


def test_log_times_are_the_wall_clock_start_plus_the_sim_offset(log):
    path, before, after = log
    meta = _rosbag2_meta(path)["custom_data"]
    wall0, sim0 = int(meta["wall_start_ns"]), int(meta["sim_start_ns"])
    assert meta["time_base"] == TIME_BASE and sim0 == SIM0 and before <= wall0 <= after
    for _topic, _, _, log_ns, pub_ns in iter_messages(path):
        assert log_ns == pub_ns
    states = [log_ns for t, _, _, log_ns, _ in iter_messages(path) if t == "/actuator_state"]
    assert states == [wall0 + k * 100_000_000 for k in range(STEPS)]


def test_the_rosbag2_metadata_record_is_jazzys_bag_metadata(log):
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    path, _, _ = log
    meta = _rosbag2_meta(path)
    assert (meta["version"], meta["storage_identifier"], meta["ros_distro"]) == (9, "mcap",
                                                                                  "jazzy")
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    stats = summary.statistics
    assert meta["message_count"] == stats.message_count
    assert meta["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert meta["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    assert meta["relative_file_paths"] == [path.name]
    store = get_typestore(Stores.ROS2_JAZZY)
    channels = {c.topic: c for c in summary.channels.values()}
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        c = channels[tm["name"]]
        assert summary.schemas[c.schema_id].name == tm["type"]
        assert summary.schemas[c.schema_id].encoding == "ros2msg"
        assert c.message_encoding == tm["serialization_format"] == "cdr"
        assert t["message_count"] == stats.channel_message_counts[c.id]
        assert tm["type_description_hash"] == c.metadata["topic_type_hash"] == \
            store.hash_rihs01(tm["type"])
        (qos,) = yaml.safe_load(c.metadata["offered_qos_profiles"])
        assert qos["history"] == "keep_last" and qos["reliability"] in ("reliable",
                                                                          "best_effort")
        assert tm["offered_qos_profiles"] == [qos]


def test_a_log_in_the_earlier_layout_still_reads_and_replays_in_its_namespace(tmp_path):
    """Written as before: topics fully qualified under the worker namespace, sim-time log
    times, no rosbag2 record (the mcap writer directly, the earlier code's calls)."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message

    from tensegrity_eval.logs.ros2msg import ros2msg_schema
    from tensegrity_eval.logs.replay import replay_topics
    from tensegrity_msgs_py.conversions import actuator_state_to_msg, trial_to_metadata

    path = tmp_path / "g02-s000.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="tensegrity_eval")
        sid = w.register_schema(name="sensor_msgs/msg/JointState", encoding="ros2msg",
                                data=ros2msg_schema("sensor_msgs/msg/JointState").encode())
        cid = w.register_channel(topic=f"{NS}/actuator_state", message_encoding="cdr",
                                 schema_id=sid, metadata={})
        data = serialize_message(actuator_state_to_msg(I.ActuatorState((0.2,) * 6, (0.0,) * 6,
                                                                       (1.0,) * 6, SIM0)))
        w.add_message(channel_id=cid, log_time=SIM0, data=data, publish_time=SIM0, sequence=0)
        rec = I.TrialRecord("old", "g02-s000", 2, "TC-6", "TC-6", "TC-6", {}, 0, "success")
        w.add_metadata("trial", {**trial_to_metadata(rec), "namespace": NS})
        w.finish()
    assert read_trial_metadata(path)[0].trial_id == "g02-s000"
    assert relative_topic(f"{NS}/actuator_state", NS) == "actuator_state"
    assert relative_topic("/clock", "/") is None  # an old log's global clock
    assert replay_topics(path)[f"{NS}/actuator_state"] == (f"{NS}/actuator_state",
                                                            "actuator_state")
    assert replay_topics(path, "/r")[f"{NS}/actuator_state"][0] == "/r/actuator_state"
    assert [log_ns for *_, log_ns, _ in iter_messages(path)] == [SIM0]
