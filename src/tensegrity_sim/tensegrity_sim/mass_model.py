"""Where a strut's mass is: the twin's two mass models (``SimConfig.mass_model``).

* ``lumped`` (the paper's "equivalent node mass", the default): each strut is two node
  spheres of ``node_body_mass`` (34.5 g at design) on the prismatic actuator joint, the
  whole actuator's mass at its two ends.
* ``distributed``: each strut is two rigid halves on the same joint, as the prototype's
  servo linear actuator is built -- its **body** (motor, gearbox, lead screw, electronics
  in a tube) rigid with node *a*, its **rod** (the part that slides out) rigid with node
  *b* -- with the mass of each half where it is. The strut's centre of mass moves as it
  extends (the rod slides out, the body stays) and its rotational inertia is that of
  the cylinders, not of two point masses at the ends.

The layout (docs/simulation.md "Mass model"; every number below is a choice, the paper
states only the masses and the 156-256 mm stroke):

* per strut, at the design mass, 69 g as in the lumped model: the actuator's 56.0 g,
  two nodes of 4.0 g, half of each of the eight tendon ends' 1.0 g ropes (4 g), and the
  1.0 g by which the weighed assembly (65.0 g) exceeds 56 + 2 x 4 (glue, screws: half at
  each end). The node, its tendon halves and its half gram are a point mass at the node
  centre (6.5 g each end);
* the actuator: body :data:`BODY_MASS_FRACTION` (48 of 56 g), a uniform solid cylinder
  of length :data:`BODY_LENGTH` from node *a* along the strut, radius
  :data:`BODY_RADIUS`; rod the rest (8 g), a uniform solid cylinder of length
  :data:`ROD_LENGTH` ending at node *b*, radius :data:`ROD_RADIUS`;
* a sampled ``equivalent_node_mass`` scales every part by its ratio to the design value
  (34.5 g), and the lumped payload mode's 1/12 of the box goes to the node points, so
  the robot's total mass is the lumped model's for every sample.

Pure arithmetic, no engine: :func:`strut_halves` gives each half's mass, centre of mass
and inertia in the frame of its node (x along the strut, from *a* to *b*).
"""
from __future__ import annotations

from dataclasses import dataclass

from tensegrity_msgs_py import parameters as P

#: The mass models of SimConfig.mass_model.
MASS_MODELS = ("lumped", "distributed")
#: The actuator body's share of the actuator's mass (48 of 56 g; the rod is the rest).
BODY_MASS_FRACTION = 48.0 / 56.0
#: Length of the actuator body from node a [m]: the 156 mm closed length less the rod end.
BODY_LENGTH = 0.140
#: Radius of the body's cylinder [m] (a body about 18 mm across).
BODY_RADIUS = 0.009
#: Length of the rod to node b [m]: the 100 mm stroke and 10 mm kept in the body.
ROD_LENGTH = 0.110
#: Radius of the rod's cylinder [m] (a 6 mm rod).
ROD_RADIUS = 0.003


@dataclass(frozen=True)
class Half:
    """One rigid half of a strut in its node's frame (x along the strut, a -> b) [SI].

    Attributes:
        mass: [kg]; com: centre of mass on the strut axis [m] from the node (node *a*:
        >= 0, towards b; node *b*: <= 0, towards a); axial: moment of inertia about the
        strut axis through the COM [kg m^2]; transverse: about an axis normal to it
        through the COM [kg m^2]."""

    mass: float
    com: float
    axial: float
    transverse: float


def _parts(node_mass: float, node_radius: float, parts: list[tuple[float, float, float, float]]
           ) -> Half:
    """A node point of ``node_mass`` (a solid sphere of ``node_radius``) and uniform
    cylinders ``(mass, centre x, length, radius)`` rigidly joined: their :class:`Half`."""
    m = node_mass + sum(p[0] for p in parts)
    com = sum(pm * px for pm, px, _, _ in parts) / m
    sphere = 0.4 * node_mass * node_radius ** 2
    axial = sphere + sum(0.5 * pm * pr * pr for pm, _, _, pr in parts)
    transverse = sphere + node_mass * com ** 2 + sum(
        pm * (pl * pl / 12.0 + pr * pr / 4.0 + (px - com) ** 2) for pm, px, pl, pr in parts)
    return Half(m, com, axial, transverse)


def design_strut_mass() -> float:
    """One strut's share of the robot at design [kg]: two equivalent node masses (69 g)."""
    return 2.0 * P.UNCERTAIN["equivalent_node_mass"].value


def node_point_mass_design() -> float:
    """Design mass at each node centre in the distributed model [kg]: the node, half of
    its four tendons and half the assembly's unaccounted gram (6.5 g)."""
    actuator = P.PROTOTYPE["actuator_mass"].value
    return (design_strut_mass() - actuator) / 2.0


def strut_halves(equivalent_node_mass: float, node_radius: float,
                 extra_node_mass: float = 0.0) -> tuple[Half, Half]:
    """The two halves (node *a* with the actuator body, node *b* with its rod) of a
    distributed strut whose nodes would weigh ``equivalent_node_mass`` each in the lumped
    model, plus ``extra_node_mass`` at each node centre (the lumped payload) [SI]."""
    s = equivalent_node_mass / P.UNCERTAIN["equivalent_node_mass"].value
    actuator = s * P.PROTOTYPE["actuator_mass"].value
    body, rod = actuator * BODY_MASS_FRACTION, actuator * (1.0 - BODY_MASS_FRACTION)
    node = s * node_point_mass_design() + extra_node_mass
    a = _parts(node, node_radius, [(body, BODY_LENGTH / 2, BODY_LENGTH, BODY_RADIUS)])
    b = _parts(node, node_radius, [(rod, -ROD_LENGTH / 2, ROD_LENGTH, ROD_RADIUS)])
    return a, b


def strut_com(halves: tuple[Half, Half], length: float) -> float:
    """The strut's centre of mass from node *a* along the strut [m] at ``length``."""
    a, b = halves
    return (a.mass * a.com + b.mass * (length + b.com)) / (a.mass + b.mass)


def strut_inertia(halves: tuple[Half, Half], length: float, about: float | None = None) -> float:
    """Transverse moment of inertia of the rigid strut at ``length`` about an axis normal
    to it through the point ``about`` m from node *a* (default: its centre of mass)
    [kg m^2]."""
    a, b = halves
    x = strut_com(halves, length) if about is None else about
    return (a.transverse + a.mass * (a.com - x) ** 2
            + b.transverse + b.mass * (length + b.com - x) ** 2)


def lumped_inertia(node_body_mass: float, node_radius: float, length: float) -> float:
    """The lumped strut's transverse inertia about its centre [kg m^2]: two node spheres."""
    return 2.0 * (0.4 * node_body_mass * node_radius ** 2 + node_body_mass * (length / 2) ** 2)



def end_mass(halves: tuple[Half, Half], length: float) -> float:
    """Smallest effective mass a cable meets at either node of the rigid strut at
    ``length`` [kg]: 1 / (1/M + d^2 / I) for a force normal to the strut d from its
    centre of mass, and the rod's half alone along the joint (what the explicit cable
    step must be stable against; the lumped strut's is its node mass)."""
    a, b = halves
    total, com, inertia = a.mass + b.mass, strut_com(halves, length), strut_inertia(halves, length)
    ends = [1.0 / (1.0 / total + d * d / inertia) for d in (com, length - com)]
    return min(*ends, a.mass, b.mass)
