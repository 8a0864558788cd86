"""The robot that knows its truth, unattended (issue 35, item 3): the emulator's placement
channel puts its twin on the face asked, and ``sim_operator`` plays the operator on
hw_node's prompts, so a hardware campaign of several gaits and start faces runs through
hw_node and the serial protocol with no person -- and with a hidden robot, each trial
is that robot's next draw."""
from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time

import pytest
import yaml

from hwtools import start_emulator, start_hw_node
from simclient import stop_process
from tensegrity_hw.placement import PlacementClient, PlacementError, PlacementServer, handle_request
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.robot import robot_description

FACES = frozenset(robot_description().face_names())


def test_a_placement_prompt_names_its_face_and_no_other_prompt_does():
    assert I.placement_prompt_face(I.PLACE_PROMPT.format(face="TC-6")) == "TC-6"
    assert I.placement_prompt_face(I.PLACE_PROMPT.format(face="XX-9")) is None
    assert I.placement_prompt_face(I.FACE_PROMPT) is None
    assert I.placement_prompt_face("Place the robot on TC-6") is None  # not the whole prompt


def test_the_channel_answers_each_request_and_refuses_what_it_cannot_do(tmp_path):
    placed: list[str] = []

    def handle(line: str) -> str:
        return handle_request(line, placed.append, lambda: placed[-1] if placed else "none",
                              FACES)

    server = PlacementServer(str(tmp_path / "op.sock"))
    try:
        with PlacementClient(server.path, timeout=5.0) as client:
            replies: dict[str, object] = {}

            def ask(what, *args):
                t = threading.Thread(target=lambda: replies.__setitem__(
                    what, _call(getattr(client, what), *args)))
                t.start()
                deadline = time.monotonic() + 5.0
                while t.is_alive() and time.monotonic() < deadline:
                    server.poll(handle)
                    time.sleep(0.01)
                t.join(1.0)
                return replies[what]

            assert ask("place", "TO-5") is None and placed == ["TO-5"]
            assert ask("face") == "TO-5"
            err = ask("place", "TX-1")
            assert isinstance(err, PlacementError) and "no face 'TX-1'" in str(err)
        assert handle("jump").startswith("error unknown request")
    finally:
        server.close()
    assert not (tmp_path / "op.sock").exists()


def _call(f, *args):
    try:
        return f(*args)
    except PlacementError as e:
        return e


def test_the_emulator_needs_the_twin_for_an_operator_socket(tmp_path):
    p = subprocess.run([sys.executable, "-m", "tensegrity_hw.emulator", "--operator-socket",
                        str(tmp_path / "op.sock")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--operator-socket needs --twin" in p.stderr


def test_sim_operator_without_a_channel_says_what_to_set():
    p = subprocess.run([sys.executable, "-m", "tensegrity_hw.sim_operator"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "emulator_socket:=PATH" in p.stderr


@pytest.mark.slow
def test_the_emulator_puts_its_twin_on_the_face_asked(tmp_path):
    sock = str(tmp_path / "op.sock")
    emulator, _ = start_emulator("--twin", "--physics", "mujoco", "--start-face", "TO-5",
                                 "--operator-socket", sock)
    try:
        with PlacementClient(sock, timeout=60.0) as client:
            assert client.face() == "TO-5"
            client.place("TC-6")
            assert client.face() == "TC-6"
            with pytest.raises(PlacementError, match="no face 'TC-9'"):
                client.place("TC-9")
            client.place("TO-11")  # the channel still serves after a refusal
            assert client.face() == "TO-11"
    finally:
        emulator.terminate()
        emulator.wait(10)


@pytest.mark.ros
@pytest.mark.slow
def test_a_hardware_campaign_of_a_hidden_robot_runs_with_no_person(ros, tmp_path):
    """Two gaits from two start faces (TC-6 and TO-5), two repeats each, through hw_node
    and the serial link: every placement is asked on the gait's own face and answered by
    sim_operator, every trial settles though the robot's actuators stall at their end
    stops short of their commands, and the hidden robot's fixed values never reach a log."""
    from tensegrity_eval.calibration.model import outcome_class
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.logs.mcaplog import trial_files
    from tensegrity_eval.runtime.graph import run_campaign

    robot = tmp_path / "robot.yaml"
    robot.write_text(yaml.safe_dump({
        "tendon_stiffness": 97.531, "initial_prestress": 6.2468, "equivalent_node_mass": 0.0351,
        "actuation_mean": 1.15, "actuation_sd": 0.05, "slope_mean": 0.05, "slope_sd": 0.01,
        "seed": 3}))
    sock = str(tmp_path / "op.sock")
    emulator, port = start_emulator("--twin", "--physics", "mujoco", "--start-face", "TO-5",
                                    "--hidden-robot", str(robot), "--operator-socket", sock)
    hw = start_hw_node("/robot", port, "start_face:=TO-5")
    operator = subprocess.Popen([sys.executable, "-m", "tensegrity_hw.sim_operator", "--ros-args",
                                 "-r", "__ns:=/robot", "-p", f"emulator_socket:={sock}"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        config = load_config("robustness", overrides={"backend": "hw", "workers": 1,
                                                      "gaits": [1, 10], "samples": 2})
        outcomes, _ = run_campaign(config, tmp_path / "out", ["/robot"], progress=False)
        assert sorted(o.record.trial_id for o in outcomes) == \
            ["g01-r000", "g01-r001", "g10-r000", "g10-r001"]
        for o in outcomes:
            assert o.record.backend == "hw" and o.record.parameters == {}
            # each a trial the calibration reads (not an aborted or infeasible one, which a
            # missed placement would make), and settled: the robot over-delivers (x 1.15),
            # so gait 1's actuators hit their end stops before their feedback reads the
            # command, and the firmware calls them moving for ever -- a stop short of the
            # target is still a stop (hw_node)
            assert outcome_class(o.record) is not None, o.record.reason
            assert o.record.outcome in ("success", "failure"), o.record.reason
    finally:
        said = stop_process(operator)
        stop_process(hw)
        emulator.terminate()
        emulator.wait(10)
    for face in ("TC-6", "TO-5"):
        assert said.count(f"Place the robot on {face} and answer") == 2, said
    assert "-> 'ok'" in said
    secrets = [b"97.531", b"6.2468", struct.pack("<d", 97.531), struct.pack("<d", 6.2468)]
    for f in trial_files(tmp_path / "out" / "trials"):
        raw = f.read_bytes()  # every record, text and CDR (only the emulator knows the robot)
        assert not any(s in raw for s in secrets), f
