"""Navigation notices a killed robot node at once and claims no hold for it (issue 21,
item 11). Before: the run noticed only after the 10 s stale timeout ("no state from ...
for 10 s") and then reported "actuators held at their measured lengths" for a node that
was gone. The reason a run gives is the evidence of *how* it noticed: the process
(``... is gone``), not the silence."""
from __future__ import annotations

import os
import signal

import pytest

pytestmark = pytest.mark.ros


def _assert_noticed_through_the_process(reason: str) -> None:
    assert reason.startswith("link lost: "), reason
    assert "is gone (killed or exited)" in reason, reason
    assert "no state from" not in reason, reason  # not the stale timeout
    assert "held at their measured lengths" not in reason, reason
    assert "no hold commanded" in reason, reason


def test_a_user_sim_node_killed_mid_navigation_is_seen_through_its_process(model, tmp_path):
    from tensegrity_eval.runtime.graph import start_sim_nodes, stop_processes
    from tensegrity_eval.nodes.navigator_node import run_navigation

    (worker,) = start_sim_nodes(1, prefix=f"/killed_{os.getpid()}_w")
    try:  # the node is the user's here: run_navigation gets only its namespace
        res, mcap, _ = run_navigation(
            model, (0.25, 0.0), tmp_path, namespace=worker.namespace, step_limit=10,
            on_gait=lambda r: os.kill(worker.proc.pid, signal.SIGKILL))
    finally:
        stop_processes([(worker.namespace, worker.proc)])
    assert not res.reached and res.gaits == 1
    _assert_noticed_through_the_process(res.reason)
    assert str(worker.proc.pid) in res.reason


def test_the_sim_node_navigate_started_killed_mid_navigation_is_seen_at_once(model, tmp_path):
    import psutil

    from tensegrity_eval.nodes.navigator_node import run_navigation

    def kill_my_sim_node(_record) -> None:
        (sim,) = [p for p in psutil.Process().children(recursive=True)
                  if "tensegrity_sim.sim_node" in " ".join(p.cmdline())]
        sim.send_signal(signal.SIGKILL)

    res, _, _ = run_navigation(model, (0.25, 0.0), tmp_path, step_limit=10,
                               on_gait=kill_my_sim_node)
    assert not res.reached and res.gaits == 1
    assert res.reason.startswith("link lost: sim worker "), res.reason
    assert "no state from" not in res.reason and "held at their" not in res.reason
    assert "no hold commanded" in res.reason


def test_a_watch_of_a_process_that_is_not_there_says_gone_and_an_empty_one_says_alive():
    import subprocess
    import sys

    from tensegrity_eval.runtime.liveness import ProcessWatch, pids_with_low_bits

    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert p.pid in pids_with_low_bits(p.pid & 0xFFFF)
        w = ProcessWatch("/x/sim_node", [p.pid])
        assert w.alive()
        p.kill()
        p.wait(10)
        assert not w.alive() and f"process {p.pid} of /x/sim_node is gone" in w.exit_text()
    finally:
        p.kill()
    assert ProcessWatch("/elsewhere/sim_node").alive()  # nothing found: the timeout decides
