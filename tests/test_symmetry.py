"""The symmetry group is the pyritohedral group and carries gaits between faces."""
from __future__ import annotations

import numpy as np
import pytest

from tensegrity_msgs_py.robot import robot_description
from tensegrity_msgs_py.symmetry import (SymmetryError, element_mapping, elements_mapping,
                                         symmetry_group)

D = robot_description()
G = symmetry_group()


def test_group_has_24_elements_12_of_them_rotations():
    assert len(G) == 24
    assert sum(g.proper for g in G) == 12


def test_elements_are_orthogonal_and_map_nodes_to_nodes():
    for g in G:
        assert np.allclose(g.matrix @ g.matrix.T, np.eye(3))
        assert np.allclose(D.nodes @ g.matrix.T, D.nodes[list(g.node_perm)])


def test_group_is_closed_under_composition():
    perms = {g.node_perm for g in G}
    for a in G:
        for b in G:
            composed = tuple(a.node_perm[b.node_perm[i]] for i in range(12))
            assert composed in perms


def test_identity_comes_first():
    assert G[0].node_perm == tuple(range(12))


@pytest.mark.parametrize("kind,count", [("TC", 8), ("TO", 12)])
def test_group_acts_transitively_on_faces_of_each_kind(kind, count):
    start = D.face_names(kind)[0]
    orbit = {g.map_face(start) for g in G}
    assert orbit == set(D.face_names(kind)) and len(orbit) == count


def test_rotations_alone_split_the_closed_triangles_into_two_orbits():
    rotations = [g for g in G if g.proper]
    orbit = {g.map_face("TC-6") for g in rotations}
    assert len(orbit) == 4


def test_group_preserves_face_adjacency():
    for g in G:
        for f in D.faces:
            img = D.faces[g.face_perm[f.index]].name
            assert set(D.neighbours(img)) == {g.map_face(n) for n in D.neighbours(f.name)}


def test_a_gait_from_tc6_maps_onto_every_tc_with_its_expected_final_face():
    for target in D.face_names("TC"):
        g = element_mapping("TC-6", target)
        assert g.map_face("TC-6") == target
        for to in D.neighbours("TC-6"):
            assert g.map_face(to) in D.neighbours(target)


def test_a_gait_from_to5_maps_onto_every_to():
    for target in D.face_names("TO"):
        assert element_mapping("TO-5", target).map_face("TO-5") == target


def test_mapped_actuation_moves_each_value_to_the_image_strut():
    g = element_mapping("TC-6", "TC-1")
    delta = (0.01, -0.02, 0.03, 0.0, 0.04, -0.05)
    mapped = g.map_actuation(delta)
    for i, j in enumerate(g.strut_perm):
        assert mapped[j] == delta[i]
    assert sorted(mapped) == sorted(delta)


def test_each_face_has_a_stabiliser_of_order_24_over_orbit_size():
    assert len(elements_mapping("TC-6", "TC-6")) == 3
    assert len(elements_mapping("TO-5", "TO-5")) == 2


def test_a_tc_gait_cannot_be_mapped_onto_a_to():
    with pytest.raises(SymmetryError, match="only transfers"):
        element_mapping("TC-6", "TO-5")
