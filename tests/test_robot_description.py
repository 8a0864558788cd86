"""The robot description is derived from the reference geometry and matches the paper."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from tensegrity_msgs_py.robot import (ACTUATOR_NAMES, RobotDescriptionError, actuator_index,
                                      robot_description)

D = robot_description()


def test_twelve_nodes_are_the_cyclic_permutations_of_100_50_0_mm():
    expected = set()
    for a, b in itertools.product((100, -100), (50, -50)):
        v = (a, b, 0)
        expected |= {v, (v[2], v[0], v[1]), (v[1], v[2], v[0])}
    got = {tuple(int(round(c)) for c in p * 1000) for p in D.nodes}
    assert got == expected and len(D.nodes) == 12


def test_six_struts_are_200_mm_and_form_three_parallel_pairs_100_mm_apart():
    assert len(D.struts) == 6
    dirs = []
    for a, b in D.struts:
        assert np.linalg.norm(D.nodes[a] - D.nodes[b]) == pytest.approx(0.200)
        dirs.append((D.nodes[b] - D.nodes[a]) / 0.2)
    for k in range(3):
        d1, d2 = dirs[2 * k], dirs[2 * k + 1]
        assert abs(np.dot(d1, d2)) == pytest.approx(1.0)
        mid1 = D.nodes[list(D.struts[2 * k])].mean(axis=0)
        mid2 = D.nodes[list(D.struts[2 * k + 1])].mean(axis=0)
        assert np.linalg.norm(mid1 - mid2) == pytest.approx(0.100)


def test_24_tendons_of_122_47_mm_and_four_per_node():
    assert len(D.tendons) == 24
    for a, b in D.tendons:
        assert np.linalg.norm(D.nodes[a] - D.nodes[b]) * 1000 == pytest.approx(122.47, abs=0.005)
    degree = np.bincount(np.array(D.tendons).ravel(), minlength=12)
    assert degree.tolist() == [4] * 12


def test_each_node_belongs_to_exactly_one_strut():
    assert sorted(i for s in D.struts for i in s) == list(range(12))


def test_eight_closed_and_twelve_open_triangles():
    kinds = [f.kind for f in D.faces]
    assert kinds.count("TC") == 8 and kinds.count("TO") == 12
    assert D.face_names("TC") == tuple(f"TC-{i}" for i in range(1, 9))
    assert D.face_names("TO") == tuple(f"TO-{i}" for i in range(1, 13))


def test_closed_triangles_have_three_tendon_edges():
    tendons = {frozenset(t) for t in D.tendons}
    for f in D.faces:
        n_tendon = sum(frozenset(e) in tendons for e in f.edges)
        assert n_tendon == (3 if f.kind == "TC" else 2), f.name


def test_open_triangles_have_one_100_mm_virtual_edge_between_same_side_strut_ends():
    struts = {frozenset(s) for s in D.struts}
    for f in D.faces:
        if f.kind != "TO":
            continue
        a, b = f.virtual_edge
        assert np.linalg.norm(D.nodes[a] - D.nodes[b]) == pytest.approx(0.100)
        sa, sb = D.strut_of_node(a), D.strut_of_node(b)
        assert sa != sb and sa // 2 == sb // 2  # the two struts of one parallel pair
        assert frozenset((a, b)) not in struts


def test_each_tc_borders_three_tos():
    for name in D.face_names("TC"):
        assert sorted(n[:2] for n in D.neighbours(name)) == ["TO"] * 3


def test_each_to_borders_two_tcs_and_across_its_virtual_edge_one_to():
    for name in D.face_names("TO"):
        nb = D.neighbours(name)
        assert sorted(n[:2] for n in nb) == ["TC", "TC", "TO"]
        other = next(n for n in nb if n.startswith("TO"))
        assert set(D.shared_edge(name, other)) == set(D.face(name).virtual_edge)


def test_faces_tile_a_closed_surface_every_edge_shared_by_two_faces():
    edges = {}
    for f in D.faces:
        for e in f.edges:
            edges.setdefault(frozenset(e), []).append(f.name)
    assert len(edges) == 30  # 24 tendons + 6 virtual edges
    assert all(len(v) == 2 for v in edges.values())


def test_outward_normals_are_unit_and_point_away_from_the_centre():
    for f in D.faces:
        n = np.array(f.normal)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert np.dot(n, D.nodes[list(f.nodes)].mean(axis=0)) > 0


def test_closed_triangle_numbering_follows_normal_sign_pattern():
    signs = [tuple(int(np.sign(c)) for c in D.face(f"TC-{i}").normal) for i in range(1, 9)]
    assert signs == [(1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1),
                     (-1, 1, 1), (-1, 1, -1), (-1, -1, 1), (-1, -1, -1)]


def test_canonical_start_faces():
    assert D.face("TC-6").nodes == (1, 6, 11)
    assert D.face("TO-5").nodes == (0, 4, 6)


def test_unknown_names_raise_with_the_valid_choices():
    with pytest.raises(RobotDescriptionError, match="TC-1..TC-8"):
        D.face("TC-9")
    with pytest.raises(RobotDescriptionError, match="A1, A2"):
        actuator_index("A7")
    assert actuator_index("A6") == 5 and ACTUATOR_NAMES[0] == "A1"
