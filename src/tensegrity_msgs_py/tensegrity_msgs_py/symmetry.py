"""Symmetry group of the six-strut tensegrity and the permutations it induces.

The group is *derived*, not typed in: every orthogonal map of R^3 that takes the node
set onto itself, struts onto struts and tendons onto tendons. It is found by mapping
three linearly independent nodes onto every ordered node triple with the same pairwise
distances and keeping the maps that are orthogonal and preserve the structure. The
result is the pyritohedral group T_h: 24 elements, 12 of them rotations.

Because the rotations alone act on the eight closed triangles in two orbits of four,
mapping a gait from TC-6 onto every other TC needs the improper elements too. An
improper element is still a physical symmetry: composing it with a reflection of the
world in a vertical plane (which keeps gravity and a flat ground) turns any motion of
the robot into a motion of the same robot with relabelled struts.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from .robot import RobotDescription, RobotDescriptionError, robot_description


class SymmetryError(ValueError):
    """Raised when no symmetry maps one face onto another."""


@dataclass(frozen=True)
class SymmetryElement:
    """One element g of the symmetry group.

    Attributes:
        matrix: 3x3 orthogonal matrix (acts on reference coordinates).
        node_perm: ``node_perm[i]`` is the node that node ``i`` is mapped to.
        strut_perm: ``strut_perm[i]`` is the strut (actuator) that strut ``i`` maps to.
        face_perm: ``face_perm[i]`` is the face index that face ``i`` maps to.
        proper: ``True`` for a rotation (det = +1).
    """

    matrix: np.ndarray
    node_perm: tuple[int, ...]
    strut_perm: tuple[int, ...]
    face_perm: tuple[int, ...]

    @property
    def proper(self) -> bool:
        return bool(np.linalg.det(self.matrix) > 0)

    def map_face(self, name: str) -> str:
        desc = robot_description()
        return desc.faces[self.face_perm[desc.face(name).index]].name

    def map_actuation(self, delta: Sequence[float]) -> tuple[float, ...]:
        """Carry a per-actuator vector (e.g. actuation lengths of A1..A6) along g."""
        if len(delta) != len(self.strut_perm):
            raise SymmetryError(f"expected {len(self.strut_perm)} actuator values, got {len(delta)}")
        out = [0.0] * len(delta)
        for i, j in enumerate(self.strut_perm):
            out[j] = float(delta[i])
        return tuple(out)


#: The face each kind's gaits are defined from (the gait library's start faces); any
#: other face of the kind is one of these mapped by a symmetry element.
CANONICAL_FACES = {"TC": "TC-6", "TO": "TO-5"}
#: The face a reset places the robot on unless told otherwise (sim and hw nodes, the
#: emulator, the CLI, navigation): the canonical TC face, where the TC gaits start.
DEFAULT_START_FACE = CANONICAL_FACES["TC"]


def canonical_face(face: str) -> str:
    """The canonical face of ``face``'s kind (TC-6 or TO-5)."""
    return CANONICAL_FACES[robot_description().face(face).kind]


def _edge_set(pairs) -> frozenset[frozenset[int]]:
    return frozenset(frozenset(p) for p in pairs)


def _induced(desc: RobotDescription, m: np.ndarray) -> SymmetryElement | None:
    mapped = desc.nodes @ m.T
    perm = []
    for p in mapped:
        d = np.linalg.norm(desc.nodes - p, axis=1)
        j = int(np.argmin(d))
        if d[j] > 1e-9:
            return None
        perm.append(j)
    if len(set(perm)) != len(perm):
        return None
    struts = _edge_set(desc.struts)
    tendons = _edge_set(desc.tendons)
    if _edge_set((perm[a], perm[b]) for a, b in desc.struts) != struts:
        return None
    if _edge_set((perm[a], perm[b]) for a, b in desc.tendons) != tendons:
        return None
    strut_index = {frozenset(s): k for k, s in enumerate(desc.struts)}
    strut_perm = tuple(strut_index[frozenset((perm[a], perm[b]))] for a, b in desc.struts)
    face_index = {frozenset(f.nodes): f.index for f in desc.faces}
    face_perm = tuple(face_index[frozenset(perm[i] for i in f.nodes)] for f in desc.faces)
    return SymmetryElement(matrix=m, node_perm=tuple(perm), strut_perm=strut_perm,
                           face_perm=face_perm)


@lru_cache(maxsize=1)
def symmetry_group() -> tuple[SymmetryElement, ...]:
    """All structure-preserving orthogonal maps, identity first, rotations before reflections."""
    desc = robot_description()
    x = desc.nodes
    basis = next(t for t in itertools.combinations(range(len(x)), 3)
                 if abs(np.linalg.det(x[list(t)])) > 1e-9)
    p = x[list(basis)].T
    p_inv = np.linalg.inv(p)
    dist = {(i, j): np.linalg.norm(x[i] - x[j]) for i in range(len(x)) for j in range(len(x))}
    b0, b1, b2 = basis
    found: dict[tuple, SymmetryElement] = {}
    for q in itertools.permutations(range(len(x)), 3):
        if not (abs(dist[q[0], q[1]] - dist[b0, b1]) < 1e-9
                and abs(dist[q[0], q[2]] - dist[b0, b2]) < 1e-9
                and abs(dist[q[1], q[2]] - dist[b1, b2]) < 1e-9):
            continue
        m = x[list(q)].T @ p_inv
        if not np.allclose(m @ m.T, np.eye(3), atol=1e-9):
            continue
        m = np.round(m, 12) + 0.0
        el = _induced(desc, m)
        if el is not None:
            found.setdefault(el.node_perm, el)
    elements = sorted(found.values(),
                      key=lambda e: (e.node_perm != tuple(range(len(x))), not e.proper, e.node_perm))
    return tuple(elements)


def elements_mapping(src: str, dst: str) -> tuple[SymmetryElement, ...]:
    """All group elements that take face ``src`` onto face ``dst`` (rotations first)."""
    desc = robot_description()
    i, j = desc.face(src).index, desc.face(dst).index
    els = tuple(g for g in symmetry_group() if g.face_perm[i] == j)
    if not els:
        raise SymmetryError(f"no symmetry maps {src} onto {dst}: a gait from a "
                            f"{desc.face(src).kind} only transfers to another {desc.face(src).kind}")
    return els


def element_mapping(src: str, dst: str) -> SymmetryElement:
    """The canonical element taking ``src`` onto ``dst``: a rotation where one exists."""
    return elements_mapping(src, dst)[0]


__all__ = ["SymmetryElement", "SymmetryError", "symmetry_group", "elements_mapping",
           "element_mapping", "RobotDescriptionError"]
