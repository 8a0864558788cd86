"""A small campaign end to end over real DDS: sim nodes, eval node, MCAP logs, report."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import yaml

from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.runtime.graph import run_campaign
from tensegrity_eval.logs.mcaplog import (PART_SUFFIX, read_trial_record,
                                    trial_files)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def robustness(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    config = load_config("robustness", overrides={"samples": 3, "gaits": [1, 10], "workers": 2})
    outcomes, files = run_campaign(config, out, progress=False)
    return config, out, outcomes, files


def test_every_planned_trial_ran_and_was_logged(robustness):
    config, out, outcomes, files = robustness
    ids = sorted(t.trial_id for t in plan(config))
    assert sorted(o.record.trial_id for o in outcomes) == ids
    assert sorted(p.stem for p in trial_files(out / "trials")) == ids
    assert all(o.record.outcome in ("success", "failure", "timeout", "infeasible") for o in outcomes)


def test_results_csv_has_one_row_per_gait_with_wilson_intervals(robustness):
    _, out, outcomes, _ = robustness
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == ("gait_id,type,n_actuators,scale,successes,trials,success_rate,"
                        "ci_low,ci_high")
    rows = [line.split(",") for line in lines[1:]]
    assert [r[0] for r in rows] == ["1", "10"]
    for r in rows:
        s, n, rate, lo, hi = int(r[4]), int(r[5]), float(r[6]), float(r[7]), float(r[8])
        # every feasible sample of the gait counts; an infeasible one is left out
        feasible = sum(1 for o in outcomes
                       if o.record.gait_id == int(r[0]) and o.record.outcome != "infeasible")
        assert n == feasible >= 1 and s == sum(o.record.success for o in outcomes
                                               if o.record.gait_id == int(r[0]))
        assert rate == pytest.approx(s / n, abs=1e-4) and lo <= rate <= hi
    for name in ("report.md", "success_rates.png", "convergence.png"):
        assert (out / name).stat().st_size > 0


def test_mcap_files_pass_the_mcap_readers_crc_and_summary_checks(robustness):
    from mcap.reader import make_reader

    _, out, _, _ = robustness
    for p in trial_files(out / "trials"):
        with open(p, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()
            n = sum(1 for _ in reader.iter_messages())
        assert summary is not None and summary.statistics.message_count == n > 0
        topics = {c.topic for c in summary.channels.values()}
        assert {"/actuator_state", "/robot_state", "/markers", "/tf"} <= topics
        if not read_trial_record(p).reason.startswith("start face not held"):
            assert "/actuator_command" in topics
        for c in summary.channels.values():
            assert c.message_encoding == "cdr"
            qos = yaml.safe_load(c.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] in ("reliable", "best_effort") and qos[0]["depth"] >= 1
            assert c.metadata["topic_type_hash"].startswith("RIHS01_")
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}


def test_rosbags_reads_every_message_with_strict_cdr_framing(robustness):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    _, out, _, _ = robustness
    store = get_typestore(Stores.ROS2_JAZZY)
    for p in trial_files(out / "trials"):
        with Reader(p) as r:
            n = 0
            for conn, _, raw in r.messages():
                store.deserialize_cdr(raw, conn.msgtype)  # raises on trailing bytes
                n += 1
            assert n > 0


def test_logged_state_streams_have_no_gaps_outside_the_reset(robustness):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from tensegrity_eval.campaigns.config import CAMPAIGN_PUBLISH_RATE
    from tensegrity_eval.logs.mcaplog import iter_messages

    period = 1.0 / CAMPAIGN_PUBLISH_RATE
    _, out, _, _ = robustness
    for p in trial_files(out / "trials"):
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                  for m in (deserialize_message(d, JointState)
                            for t, _, d, _, _ in iter_messages(p)
                            if t.endswith("/actuator_state"))]
        assert stamps, p.name  # the filter found the stream
        gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False) if b - a > 1.5 * period]
        assert len(gaps) <= 1, f"{p.name}: gaps {gaps}"  # the settle inside ~/reset


def test_trial_metadata_carries_the_sample_and_the_outcome(robustness):
    from tensegrity_msgs_py.conversions import trial_to_metadata

    config, out, outcomes, _ = robustness
    live = {o.record.trial_id: o.record for o in outcomes}
    for p in trial_files(out / "trials"):
        rec = read_trial_record(p)
        assert trial_to_metadata(rec) == trial_to_metadata(live[rec.trial_id])  # NaN-safe
        assert set(rec.parameters) == {"tendon_stiffness", "initial_prestress",
                                       "equivalent_node_mass", "actuation_factor", "slope"}
        assert rec.seed == config.seed and rec.code_version and rec.backend == "sim"


def test_report_from_mcap_alone_equals_the_live_report(robustness, tmp_path):
    _, out, _, _ = robustness
    copy = tmp_path / "copy"
    shutil.copytree(out / "trials", copy / "trials")
    res = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "report", str(copy)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    for name in ("results.csv", "report.md"):
        assert (copy / name).read_text() == (out / name).read_text()


def test_rerunning_the_same_campaign_skips_the_trials_already_done(robustness):
    config, out, _, _ = robustness
    before = {p.name: p.stat().st_mtime_ns for p in trial_files(out / "trials")}
    outcomes, _ = run_campaign(config, out, progress=False)
    after = {p.name: p.stat().st_mtime_ns for p in trial_files(out / "trials")}
    assert before == after and len(outcomes) == len(before)


def test_a_sigkilled_campaign_resumes_and_every_trial_is_present_exactly_once(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness", "--samples",
           "5", "--gaits", "1,10", "--workers", "2", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(trial_files(out / "trials")) < 3 \
            if (out / "trials").exists() else time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its sim nodes, mid-trial
    proc.wait()
    done_before = {p.name for p in trial_files(out / "trials")}
    assert 3 <= len(done_before) < 10
    for p in trial_files(out / "trials"):
        read_trial_record(p)  # completed logs are intact
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    files = trial_files(out / "trials")
    names = [p.stem for p in files]
    assert sorted(names) == sorted(f"g{g:02d}-s{s:03d}" for g in (1, 10) for s in range(5))
    assert not list((out / "trials").glob("*" + PART_SUFFIX))
    assert done_before <= {p.name for p in files}
    outcomes = load_outcomes(out / "trials")
    assert len(outcomes) == 10 and len({o.record.trial_id for o in outcomes}) == 10


def test_sensitivity_campaign_writes_the_table_and_the_tornado(tmp_path):
    config = load_config("sensitivity", overrides={"gaits": [1, 10], "workers": 2})
    outcomes, files = run_campaign(config, tmp_path, progress=False)
    assert len(outcomes) == 22
    lines = (tmp_path / "sensitivity.csv").read_text().splitlines()
    assert lines[0] == "parameter,percentile,gait_type,mean_cm,std_cm"
    assert len(lines) == 1 + 5 * 3 * 2
    assert (tmp_path / "tornado.png").stat().st_size > 10_000


def test_compare_writes_a_table7_style_table_with_fisher_p_values(robustness, tmp_path):
    _, out, _, _ = robustness
    res = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "compare", str(out),
                          str(out), "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    rows = (tmp_path / "compare.csv").read_text().splitlines()
    assert rows[0] == "gait_id,exp_successes,exp_trials,sim_successes,sim_trials,fisher_p"
    assert len(rows) == 3 and all(float(r.split(",")[-1]) == pytest.approx(1.0) for r in rows[1:])
    assert "Fisher" in (tmp_path / "compare.md").read_text()
