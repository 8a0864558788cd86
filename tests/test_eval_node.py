"""The eval node as ROS users see it: its parameters, and what a campaign leaves behind on
the sim nodes the user started."""
from __future__ import annotations

import threading

import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events

from conftest import spin_until
from simclient import start_sim, stop_process
from tensegrity_eval.campaigns.config import WORKERS_RANGE
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.nodes.eval_node import EVAL_PARAMETERS, EvalNode
from tensegrity_eval.runtime.graph import CAMPAIGN_SIM_SETTINGS, run_campaign
from tensegrity_sim.sim_node import parameter_help

pytestmark = pytest.mark.ros

NS = "/evaltest"


def test_the_eval_node_declares_its_parameters_with_descriptions_and_ranges(ros):
    node = EvalNode()
    probe = ros.create_node("eval_param_probe")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    ex.add_node(probe)
    try:
        client = AsyncParameterClient(probe, "/eval_node")
        assert client.wait_for_services(timeout_sec=30)
        fut = client.list_parameters()  # what `ros2 param list /eval_node` asks
        assert spin_until(probe, fut.done, 20, executor=ex)
        names = set(fut.result().result.names)
        assert {"analysis", "config", "out", "workers", "samples", "gaits",
                "namespaces"} <= names
        fut = client.describe_parameters([p.name for p in EVAL_PARAMETERS])
        assert spin_until(probe, fut.done, 20, executor=ex)
        d = {x.name: x for x in fut.result().descriptors}
        assert all(x.description and x.read_only for x in d.values())
        (r,) = d["workers"].integer_range
        assert (r.from_value, r.to_value) == WORKERS_RANGE
        assert d["analysis"].additional_constraints == "one of robustness, sensitivity"
    finally:
        probe.destroy_node()
        node.destroy_node()


class ParamProbe:
    """Reads a node's parameters; publishes nothing on the robot's topics (a campaign
    refuses to run on a robot whose topics someone else publishes on)."""

    def __init__(self, ros, target: str):
        self.node = ros.create_node("evaltest_probe")
        self.client = AsyncParameterClient(self.node, target)

    def get(self, names) -> dict:
        fut = self.client.get_parameters(list(names))
        assert spin_until(self.node, fut.done, 20)
        return {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values, strict=True)}


@pytest.fixture()
def user_sim(ros):
    """A sim node the user started: real time, its own start face and publish rate."""
    proc = start_sim(NS, "real_time_factor:=1.0", "publish_rate:=20.0", "start_face:=TO-5")
    probe = ParamProbe(ros, f"{NS}/sim_node")
    try:
        if not probe.client.wait_for_services(timeout_sec=60):
            pytest.fail("sim node did not come up:\n" + stop_process(proc))
        yield probe
    finally:
        probe.node.destroy_node()
        out = stop_process(proc)
        assert proc.returncode in (0, -2), out


def _all_parameters(probe) -> dict:
    return probe.get([p.name for p in parameter_help()])


def test_a_campaign_on_a_users_sim_node_steps_it_fast_and_restores_its_parameters(ros, user_sim,
                                                                                  tmp_path):
    before = _all_parameters(user_sim)
    # the sim node's parameter events, as `ros2 param` tools see them
    listener = ros.create_node("evaltest_events")
    changes: list[tuple[str, object]] = []

    def on_event(ev: ParameterEvent):
        if ev.node == f"{NS}/sim_node":
            changes.extend((p.name, parameter_value_to_python(p.value))
                           for p in ev.changed_parameters)

    listener.create_subscription(ParameterEvent, "/parameter_events", on_event,
                                 qos_profile_parameter_events)
    ex = SingleThreadedExecutor()
    ex.add_node(listener)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        # the listener hears the sim node before the campaign starts: set a value it has
        fut = user_sim.client.set_parameters([Parameter("marker_rate", value=10.0)])
        assert spin_until(user_sim.node, fut.done, 20)
        assert spin_until(user_sim.node, lambda: ("marker_rate", 10.0) in changes, 20)
        changes.clear()
        config = load_config("robustness", overrides={"samples": 1, "gaits": [10], "workers": 1})
        outcomes, _ = run_campaign(config, tmp_path, [NS], progress=False)
    finally:
        stop.set()
        spinner.join(5)
        listener.destroy_node()
    assert [o.record.trial_id for o in outcomes] == ["g10-s000"]
    assert outcomes[0].record.outcome in ("success", "failure", "timeout", "infeasible")
    # the campaign ran in its stepping mode, whatever the node was started with ...
    rtf = [v for n, v in changes if n == "real_time_factor"]
    assert rtf[0] == CAMPAIGN_SIM_SETTINGS["real_time_factor"] == 0.0
    lockstep = [v for n, v in changes if n == "lockstep"]
    assert lockstep == [True, False]  # the campaign drove its clock, then gave it back
    assert any(n == "tendon_stiffness" for n, _ in changes)  # the sample was set
    # ... and every parameter is back to what it was before
    assert rtf[-1] == 1.0
    assert _all_parameters(user_sim) == before
    assert before["start_face"] == "TO-5" and before["publish_rate"] == 20.0
