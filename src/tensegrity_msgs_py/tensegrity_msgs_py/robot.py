"""Robot description of the six-strut tensegrity, derived from its reference geometry.

Nothing here is a typed-in table: the nodes are the cyclic permutations of
``(+-100, +-50, 0) mm``; struts, tendons, virtual edges and surface triangles are
found from distances and from the convex hull of the nodes.

Numbering (documented, with the generated table, in ``docs/robot.md``):

* Struts ``A1..A6``: A1/A2 lie along x at y = +50/-50 mm, A3/A4 along y at
  z = +50/-50 mm, A5/A6 along z at x = +50/-50 mm. Node ``N(2i-1)`` is the positive
  end of strut ``Ai`` and ``N(2i)`` the negative end.
* Closed triangles ``TC-1..TC-8`` (three tendon edges): ordered by the sign pattern of
  their outward normal (sx, sy, sz), lexicographically with ``+`` before ``-``:
  TC-1 = (+,+,+), TC-2 = (+,+,-), ..., TC-8 = (-,-,-).
* Open triangles ``TO-1..TO-12`` (two tendons plus one virtual edge): ordered by their
  virtual edge -- (A1,A2) positive ends, (A1,A2) negative ends, (A3,A4) +, (A3,A4) -,
  (A5,A6) +, (A5,A6) - -- then by the index of the third node.

Units: metres.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial import ConvexHull

#: Strut length at the reference state [m] (paper: actuated struts are 200 mm at rest).
REFERENCE_STRUT_LENGTH = 0.200
#: Distance between the two parallel struts of a pair at the reference state [m].
REFERENCE_PAIR_SEPARATION = 0.100

N_NODES = 12
N_STRUTS = 6
N_TENDONS = 24
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"A{i}" for i in range(1, N_STRUTS + 1))
NODE_NAMES: tuple[str, ...] = tuple(f"N{i}" for i in range(1, N_NODES + 1))

_TOL = 1e-9


class RobotDescriptionError(ValueError):
    """Raised for an unknown node, strut or face name."""


@dataclass(frozen=True)
class Face:
    """A surface triangle of the pseudo-icosahedron.

    Attributes:
        name: ``"TC-k"`` or ``"TO-k"``.
        kind: ``"TC"`` (closed, three tendon edges) or ``"TO"`` (open, two tendons
            plus one virtual edge).
        index: position in :attr:`RobotDescription.faces` (0-based).
        nodes: the three node indices (0-based), ascending.
        normal: outward unit normal at the reference state.
        virtual_edge: for a TO, the node pair of its virtual edge; ``None`` for a TC.
    """

    name: str
    kind: str
    index: int
    nodes: tuple[int, int, int]
    normal: tuple[float, float, float]
    virtual_edge: tuple[int, int] | None

    @property
    def edges(self) -> tuple[tuple[int, int], ...]:
        a, b, c = self.nodes
        return ((a, b), (a, c), (b, c))


@dataclass(frozen=True)
class RobotDescription:
    """Topology and reference geometry of the six-strut tensegrity.

    Attributes:
        nodes: (12, 3) node positions at the reference state [m], centred on the origin.
        struts: node pairs of struts A1..A6 (positive end first).
        tendons: 24 node pairs (ascending), ordered lexicographically.
        virtual_edges: 6 node pairs joining same-side ends of a parallel strut pair.
        faces: TC-1..TC-8 followed by TO-1..TO-12.
        adjacency: for each face index, the indices of the faces sharing an edge with it.
    """

    nodes: np.ndarray
    struts: tuple[tuple[int, int], ...]
    tendons: tuple[tuple[int, int], ...]
    virtual_edges: tuple[tuple[int, int], ...]
    faces: tuple[Face, ...]
    adjacency: tuple[tuple[int, ...], ...]

    # ---- look-ups -----------------------------------------------------------------
    def face(self, name: str) -> Face:
        """The face called ``name`` (``"TC-6"``, ``"TO-5"``, ...)."""
        for f in self.faces:
            if f.name == name:
                return f
        raise RobotDescriptionError(
            f"unknown face {name!r}: valid faces are TC-1..TC-8 and TO-1..TO-12")

    def face_names(self, kind: str | None = None) -> tuple[str, ...]:
        return tuple(f.name for f in self.faces if kind is None or f.kind == kind)

    def neighbours(self, name: str) -> tuple[str, ...]:
        """Names of the faces that share an edge with face ``name``."""
        return tuple(self.faces[j].name for j in self.adjacency[self.face(name).index])

    def shared_edge(self, a: str, b: str) -> tuple[int, int]:
        """The node pair shared by adjacent faces ``a`` and ``b``."""
        common = sorted(set(self.face(a).nodes) & set(self.face(b).nodes))
        if len(common) != 2:
            raise RobotDescriptionError(f"faces {a} and {b} are not adjacent")
        return (common[0], common[1])

    def strut_of_node(self, node: int) -> int:
        return node // 2

    @property
    def tendon_reference_length(self) -> float:
        """Length of every tendon at the reference state [m] (sqrt(6)/4 x strut)."""
        a, b = self.tendons[0]
        return float(np.linalg.norm(self.nodes[a] - self.nodes[b]))


def _reference_nodes() -> np.ndarray:
    """Nodes as cyclic permutations of (+-a, +-b, 0), a = L/2, b = d/2, in strut order."""
    a = REFERENCE_STRUT_LENGTH / 2.0
    b = REFERENCE_PAIR_SEPARATION / 2.0
    nodes = []
    for shift in range(3):  # strut axis x, y, z in turn
        for side in (+1.0, -1.0):  # pair member: +b then -b offset
            for end in (+1.0, -1.0):  # positive end first
                v = np.array([end * a, side * b, 0.0])
                nodes.append(np.roll(v, shift))
    return np.array(nodes)


def _pairs_at(nodes: np.ndarray, distance: float) -> list[tuple[int, int]]:
    out = []
    for i, j in itertools.combinations(range(len(nodes)), 2):
        if abs(np.linalg.norm(nodes[i] - nodes[j]) - distance) < 1e-9:
            out.append((i, j))
    return out


def _triangle(simplex: np.ndarray) -> tuple[int, int, int]:
    """The three node indices of a hull simplex, ascending."""
    a, b, c = sorted(int(i) for i in simplex)
    return (a, b, c)


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as a tuple of Python floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


def _outward_normal(nodes: np.ndarray, tri: tuple[int, int, int]) -> np.ndarray:
    p = nodes[list(tri)]
    n = np.cross(p[1] - p[0], p[2] - p[0])
    n /= np.linalg.norm(n)
    if np.dot(n, p.mean(axis=0)) < 0:
        n = -n
    return n


@lru_cache(maxsize=1)
def robot_description() -> RobotDescription:
    """Build (once) the robot description from the reference geometry."""
    nodes = _reference_nodes()
    struts = tuple(_pairs_at(nodes, REFERENCE_STRUT_LENGTH))
    # Tendons are the shortest node-to-node distances that are not virtual edges.
    dists = sorted({round(float(np.linalg.norm(nodes[i] - nodes[j])), 12)
                    for i, j in itertools.combinations(range(N_NODES), 2)})
    virtual = tuple(_pairs_at(nodes, REFERENCE_PAIR_SEPARATION))
    tendon_length = next(d for d in dists if d > REFERENCE_PAIR_SEPARATION + 1e-9)
    tendons = tuple(_pairs_at(nodes, tendon_length))
    tendon_set, virtual_set = set(tendons), set(virtual)

    hull = ConvexHull(nodes)
    tris = [_triangle(s) for s in hull.simplices]
    tcs, tos = [], []
    for tri in tris:
        edges = [(tri[0], tri[1]), (tri[0], tri[2]), (tri[1], tri[2])]
        n_t = sum(e in tendon_set for e in edges)
        n_v = sum(e in virtual_set for e in edges)
        normal = _outward_normal(nodes, tri)
        if n_t == 3:
            tcs.append((tri, normal, None))
        elif n_t == 2 and n_v == 1:
            tos.append((tri, normal, next(e for e in edges if e in virtual_set)))
        else:  # pragma: no cover - would mean the geometry is not the expected one
            raise RobotDescriptionError(f"hull triangle {tri} is neither TC nor TO")

    def tc_key(item):
        return tuple(0 if c > 0 else 1 for c in item[1])

    def to_key(item):
        tri, _, ve = item
        third = next(i for i in tri if i not in ve)
        # a virtual edge joins the positive (even index) or negative (odd) ends of the
        # strut pair (A1,A2), (A3,A4) or (A5,A6)
        pair = ve[0] // 4
        end = ve[0] % 2
        return (pair, end, third)

    faces: list[Face] = []
    for k, (tri, normal, _) in enumerate(sorted(tcs, key=tc_key), start=1):
        faces.append(Face(f"TC-{k}", "TC", len(faces), tri, _vec3(normal), None))
    for k, (tri, normal, ve) in enumerate(sorted(tos, key=to_key), start=1):
        faces.append(Face(f"TO-{k}", "TO", len(faces), tri, _vec3(normal), ve))

    adjacency = tuple(
        tuple(g.index for g in faces if g is not f and len(set(f.nodes) & set(g.nodes)) == 2)
        for f in faces)
    return RobotDescription(nodes=nodes, struts=struts, tendons=tendons,
                            virtual_edges=virtual, faces=tuple(faces), adjacency=adjacency)


def face_index(name: str) -> int:
    """Index of face ``name`` in :attr:`RobotDescription.faces`."""
    return robot_description().face(name).index


def actuator_index(name: str) -> int:
    """0-based index of actuator ``name`` (``"A1"``..``"A6"``)."""
    try:
        return ACTUATOR_NAMES.index(name)
    except ValueError:
        raise RobotDescriptionError(
            f"unknown actuator {name!r}: valid actuators are {', '.join(ACTUATOR_NAMES)}"
        ) from None
