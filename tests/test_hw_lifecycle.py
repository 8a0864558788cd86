"""The hardware node is a managed (lifecycle) node: unconfigured -> configure (port open,
HELLO checked) -> inactive (state published, commands refused) -> activate (actuators
enabled) -> deactivate (STOP: stop and hold) -> cleanup (port closed). Driven through the
lifecycle services ``ros2 lifecycle`` calls (lifecycle_msgs/srv/ChangeState, GetState),
against the firmware emulator over a real pty.

No test asserts a duration: waits are generous upper bounds on events that must happen.
"""
from __future__ import annotations

import time

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState

from hwtools import Output, start_emulator, start_hw_node
from simclient import SimClient, stop_process

pytestmark = pytest.mark.ros

NS = "/hw_lifecycle"
NODE = f"{NS}/hw_node"


class Lifecycle:
    """A client of a node's lifecycle services."""

    def __init__(self, client: SimClient, node: str):
        self.c = client
        self.get = client.node.create_client(GetState, f"{node}/get_state")
        self.change = client.node.create_client(ChangeState, f"{node}/change_state")
        assert self.get.wait_for_service(timeout_sec=60)
        assert self.change.wait_for_service(timeout_sec=60)

    def _call(self, cli, req):
        fut = cli.call_async(req)
        assert self.c.spin(fut.done, 60), "no answer"
        return fut.result()

    def state(self) -> str:
        """The node's lifecycle state. Asked again when no answer comes in 10 s: under load
        DDS may match the service's request topic before its reply topic, and a reply
        sent before that is lost (wait_for_service only waits for the request topic);
        asking is idempotent, a transition is not, so only this call is retried."""
        for _ in range(6):
            fut = self.get.call_async(GetState.Request())
            if self.c.spin(fut.done, 10):
                return fut.result().current_state.label
            self.get.remove_pending_request(fut)
        raise AssertionError("no answer to get_state in 60 s")

    def transition(self, tid: int) -> bool:
        return self._call(self.change, ChangeState.Request(
            transition=Transition(id=tid))).success


def _rejections(client: SimClient) -> list[str]:
    return [d.message for d in client.diagnostics if "rejected actuator command" in d.message]


@pytest.fixture(scope="module")
def managed(ros):
    emulator, path = start_emulator()
    node = start_hw_node(NS, path, "autostart:=false")
    out = Output(node)
    client = SimClient(ros, NS, name="lifecycle_client", node_name="hw_node")
    try:
        yield Lifecycle(client, NODE), client, out
    finally:
        client.close()
        stop_process(node)
        emulator.terminate()
        emulator.wait(5)


def test_it_starts_unconfigured_with_no_port_open_and_refuses_commands(managed):
    lc, client, out = managed
    assert lc.state() == "unconfigured"
    client.command({"A1": 0.21})
    assert client.spin(lambda: any("unconfigured" in m for m in _rejections(client)), 30)
    assert client.states == [] and "connected to" not in out.text


def test_configure_opens_the_port_checks_hello_and_publishes_state_but_moves_nothing(managed):
    lc, client, out = managed
    assert lc.transition(Transition.TRANSITION_CONFIGURE)
    assert lc.state() == "inactive"
    assert "firmware 1.1.0" in out.text
    assert client.spin(lambda: len(client.states) > 5, 30)
    client.diagnostics.clear()
    client.command({"A1": 0.21})
    assert client.spin(lambda: any("inactive" in m for m in _rejections(client)), 30)
    n = len(client.states)
    assert client.spin(lambda: len(client.states) > n + 10, 30)
    assert all(abs(s.lengths[0] - 0.2) < 1e-4 for s in client.states)
    assert client.robot and {r.node_active for r in client.robot} == {False}


def test_activate_enables_the_actuators(managed):
    lc, client, _ = managed
    assert lc.transition(Transition.TRANSITION_ACTIVATE)
    assert lc.state() == "active"
    # the states published from now on say so, with the activation counted in them
    client.robot.clear()
    assert client.spin(lambda: len(client.robot) > 3, 30)
    assert [(r.node_active, r.activations, r.deactivations) for r in client.robot[1:]] \
        == [(True, 1, 0)] * (len(client.robot) - 1)
    client.command({"A1": 0.21})
    assert client.spin(lambda: client.states[-1].lengths[0] > 0.203, 30)


def test_deactivate_stops_and_holds_and_refuses_commands(managed):
    lc, client, _ = managed
    assert lc.transition(Transition.TRANSITION_DEACTIVATE)
    assert lc.state() == "inactive"
    n = len(client.states)
    assert client.spin(lambda: len(client.states) > n + 5, 30)
    held = client.states[-1].lengths[0]
    assert (client.robot[-1].node_active, client.robot[-1].deactivations) == (False, 1)
    assert 0.2 < held < 0.21  # stopped on the way (14 mm/s: 10 mm take > 0.7 s)
    client.diagnostics.clear()
    client.command({"A1": 0.25})
    assert client.spin(lambda: any("inactive" in m for m in _rejections(client)), 30)
    time.sleep(0.5)
    n = len(client.states)
    assert client.spin(lambda: len(client.states) > n + 10, 30)
    assert all(abs(s.lengths[0] - held) < 1e-6 for s in client.states[n:])


def test_cleanup_closes_the_port(managed):
    lc, client, out = managed
    assert lc.transition(Transition.TRANSITION_CLEANUP)
    assert lc.state() == "unconfigured"
    client.diagnostics.clear()
    assert client.spin(lambda: any(d.name.endswith(": link") and
                                   {kv.key: kv.value for kv in d.values}.get("lifecycle_state")
                                   == "unconfigured" and d.message == "not configured"
                                   for d in client.diagnostics), 30)


def test_configure_fails_and_stays_unconfigured_when_no_firmware_answers(ros):
    ns = "/hw_lifecycle_silent"
    node = start_hw_node(ns, "socket://127.0.0.1:9", "autostart:=false", "hello_timeout:=0.5")
    out = Output(node)
    client = SimClient(ros, ns, name="silent_client", node_name="hw_node")
    try:
        lc = Lifecycle(client, f"{ns}/hw_node")
        assert not lc.transition(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == "unconfigured"
        assert out.wait_for("configure failed: no compatible HELLO"), out.text
        assert node.poll() is None and "Traceback" not in out.text
    finally:
        client.close()
        stop_process(node)


def test_autostart_brings_the_node_up_active(ros):
    emulator, path = start_emulator()
    ns = "/hw_lifecycle_auto"
    node = start_hw_node(ns, path)
    client = SimClient(ros, ns, name="auto_client", node_name="hw_node")
    try:
        lc = Lifecycle(client, f"{ns}/hw_node")
        assert client.spin(lambda: lc.state() == "active", 30)
        assert State.PRIMARY_STATE_ACTIVE == 3
    finally:
        client.close()
        stop_process(node)
        emulator.terminate()
        emulator.wait(5)


def test_the_campaign_waits_for_a_state_of_the_active_node_before_its_first_trial(ros):
    """A node that answers ``active`` on get_state may still have states of before its
    activation on the way (hw_node's autostart): the campaign's robot backend is ready
    only once a state that counts the activation came, else that state's activation is
    taken for one during the first trial (which is then aborted). Planted node: a
    get_state service that says active, and states that say inactive, then active."""
    import threading

    from rclpy.executors import MultiThreadedExecutor
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import State as LcState

    from tensegrity_eval.trial.ros_backend import RosBackend
    from tensegrity_msgs_py import conversions as C
    from tensegrity_msgs_py import interfaces as I

    ns = "/hw_lifecycle_planted"
    robot = ros.create_node("hw_node", namespace=ns)
    counts = {"activations": 0}

    def get_state(_req, res):
        res.current_state = LcState(id=LcState.PRIMARY_STATE_ACTIVE, label="active")
        return res

    robot.create_service(GetState, "hw_node/get_state", get_state)
    pub = robot.create_publisher(DiagnosticArray, I.ROBOT_STATE_TOPIC,
                                 I.ROBOT_STATE_QOS.to_rclpy())
    stamp = [0]

    def publish():
        stamp[0] += 20_000_000
        pub.publish(C.robot_state_to_msg(I.RobotState(
            face="TO-5", settled=True, source="hw", stamp_ns=stamp[0], watchdog_stops=0,
            link_sessions=1, firmware_restarts=0, deactivations=0,
            activations=counts["activations"], firmware="planted", robot_session="s1")))

    robot.create_timer(0.02, publish)
    campaign = ros.create_node("planted_campaign")
    backend = RosBackend(campaign, ns, node_name="hw_node", kind="hw", stale_after=3.0)
    ex = MultiThreadedExecutor()
    ex.add_node(robot)
    ex.add_node(campaign)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        assert not backend.wait_active(3.0)  # says active, publishes inactive
        assert backend.robot_state().node_active is False
        counts["activations"] = 1
        assert backend.wait_active(30.0)
        assert backend.robot_state().node_active is True
    finally:
        ex.shutdown(timeout_sec=2.0)
        spinner.join(5.0)
        campaign.destroy_node()
        robot.destroy_node()
