"""The eval node's campaign feedback (``~/progress``), result (``~/result``) and cancel
(``~/cancel``): the parts of a campaign action that the installed interfaces allow
(tensegrity_eval.nodes.progress says why no action type)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from tensegrity_eval.logs.mcaplog import trial_files
from tensegrity_eval.nodes.progress import Progress, progress_at_start


def test_progress_counts_the_trials_found_on_disk_and_this_runs_and_estimates_the_rest():
    p = Progress(total=10, before=4, successes_before=3, started=100.0)
    assert p.eta_s(now=101.0) is None  # no pace yet
    p.add("success")
    p.add("failure")
    d = p.as_dict(now=110.0)  # 2 trials in 10 s, 4 left
    assert d == {"state": "running", "done": 6, "total": 10, "successes": 4, "failure": 1,
                 "eta_s": 20.0}


def test_progress_at_start_reads_only_the_planned_trials_logged_in_the_directory(tmp_path):
    for name in ("g01-s000", "g01-s001", "g99-s000"):
        (tmp_path / f"{name}.mcap").write_bytes(b"")

    class Rec:
        def __init__(self, ok):
            self.success = ok

    records = {"g01-s000": Rec(True), "g01-s001": Rec(False)}
    p = progress_at_start(["g01-s000", "g01-s001", "g01-s002"], tmp_path,
                          lambda path: records[path.stem])
    assert (p.total, p.before, p.successes_before) == (3, 2, 1)


@pytest.mark.ros
@pytest.mark.slow
def test_cancel_stops_the_campaign_keeps_the_finished_trials_and_it_resumes(ros, tmp_path):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from conftest import spin_until
    from tensegrity_msgs_py.interfaces import OPERATOR_QOS

    out = tmp_path / "out"
    ns = f"/progress_{os.getpid()}"
    args = [sys.executable, "-m", "tensegrity_eval.nodes.eval_node", "--ros-args", "-r",
            f"__ns:={ns}", "-p", "samples:=3", "-p", "gaits:=[10, 1]", "-p", "workers:=1",
            "-p", f"out:={out}"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = ros.create_node("progress_client", namespace=ns)
    got: list[dict] = []
    node.create_subscription(String, f"{ns}/eval_node/progress",
                             lambda m: got.append(json.loads(m.data)), OPERATOR_QOS.to_rclpy())
    cancel = node.create_client(Trigger, f"{ns}/eval_node/cancel")
    try:
        assert spin_until(node, lambda: any(g["done"] >= 1 for g in got), 240), got
        first = got[0]
        assert (first["state"], first["total"]) == ("running", 6)
        assert cancel.wait_for_service(timeout_sec=30)
        fut = cancel.call_async(Trigger.Request())
        assert spin_until(node, fut.done, 60)
        assert fut.result().success and "resume" in fut.result().message
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err[-2000:]
        kept = trial_files(out / "trials")
        assert 1 <= len(kept) < 6
        assert spin_until(node, lambda: got[-1]["state"] == "stopped", 10)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(60)
        node.destroy_node()
    # the same command resumes: the kept trials count as done from the start
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(trial_files(out / "trials")) == 6


def test_the_result_of_a_stopped_campaign_says_why_and_what_was_done():
    from tensegrity_eval.nodes.progress import stopped_text

    p = Progress(total=6, before=1, successes_before=1)
    p.add("success")
    p.add("failure")
    assert stopped_text(p, "cancelled through ~/cancel", "start it again").splitlines() == [
        "campaign cancelled through ~/cancel: 3 of 6 planned trials logged (1 found on disk "
        "when it started, 2 run now: 1 failure, 1 success); 2 success(es) in all",
        "INCOMPLETE: 3 planned trial(s) did not run; every finished trial is kept: start it "
        "again to resume"]


@pytest.mark.ros
@pytest.mark.slow
def test_a_cancelled_campaign_publishes_its_result_saying_so_and_what_was_done(ros, tmp_path):
    """Issue 34, item 4: after ~/cancel the node exited without a ~/result, so whoever
    waited on it waited for ever. It now says the campaign was cancelled, and how far."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from conftest import spin_until
    from tensegrity_msgs_py.interfaces import OPERATOR_QOS

    out = tmp_path / "out"
    ns = f"/cancelled_{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "tensegrity_eval.nodes.eval_node",
                             "--ros-args", "-r", f"__ns:={ns}", "-p", "samples:=8", "-p",
                             "gaits:=[10]", "-p", "workers:=1", "-p", f"out:={out}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = ros.create_node("cancelled_client", namespace=ns)
    progress: list[dict] = []
    results: list[str] = []
    qos = OPERATOR_QOS.to_rclpy()
    node.create_subscription(String, f"{ns}/eval_node/progress",
                             lambda m: progress.append(json.loads(m.data)), qos)
    node.create_subscription(String, f"{ns}/eval_node/result", lambda m: results.append(m.data),
                             qos)
    cancel = node.create_client(Trigger, f"{ns}/eval_node/cancel")
    try:
        assert spin_until(node, lambda: any(g["done"] >= 1 for g in progress), 240), progress
        assert cancel.wait_for_service(timeout_sec=30)
        fut = cancel.call_async(Trigger.Request())
        assert spin_until(node, fut.done, 60) and fut.result().success
        assert spin_until(node, lambda: bool(results), 60), "no ~/result after ~/cancel"
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err[-2000:]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(60)
        node.destroy_node()
    kept = len(trial_files(out / "trials"))
    assert 1 <= kept < 8
    (result,) = results
    first, second = result.splitlines()
    assert first.startswith(f"campaign cancelled through ~/cancel: {kept} of 8 planned trials "
                            f"logged (0 found on disk when it started, {kept} run now: "), result
    assert second == (f"INCOMPLETE: {8 - kept} planned trial(s) did not run; every finished "
                      "trial is kept: start eval_node again with the same parameters to resume")


@pytest.mark.ros
def test_a_stopped_campaigns_result_counts_a_trial_logged_before_its_outcome_was_reported(
        ros, tmp_path):
    """A trial in flight when ~/cancel came commits its log as the campaign stops, before
    its outcome reaches the node (CI under load: 2 logged, the result said 1). The result
    counts what is on disk."""
    import shutil

    from conftest import run_robustness
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.logs.mcaplog import read_trial_record
    from tensegrity_eval.nodes.eval_node import ProgressInterface

    overrides = {"samples": 2, "gaits": [1], "workers": 1}
    logs = trial_files(run_robustness(tmp_path / "ran", "local", overrides) / "trials")
    out = tmp_path / "out"
    (out / "trials").mkdir(parents=True)
    shutil.copy(logs[0], out / "trials")  # on disk when the campaign started
    node = ros.create_node(f"stopped_count_{os.getpid()}")
    try:
        iface = ProgressInterface(node, load_config("robustness", overrides=overrides), str(out))
        assert iface.progress.as_dict()["done"] == 1
        shutil.copy(logs[1], out / "trials")  # committed as it stopped, never reported
        iface.stopped("SIGTERM")
    finally:
        node.destroy_node()
    d = iface.progress.as_dict()
    assert (d["state"], d["done"], d["total"]) == ("stopped", 2, 2)
    assert d["successes"] == sum(read_trial_record(p).success for p in logs)
