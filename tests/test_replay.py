"""`tensegrity-eval replay` republishes a trial on its topics with its timing."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState

from conftest import spin_until
from tensegrity_eval.campaigns.campaign import load_config
from tensegrity_eval.runtime.graph import run_campaign
from tensegrity_eval.logs.mcaplog import channel_types, iter_messages, read_trial_metadata, trial_files
from tensegrity_msgs_py import interfaces as I

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    config = load_config("robustness", overrides={"samples": 1, "gaits": [10], "workers": 1})
    run_campaign(config, out, progress=False)
    return trial_files(out / "trials")[0]


def test_replay_republishes_state_on_the_original_topic_with_original_spacing(ros, trial_log):
    node = ros.create_node("replay_listener", namespace="/replayed")
    got = []
    node.create_subscription(JointState, I.ACTUATOR_STATE_TOPIC,
                             lambda m: got.append((time.monotonic(), m)),
                             I.STATE_QOS.to_rclpy())
    state = "/actuator_state"  # the canonical name; the run's namespace is in the metadata
    logged = [d for t, _, d, _, _ in iter_messages(trial_log) if t == state]
    stamps = []
    for t, _, _d, log_ns, _ in iter_messages(trial_log):
        if t == state:
            stamps.append(log_ns)
    sim_span = (stamps[-1] - stamps[0]) * 1e-9
    rate = 20.0
    proc = subprocess.Popen([sys.executable, "-m", "tensegrity_eval.cli", "replay", str(trial_log),
                             "--rate", str(rate), "--namespace", "/replayed",
                             # time for DDS discovery on a loaded machine: messages before
                             # the subscription matches are lost (volatile QoS)
                             "--delay", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert spin_until(node, lambda: len(got) >= len(logged), timeout=60)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    from rclpy.serialization import deserialize_message

    first = deserialize_message(logged[0], JointState)
    assert got[0][1].position.tolist() == list(first.position)
    wall_span = got[-1][0] - got[0][0]
    # stamps are sim time, replayed 20x faster (the reset gap included). Pacing sleeps, so
    # the replay is never faster than that whatever the load; on a loaded machine it may
    # be slower. The receive times carry DDS delivery jitter (a late first message shortens
    # the span), so the bound leaves a fifth: unpaced, the messages would come in a burst
    # of a few milliseconds.
    assert wall_span >= 0.8 * sim_span / rate


def test_a_trial_log_names_its_topics_canonically_and_records_the_namespace(trial_log):
    _, extra = read_trial_metadata(trial_log)
    ns = extra["namespace"]
    assert ns.startswith("/tensegrity_") and ns.endswith("_w0")  # the campaign's own worker
    topics = set(channel_types(trial_log))
    assert topics == {"/actuator_state", "/robot_state", "/markers", "/actuator_command",
                      "/diagnostics", "/robot_nodes", "/robot_centroid", "/robot_face", "/tf"}
    assert not any(ns in t for t in topics)


def test_replay_without_a_namespace_publishes_under_the_canonical_names(trial_log):
    from tensegrity_eval.logs.replay import replay_topics

    topics = replay_topics(trial_log)
    assert topics["/actuator_state"] == ("/actuator_state", "actuator_state")
    assert topics["/robot_nodes"] == ("/robot_nodes", "robot_nodes")
    assert topics["/tf"] == ("/tf", "/tf") and topics["/diagnostics"][0] == "/diagnostics"
    moved = replay_topics(trial_log, "/robot2")
    assert moved["/actuator_state"] == ("/robot2/actuator_state", "actuator_state")
    assert moved["/tf"][0] == "/tf"
