"""The offline core (campaign planning, trial logs, report) needs no ROS at all."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

ROS_PACKAGES = ("rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "geometry_msgs",
                "visualization_msgs")


@pytest.mark.slow
def test_campaign_trial_logs_and_report_import_no_ros_package():
    code = ("import json, sys\n"
            "import tensegrity_eval.logs.mcaplog, tensegrity_eval.campaigns.campaign, tensegrity_eval.analysis.report\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, check=True)
    loaded = set(json.loads(r.stdout))
    assert "tensegrity_eval" in loaded
    assert loaded.isdisjoint(ROS_PACKAGES), sorted(loaded & set(ROS_PACKAGES))


# ---- logs written before topic names were fully qualified ------------------------------------
def _write_earlier_layout(path, messages, record, extra):
    """A trial log as the earlier TrialLog wrote it (its mcap calls): topics named as
    given, sim-time log times, only the ``trial`` metadata record. ``messages``:
    (topic, type, cdr, stamp ns)."""
    from mcap.writer import CompressionType, Writer

    from tensegrity_eval.logs.ros2msg import ros2msg_schema
    from tensegrity_msgs_py.conversions import trial_to_metadata

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="tensegrity_eval")
        schemas: dict = {}
        channels: dict = {}
        for seq, (topic, kind, cdr, ns) in enumerate(messages):
            if kind not in schemas:
                schemas[kind] = w.register_schema(name=kind, encoding="ros2msg",
                                                  data=ros2msg_schema(kind).encode())
            if topic not in channels:
                channels[topic] = w.register_channel(topic=topic, message_encoding="cdr",
                                                     schema_id=schemas[kind], metadata={})
            w.add_message(channel_id=channels[topic], log_time=ns, data=cdr, publish_time=ns,
                          sequence=seq)
        w.add_metadata("trial", {**trial_to_metadata(record), **extra})
        w.finish()
    return path


def _old_style_log(directory):
    """A trial log as written before: relative topic names, no namespace in the metadata."""
    from tensegrity_msgs_py import interfaces as I

    rec = I.TrialRecord(campaign="robustness", trial_id="g10-s000", gait_id=10,
                        start_face="TC-6", expected_face="TO-5", final_face="TO-5",
                        parameters={"slope": 0.05}, seed=1, outcome="success", travel=0.1,
                        duration=2.0, sim_duration=10.0, code_version="0.1.0")
    extra = {"analysis": "robustness", "gait_type": "roll", "n_actuators": "1", "scale": "1.0",
             "base_id": "10", "delta_mm": "50.0", "sample": "0", "parameter": "",
             "percentile": "50.0", "clipped": "false"}
    path = directory / "trials" / "g10-s000.mcap"
    cdr = bytes(4) + bytes(8)  # encapsulation header and a zero stamp
    _write_earlier_layout(path, [(I.ACTUATOR_STATE_TOPIC, "sensor_msgs/msg/JointState", cdr, 1),
                                 (I.DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray",
                                  cdr, 2)], rec, extra)
    return path, rec


def test_an_old_log_with_relative_topic_names_is_read_by_the_campaign_and_the_report(tmp_path):
    from tensegrity_eval.campaigns.campaign import load_outcomes
    from tensegrity_eval.campaigns.analyses import write_report

    path, rec = _old_style_log(tmp_path)
    (outcome,) = load_outcomes(tmp_path / "trials")
    assert outcome.record == rec and "namespace" not in outcome.extra
    files = write_report([outcome], tmp_path, title="old")
    row = (tmp_path / "results.csv").read_text().splitlines()[1].split(",")
    assert (row[0], row[4], row[5]) == ("10", "1", "1")  # gait 10: 1 success in 1 trial
    assert files["report"].exists()


def test_replay_puts_an_old_logs_relative_topics_into_the_given_namespace(tmp_path):
    from tensegrity_eval.logs.replay import replay_topics

    path, _ = _old_style_log(tmp_path)
    assert replay_topics(path, "/replayed") == {
        "actuator_state": ("/replayed/actuator_state", "actuator_state"),
        "/diagnostics": ("/diagnostics", "/diagnostics")}
    assert replay_topics(path)["actuator_state"] == ("actuator_state", "actuator_state")


def test_replay_moves_a_fully_qualified_log_to_the_given_namespace(tmp_path):
    """The layout between relative and canonical names: fully qualified under the
    robot's namespace, which the metadata records."""
    from tensegrity_eval.logs.mcaplog import read_trial_metadata
    from tensegrity_eval.logs.replay import replay_topics

    old, rec = _old_style_log(tmp_path)
    _, extra = read_trial_metadata(old)
    path = tmp_path / "new" / "g10-s000.mcap"
    cdr = bytes(12)
    _write_earlier_layout(path, [("/w0/actuator_state", "sensor_msgs/msg/JointState", cdr, 1),
                                 ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", cdr,
                                  2)], rec, {**extra, "namespace": "/w0"})
    assert replay_topics(path, "/replayed") == {
        "/w0/actuator_state": ("/replayed/actuator_state", "actuator_state"),
        "/diagnostics": ("/diagnostics", "/diagnostics")}
    assert replay_topics(path)["/w0/actuator_state"] == ("/w0/actuator_state", "actuator_state")
