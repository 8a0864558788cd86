"""`tensegrity-eval replay` republishes a trial on its topics with its timing."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState

from conftest import spin_until
from tensegrity_eval.campaigns.loading import load_config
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
                             # messages before the subscription matches are lost (volatile
                             # QoS), and discovery takes as long as the machine's load makes
                             # it: wait for the match, then a second for its other side
                             "--wait-for", state, "--wait-timeout", "50", "--delay", "1"],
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


def test_replay_waiting_for_a_subscriber_that_never_comes_publishes_nothing_and_exits_3(
        trial_log):
    proc = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "replay", str(trial_log),
                           "--namespace", "/nobody_listens", "--wait-for", "/actuator_state",
                           "--wait-timeout", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3
    assert "no subscriber matched /actuator_state within 1 s; nothing was published" in proc.stderr
    assert "published" not in proc.stdout


def test_replay_refuses_to_wait_for_a_topic_the_log_does_not_have(trial_log):
    proc = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "replay", str(trial_log),
                           "--wait-for", "/cmd_vel", "--wait-timeout", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "cannot wait for /cmd_vel: not a replayed topic of this log" in proc.stderr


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


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A trial log of the campaign's own writer, its messages in one chunk (no campaign run)."""
    from rclpy.serialization import serialize_message

    from tensegrity_eval.logs.mcaplog import TrialLog

    path = tmp_path_factory.mktemp("damaged") / "g01-s000.mcap"
    with TrialLog(path) as log:
        for k in range(300):
            msg = JointState(name=["A1"], position=[0.2 + k * 1e-5])
            log.write("actuator_state", "sensor_msgs/msg/JointState", I.STATE_QOS,
                      serialize_message(msg), k * 10_000_000)
        log.commit(I.TrialRecord("replay", "g01-s000", 1, "TC-6", "TO-11", "TO-11", {}, 0,
                                 "success"))
    return path


def _damage(path, how: str) -> bytes:
    from mcap.reader import make_reader

    data = path.read_bytes()
    if how == "truncated":  # a copy cut short, a disk that filled up
        return data[:len(data) // 2]
    if how == "cut in its summary":
        return data[:-40]
    if how == "a flipped byte in its chunk":  # the summary reads: the damage shows later
        with open(path, "rb") as fh:
            (chunk,) = make_reader(fh).get_summary().chunk_indexes
        out = bytearray(data)
        out[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
        return bytes(out)
    return b"not an mcap file"


@pytest.mark.slow
@pytest.mark.parametrize("how", ["truncated", "cut in its summary", "a flipped byte in its chunk",
                                 "not an mcap"])
def test_replay_of_a_damaged_log_is_one_line_naming_the_file(small_log, tmp_path, how):
    """Issue 34, item 4: a truncated log gave mcap's RecordLengthLimitExceeded as a
    traceback (render gave one line). Every way mcap's reader fails on a damaged file
    is one line naming the file, exit 2."""
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_damage(small_log, how))
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "replay", str(bad),
                        "--delay", "0", "--rate", "0"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"tensegrity-eval replay: {bad}: not a readable MCAP file, "
                           "truncated or corrupt ("), line
    if how == "a flipped byte in its chunk":
        assert "CRCValidationError" in line and "0 message(s) were published before it" in line
