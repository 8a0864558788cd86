"""The robot's frames (odom, base_link, strut_A1..A6) from its node positions: every
strut frame puts the strut's two nodes at x = +-length/2, base_link is the reference frame
at the reference state, and every message of the robot names the one fixed frame."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tensegrity_msgs_py import conversions as C
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.frames import (BODY_FRAME, FIXED_FRAME, STRUT_FRAMES, FrameError,
                                       frame_tree, matrix_quaternion, quaternion_matrix,
                                       robot_transforms)
from tensegrity_msgs_py.robot import robot_description

D = robot_description()


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _world(transforms):
    """child -> 4x4 pose in the fixed frame, composed along the tree."""
    by_child = {t.child: t for t in transforms}
    out = {FIXED_FRAME: np.eye(4)}

    def pose(name):
        if name not in out:
            t = by_child[name]
            out[name] = pose(t.parent) @ t.matrix()
        return out[name]

    for name in by_child:
        pose(name)
    return out


def _deformed_nodes(seed=3):
    """A moved, turned and deformed robot (struts of several lengths)."""
    rng = np.random.default_rng(seed)
    r = _rotation([0.3, -1.0, 0.5], 1.1)
    return (D.nodes + rng.normal(0, 0.01, D.nodes.shape)) @ r.T + [0.4, -0.2, 0.09]


def test_the_tree_is_odom_base_link_and_one_frame_per_strut():
    ts = robot_transforms(D.nodes)
    assert [(t.parent, t.child) for t in ts] == [(FIXED_FRAME, BODY_FRAME)] + [
        (BODY_FRAME, s) for s in STRUT_FRAMES]
    assert frame_tree() == {t.child: t.parent for t in ts}
    assert STRUT_FRAMES == ("strut_A1", "strut_A2", "strut_A3", "strut_A4", "strut_A5",
                            "strut_A6")


def test_at_the_reference_state_base_link_is_the_reference_frame_at_the_centroid():
    (base, *_) = robot_transforms(D.nodes + [1.0, 2.0, 0.1])
    assert base.translation == pytest.approx((1.0, 2.0, 0.1), abs=1e-12)
    assert base.rotation == pytest.approx((0.0, 0.0, 0.0, 1.0), abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_each_strut_frame_puts_its_two_nodes_at_plus_and_minus_half_its_length(seed):
    nodes = _deformed_nodes(seed)
    world = _world(robot_transforms(nodes))
    for i, name in enumerate(STRUT_FRAMES):
        pos, neg = D.struts[i]
        half = np.linalg.norm(nodes[pos] - nodes[neg]) / 2
        m = world[name]
        assert np.allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-12)
        assert m[:3, :3] @ [half, 0, 0] + m[:3, 3] == pytest.approx(nodes[pos], abs=1e-12)
        assert m[:3, :3] @ [-half, 0, 0] + m[:3, 3] == pytest.approx(nodes[neg], abs=1e-12)


def test_a_rigid_motion_of_the_robot_moves_base_link_with_it():
    r = _rotation([1, 2, 3], 0.7)
    (base, *_) = robot_transforms(D.nodes @ r.T + [0.1, 0.2, 0.3])
    assert quaternion_matrix(base.rotation) == pytest.approx(r, abs=1e-12)
    assert matrix_quaternion(r) == pytest.approx(base.rotation, abs=1e-12)


def test_nodes_that_are_not_twelve_finite_positions_give_no_frames():
    with pytest.raises(FrameError, match="12 finite node positions"):
        robot_transforms(D.nodes[:11])
    bad = D.nodes.copy()
    bad[0, 0] = math.nan
    with pytest.raises(FrameError):
        robot_transforms(bad)


def test_every_frame_id_on_every_state_message_is_in_the_tf_tree():
    tree = {FIXED_FRAME, *frame_tree()}
    state = I.RobotState(face="TC-6", settled=True, centroid=(0.0, 0.0, 0.1), travel=0.0,
                         nodes=tuple(map(tuple, D.nodes)), source="sim", stamp_ns=5)
    frames = {C.robot_state_to_msg(state).header.frame_id}
    frames |= {m.header.frame_id for m in C.robot_state_typed(state).values()
               if hasattr(m, "header")}
    frames |= {m.header.frame_id for m in C.markers_msg(D.nodes, "TC-6", 5).markers}
    frames |= {C.diagnostic_array(5, []).header.frame_id}
    tf = C.transforms_msgs(robot_transforms(D.nodes), 5)
    frames |= {m.header.frame_id for m in tf} | {m.child_frame_id for m in tf}
    assert frames <= tree and FIXED_FRAME in frames
    assert I.FRAME_ID == I.GROUND_FRAME_ID == "odom"


def test_transform_messages_carry_the_transforms_and_the_stamp():
    ts = robot_transforms(_deformed_nodes())
    msgs = C.transforms_msgs(ts, 1_500_000_000)
    for t, m in zip(ts, msgs, strict=True):
        assert (m.header.frame_id, m.child_frame_id) == (t.parent, t.child)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 500_000_000)
        tr, q = m.transform.translation, m.transform.rotation
        assert (tr.x, tr.y, tr.z) == t.translation and (q.x, q.y, q.z, q.w) == t.rotation
