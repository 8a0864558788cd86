"""Rendering a trial from its MCAP log alone."""
from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory):
    """A real trial log: the in-process twin rolls TC-6 -> TO-11 and our logger writes its
    robot and actuator state, serialised as the nodes publish them."""
    from rclpy.serialization import serialize_message

    from tensegrity_eval.logs.mcaplog import TrialLog
    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py.conversions import actuator_state_to_msg, robot_state_to_msg
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    path = tmp_path_factory.mktemp("render") / "g01-s000.mcap"
    with TensegrityPhysics(SimConfig()) as ph, TrialLog(path) as log:
        ph.reset("TC-6")
        ph.settle(10.0)
        ph.set_targets({"A1": 0.256, "A4": 0.156, "A6": 0.156})
        for _ in range(60):  # 6 s at 10 Hz
            ph.run(0.1)
            ns = int(round(ph.time * 1e9))
            st = I.ActuatorState(tuple(ph.actuator_lengths()), tuple(ph.actuator_rates()),
                                 tuple(ph.actuator_forces()), ns)
            log.write("/w0/actuator_state", "sensor_msgs/msg/JointState", I.STATE_QOS,
                      serialize_message(actuator_state_to_msg(st)), ns)
            log.write("/w0/robot_state", "diagnostic_msgs/msg/DiagnosticArray", I.ROBOT_STATE_QOS,
                      serialize_message(robot_state_to_msg(ph.observe().robot_state())), ns)
        face = ph.observe().face
        log.commit(I.TrialRecord("render", "g01-s000", 1, "TC-6", "TO-11", face, {}, 0,
                                 "success" if face == "TO-11" else "failure"))
    return path


def test_a_trial_renders_to_an_animated_gif(trial_log, tmp_path):
    from PIL import Image

    from tensegrity_eval.logs.render import load_frames, render

    frames = load_frames(trial_log)
    assert frames.nodes.shape[1:] == (12, 3) and len(frames.times) == 60
    assert frames.faces[0] == "TC-6" and frames.faces[-1] == "TO-11"  # it rolled
    out = render(frames, tmp_path / "trial.gif", fps=5, speed=2.0)
    with Image.open(out) as im:
        assert im.n_frames >= 10  # 6 s at 2.5 trial-s per video-s


def test_render_refuses_what_it_cannot_draw(trial_log, tmp_path):
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "render", str(trial_log),
                        "--out", str(tmp_path / "x.avi")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and ".gif or .mp4" in r.stderr
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    r = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "render", str(bad),
                        "--out", str(tmp_path / "x.gif")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "not a readable trial log" in r.stderr
