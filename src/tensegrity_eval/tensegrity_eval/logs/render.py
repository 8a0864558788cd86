"""Draw a trial from its MCAP log alone: ``tensegrity-eval render TRIAL.mcap --out trial.gif``.

Left: the robot in 3-D from the logged robot state (struts thick, tendons thin, the
touching face filled, the ground grid and the fall line of the slope); right: the six
actuator lengths over time from the logged actuator state, with a cursor at the frame's
time. The title says the trial, its outcome and the face. GIF through matplotlib's
Pillow writer (always available); MP4 through ffmpeg when it is installed.
"""
from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from tensegrity_msgs_py.interfaces import (ACTUATOR_STATE_TOPIC, NOT_COUNTED, ROBOT_STATE_TOPIC,
                                           TrialOutcome)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description

from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.mcaplog import iter_messages, read_trial_metadata


class RenderError(RuntimeError):
    """The log cannot be drawn; the text says why."""


@dataclass
class TrialFrames:
    """What the renderer needs from a trial log (times in seconds from the first state)."""

    times: np.ndarray  # (F,)
    nodes: np.ndarray  # (F, 12, 3) [m]
    faces: list[str]
    act_times: np.ndarray  # (A,)
    lengths: np.ndarray  # (A, 6) [m]
    title: str


def _topic_is(topic: str, name: str) -> bool:
    return topic == name or topic.endswith("/" + name)


def load_frames(path: str | Path) -> TrialFrames:
    try:
        record, _extra = read_trial_metadata(path)
        title = f"{record.trial_id}: gait {record.gait_id} {record.start_face} -> " \
                f"{record.final_face} ({record.outcome})"
    except (LogError, OSError, ValueError, struct.error) as e:  # a damaged file: LogError
        raise RenderError(f"{path}: not a readable trial log ({e})") from None
    try:
        return _frames(path, iter_messages(path), title)
    except LogError as e:  # damage past the trial record (mcaplog.reading)
        raise RenderError(str(e)) from None


def _frames(path: str | Path, messages, title: str) -> TrialFrames:
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from tensegrity_msgs_py.conversions import actuator_state_from_msg, robot_state_from_msg

    times, nodes, faces, at, lengths = [], [], [], [], []
    for topic, _type, data, _log, _pub in messages:
        if _topic_is(topic, ROBOT_STATE_TOPIC):
            rs = robot_state_from_msg(deserialize_message(data, DiagnosticArray))
            if rs.nodes is not None:
                times.append(rs.stamp_ns * 1e-9)
                nodes.append(np.array(rs.nodes, dtype=float))
                faces.append(rs.face)
        elif _topic_is(topic, ACTUATOR_STATE_TOPIC):
            st = actuator_state_from_msg(deserialize_message(data, JointState))
            at.append(st.stamp_ns * 1e-9)
            lengths.append(st.lengths)
    if not nodes:
        raise RenderError(f"{path}: the log has no robot state with node positions to draw")
    t0 = times[0]
    return TrialFrames(np.array(times) - t0, np.array(nodes), faces,
                       np.array(at) - t0 if at else np.zeros(0),
                       np.array(lengths) if lengths else np.zeros((0, 6)), title)


def render(frames: TrialFrames, out: str | Path, fps: int = 10, speed: float = 2.0) -> Path:
    """Write the animation; one frame per 1/fps s of video = speed/fps s of trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    out = Path(out)
    if out.suffix not in (".gif", ".mp4"):
        raise RenderError(f"--out {out}: give a .gif or .mp4 file")
    if out.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise RenderError("MP4 needs ffmpeg on PATH (not installed here): write a .gif instead")
    desc = robot_description()
    picks = np.arange(0.0, frames.times[-1] + 1e-9, speed / fps)
    idx = np.clip(np.searchsorted(frames.times, picks), 0, len(frames.times) - 1)
    allp = frames.nodes.reshape(-1, 3)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = float(max(hi[:2] - lo[:2]) / 2 + 0.05)
    mid = (lo + hi) / 2
    ztop = float(hi[2] + 0.02)
    fig = plt.figure(figsize=(9, 4.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for k, name in enumerate(ACTUATOR_NAMES):
        if len(frames.act_times):
            ax2.plot(frames.act_times, frames.lengths[:, k] * 1e3, label=name, lw=1)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("actuator length [mm]")
    ax2.legend(fontsize=7, ncol=3)
    ax2.grid(alpha=0.3)
    cursor = ax2.axvline(0.0, color="k", lw=0.8)
    face_index = {f.name: f for f in desc.faces}

    def draw(i):
        k = idx[i]
        p = frames.nodes[k]
        ax.cla()
        g = np.linspace(-span, span, 5)
        for v in g:
            ax.plot([mid[0] + v] * 2, [mid[1] - span, mid[1] + span], [0, 0], color="0.85", lw=0.5)
            ax.plot([mid[0] - span, mid[0] + span], [mid[1] + v] * 2, [0, 0], color="0.85", lw=0.5)
        ax.quiver(mid[0] - span, mid[1] - span, 0, 0.1, 0, 0, color="0.5")  # downhill: +x
        for a, b in desc.tendons:
            ax.plot(*zip(p[a], p[b], strict=True), color="tab:blue", lw=0.6)
        for a, b in desc.struts:
            ax.plot(*zip(p[a], p[b], strict=True), color="k", lw=2.5)
        f = face_index.get(frames.faces[k])
        if f is not None:
            ax.add_collection3d(Poly3DCollection([p[list(f.nodes)]], alpha=0.35,
                                                 color="tab:orange"))
        ax.set_xlim(mid[0] - span, mid[0] + span)
        ax.set_ylim(mid[1] - span, mid[1] + span)
        ax.set_zlim(0, ztop)
        ax.set_box_aspect((2 * span, 2 * span, ztop))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"t = {frames.times[k]:.1f} s, face {frames.faces[k]}", fontsize=9)
        cursor.set_xdata([frames.times[k]] * 2)
        return []

    fig.suptitle(frames.title, fontsize=9)
    fig.subplots_adjust(left=0.0, right=0.97, wspace=0.25)
    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    writer = PillowWriter(fps=fps) if out.suffix == ".gif" else FFMpegWriter(fps=fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(out), writer=writer)
    plt.close(fig)
    return out


def outcome_kind(outcome: str, start: str, final: str) -> str:
    """success | stayed (back on the start face) | other face | timeout | ..."""
    if outcome == TrialOutcome.FAILURE:
        return "stayed" if final == start else "other face"
    return outcome


def render_examples(outcomes, out_dir: str | Path, fps: int = 5, speed: float = 3.0) -> dict[str, Path]:
    """One GIF per outcome kind (the first trial of each kind, in trial order) ->
    {kind: path}. Trials without a log file are skipped."""
    out: dict[str, Path] = {}
    for o in sorted(outcomes, key=lambda o: o.record.trial_id):
        r = o.record
        kind = outcome_kind(r.outcome, r.start_face, r.final_face)
        if kind in out or o.path is None or kind in NOT_COUNTED:
            continue
        name = f"example_{kind.replace(' ', '_')}.gif"
        try:
            out[kind] = render(load_frames(o.path), Path(out_dir) / name, fps=fps, speed=speed)
        except RenderError:
            continue
    return out
