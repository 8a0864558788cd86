"""Nominal parameters of the physical prototype, with units and physical validity ranges.

Values are SI (kg, m, s, N, rad). Each parameter is a :class:`~.settings.Setting`: it also
carries the unit it is shown in at user-facing edges (mm, g, degrees) and the paper
passage it comes from.

Two groups:

* :data:`PROTOTYPE` -- what the paper states about the prototype (section
  "Physical prototype"); these are facts about the hardware.
* :data:`UNCERTAIN` -- the five uncertain parameters of the robustness study, with
  their design values *derived* from the prototype values (see each description).
"""
from __future__ import annotations

import math

from .robot import N_NODES, N_TENDONS, REFERENCE_STRUT_LENGTH, robot_description
from .settings import Setting, SettingError, Settings


#: A value outside its parameter's range (the settings' one validation engine).
ParameterError = SettingError
#: A physical parameter is a :class:`~tensegrity_msgs_py.settings.Setting` whose default
#: is its design / nominal value (``.value``), with the paper passage in ``source``.
Parameter = Setting


_MM, _G, _DEG = 1e3, 1e3, 180.0 / math.pi


def _p(name, value, unit, low, high, dunit, dfac, description, source, **kw) -> Setting:
    return Setting(name, value, description, unit, low, high, display_unit=dunit,
                   display_factor=dfac, source=source, **kw)


#: Actuator mechanical limits (paper: "able to change within 156-256 mm at 14 mm/s").
ACTUATOR_MIN_LENGTH = 0.156
ACTUATOR_MAX_LENGTH = 0.256
ACTUATOR_REST_LENGTH = REFERENCE_STRUT_LENGTH  #: 200 mm: the struts of the reference state
ACTUATOR_MAX_SPEED = 0.014
#: Standard gravity [m/s^2] (the IMU's unit g; the twin's gravity is a setting of its own).
STANDARD_GRAVITY = 9.80665

_PROTO = [
    _p("actuator_rest_length", ACTUATOR_REST_LENGTH, "m", ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH,
       "mm", _MM, "length of an actuated strut at the initial (reference) state",
       "paper, sec. Structural configuration / Physical prototype"),
    _p("actuator_min_length", ACTUATOR_MIN_LENGTH, "m", ACTUATOR_MIN_LENGTH, ACTUATOR_MIN_LENGTH,
       "mm", _MM, "shortest length of an actuated strut", "paper (156 mm)"),
    _p("actuator_max_length", ACTUATOR_MAX_LENGTH, "m", ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_LENGTH,
       "mm", _MM, "longest length of an actuated strut", "paper (256 mm)"),
    _p("actuator_speed", ACTUATOR_MAX_SPEED, "m/s", 0.0, ACTUATOR_MAX_SPEED, "mm/s", _MM,
       "slew rate of the servo linear actuator (also the maximum)", "paper (14 mm/s)",
       low_open=True),
    _p("actuator_mass", 0.056, "kg", 0.0, 1.0, "g", _G, "mass of one servo linear actuator",
       "paper (56.0 g)", low_open=True),
    _p("node_mass", 0.004, "kg", 0.0, 0.1, "g", _G, "mass of one 3D-printed node",
       "paper (4.0 g)", low_open=True),
    _p("strut_assembly_mass", 0.065, "kg", 0.0, 1.0, "g", _G,
       "one actuator plus the two nodes at its ends, as weighed", "paper (65.0 g; note 56 + 2x4 = 64)",
       low_open=True),
    _p("tendon_rest_length", 0.060, "m", 0.0, robot_description().tendon_reference_length, "mm", _MM,
       "rest length of a rubber-rope tendon (must be below the 122.47 mm reference length)",
       "paper (6.0 cm)", low_open=True, high_open=True),
    _p("tendon_stiffness", 104.0, "N/m", 0.0, 1e5, "N/m", 1.0,
       "axial stiffness of a rubber-rope tendon", "paper (104 N/m)", low_open=True),
    _p("tendon_mass", 0.001, "kg", 0.0, 0.1, "g", _G, "mass of one rubber-rope tendon",
       "paper (1.0 g)"),
    _p("box_mass", 0.1276, "kg", 0.0, 2.0, "g", _G,
       "control box (Bluetooth module, servo controller, battery)", "paper (127.6 g)"),
    _p("box_size_x", 0.050, "m", 0.0, 0.2, "mm", _MM, "control box size along x", "paper (50 mm)",
       low_open=True),
    _p("box_size_y", 0.050, "m", 0.0, 0.2, "mm", _MM, "control box size along y", "paper (50 mm)",
       low_open=True),
    _p("box_size_z", 0.060, "m", 0.0, 0.2, "mm", _MM, "control box size along z", "paper (60 mm)",
       low_open=True),
    _p("box_rope_count", 24.0, "1", 24.0, 24.0, "ropes", 1.0,
       "ropes hanging the box at the centre, identical to the tendons", "paper (24 ropes)"),
]

#: Prototype parameters by name.
PROTOTYPE: Settings = Settings(_PROTO)


def _tendon_reference_force() -> float:
    """Tendon force at the reference state, k (L_ref - L0) [N]; 104 x (0.12247 - 0.060)."""
    return PROTOTYPE["tendon_stiffness"].value * (
        robot_description().tendon_reference_length - PROTOTYPE["tendon_rest_length"].value)


def _equivalent_node_mass() -> float:
    """Half a strut assembly plus half of each of the node's four tendons [kg]."""
    tendons_per_node = 2 * N_TENDONS // N_NODES  # 4: each tendon ends at two nodes
    return (PROTOTYPE["strut_assembly_mass"].value / 2
            + tendons_per_node * PROTOTYPE["tendon_mass"].value / 2)


_UNC = [
    PROTOTYPE["tendon_stiffness"],
    _p("initial_prestress", _tendon_reference_force(), "N", 0.0,
       PROTOTYPE["tendon_stiffness"].value * robot_description().tendon_reference_length, "N", 1.0,
       "tendon force at the reference state (struts 200 mm, tendons 122.47 mm); the tendon rest "
       "length follows as L0 = L_ref - F0/k. Design value = k (L_ref - 60 mm) = 6.497 N",
       "derived from paper (60 mm rest length, 104 N/m)", low_open=True, high_open=True),
    _p("equivalent_node_mass", _equivalent_node_mass(), "kg", 0.0, 1.0, "g", _G,
       "mass of each of the 12 node bodies: half a strut assembly (65.0 g / 2) plus half of its "
       "four tendons (4 x 1.0 g / 2) = 34.5 g. In the lumped payload mode each node also carries "
       "1/12 of the control box and its 24 ropes",
       "derived from paper (65.0 g, 1.0 g)", low_open=True),
    _p("actuation_factor", 1.0, "1", 0.0, 3.0, "x", 1.0,
       "multiplies every commanded actuation, i.e. the deviation of the target length from "
       "200 mm; the result is still limited to 156-256 mm", "paper (actuation lengths of actuators)"),
    _p("slope", math.radians(5.0), "rad", 0.0, math.radians(30.0), "deg", _DEG,
       "ground slope angle. The paper's design slope is 0, which cannot carry a 0.4 x design "
       "standard deviation; 5 deg is used as design value (a gentle outdoor slope, well below "
       "the tipping slope of a TC face)", "choice, see docs/parameters.md"),
]

#: The five uncertain parameters of the robustness study, by name, in the paper's order.
UNCERTAIN: Settings = Settings(_UNC)


def get(name: str) -> Parameter:
    """Look up a parameter in :data:`UNCERTAIN` then :data:`PROTOTYPE`."""
    if name in UNCERTAIN:
        return UNCERTAIN[name]
    if name in PROTOTYPE:
        return PROTOTYPE[name]
    raise ParameterError(f"unknown parameter {name!r}; known: "
                         f"{', '.join(sorted(set(UNCERTAIN) | set(PROTOTYPE)))}")


def validate(name: str, value: float) -> float:
    """Validate ``value`` (SI) for parameter ``name``; raises :class:`ParameterError`."""
    return get(name).validate(value)


def design_values() -> dict[str, float]:
    """Design values of the five uncertain parameters (SI)."""
    return {k: p.value for k, p in UNCERTAIN.items()}
