"""Configuration of the digital twin: the five uncertain parameters plus the rest.

Every field is SI. Each field's default, unit and valid range live in one table,
:data:`SIM_SETTINGS` (the uncertain parameters' from
:data:`tensegrity_msgs_py.parameters.UNCERTAIN`); :func:`SimConfig.validated` checks each
value against it and raises :class:`SimConfigError` naming the field, the value and the
range.

Choices where the paper is silent (documented in docs/simulation.md):

* ``node_radius`` 10 mm -- roughly the half-size of a 3D-printed node; the paper's
  numerical model had volume-less nodes, contact needs a finite radius.
* ``cable_damping_ratio`` 0.1 -- per-cable viscous damping c = 2 zeta sqrt(k m_ref), m_ref
  the design node mass (a property of the rope, not of the sampled node mass); a loss
  factor of about 0.2 is typical of natural rubber at low frequency.
* ``friction`` 0.8, ``rolling_friction`` 1 mm, ``spinning_friction`` 1 mm,
  ``restitution`` 0 -- the *effective* node-ground coefficients (the ground body is set
  so that Bullet's combination rules give exactly these). PLA nodes on a floor: a
  printed node is a block, not a ball, and 1 mm is the lever arm of a contact patch a
  couple of millimetres wide; much less lets the sphere nodes act as wheels (the
  robot creeps down a 5 deg slope), much more holds it on two nodes (docs/simulation.md).
* ``mass_model`` lumped -- the paper's equivalent node masses; ``distributed`` puts each
  strut's mass on the actuator's body and rod (tensegrity_sim.mass_model), on both engines.
* ``contact_stiffness`` 0 -- rigid node-ground contact (Bullet's constraint contact, as
  before); a positive k makes it a spring-damper of k and c = 2 zeta sqrt(k m_c)
  (``contact_damping_ratio`` zeta 1: a resting robot does not bounce), PyBullet only.
* ``actuator_force`` 50 N -- force limit of the servo linear actuator (a small
  lead-screw actuator of this stroke and speed stalls at some tens of newtons).
* ``physics`` -- the engine, PyBullet (the design's) or MuJoCo (an independent second
  model, docs/simulation.md "The MuJoCo engine"); ``mujoco_time_step`` is the MuJoCo
  engine's own largest step, chosen by the same convergence criterion as ``time_step``.
* ``time_step`` -- the largest physics step: the largest step whose trial outcomes agree
  with a 4x finer one (``tensegrity-eval convergence``, table in docs/simulation.md). A
  sample with light nodes on stiff cables takes a whole fraction of it
  (``SimConfig.step_size``); the servo runs at its own 10 ms period whatever the step.
* ``placement_time`` 2 s -- ``reset`` sets the robot down with gravity ramped up over
  this time (quasi-static: ~10 periods of the slowest sag mode), as an operator lowers it.
* ``settle_speed`` 1 mm/s and ``settle_hold`` 1 s -- "settled" means the touching nodes
  unchanged and the motion energy below 1/2 M v^2 for the hold time (physics.py).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.imu import FACE_SENSORS
from tensegrity_msgs_py.robot import N_NODES, robot_description
from tensegrity_msgs_py.settings import Setting, SettingError, Settings
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from .mass_model import MASS_MODELS, Half, end_mass, strut_halves
from .registry import DEFAULT_ENGINE, ENGINE_NAMES, engine_spec, time_step_setting

PAYLOAD_MODES = ("body", "lumped")
#: How the actuation-length error acts (docs/parameters.md "Actuation uncertainty"):
#: ``shared`` -- one ``actuation_factor`` for all six actuators (the paper's five
#: parameters); ``per_actuator`` -- each actuator its own factor, ``actuation_factor_a1``
#: .. ``actuation_factor_a6``.
ACTUATION_MODES = ("shared", "per_actuator")
#: Where the stroke ends are: ``clipped`` -- the factor scales the commanded deviation
#: from 200 mm and the result is limited to the mechanical 156-256 mm (the end stops are
#: exact); ``uncertain`` -- the factor scales the actuator's whole stroke, its ends
#: included: actuator i reaches 200 mm + f_i (L - 200 mm) for a command L within
#: 156-256 mm, so its stroke is [200 - 44 f_i, 200 + 56 f_i] mm.
STROKE_ENDS = ("clipped", "uncertain")
#: The per-actuator factor fields, A1..A6.
ACTUATOR_FACTOR_FIELDS = tuple(f"actuation_factor_a{i}" for i in range(1, 7))
#: Largest (fastest cable rate x physics step) the twin allows (see SimConfig.step_size).
MAX_RATE_STEP = 1.0
#: Smallest soft contact stiffness [N/m] (0 is rigid contact): 100 N/m lets a node sink
#: ~2 cm under its share of the robot's weight (1.85 N on three nodes).
MIN_CONTACT_STIFFNESS = 100.0
#: The mass a node-ground contact's damping is referred to [kg]: the design robot
#: (565.6 g) resting on three nodes (c = 2 zeta sqrt(k m_c), SimConfig.contact_damping).
CONTACT_REFERENCE_MASS = (P.PROTOTYPE["box_mass"].value
                          + P.PROTOTYPE["box_rope_count"].value * P.PROTOTYPE["tendon_mass"].value
                          + N_NODES * P.UNCERTAIN["equivalent_node_mass"].value) / 3.0


class SimConfigError(ValueError):
    """A simulation parameter is unknown, of the wrong type or out of range."""


_DEG = 180.0 / math.pi


def _text(value: Any, unit: str) -> str:
    """A setting's value in a message: a number with its unit (none for a ratio), else
    its repr."""
    if not isinstance(value, float):
        return repr(value)
    return f"{value:g} {unit}" if unit not in ("", "1") else f"{value:g}"


def _s(name: str, default: Any, doc: str, unit: str = "", low: float | None = None,
       high: float | None = None, **kw: Any) -> Setting:
    return Setting(name, default, doc, unit, low, high, **kw)


#: Every setting of the twin, in SimConfig's order: the five uncertain parameters (their
#: design values and ranges from parameters.UNCERTAIN) and the rest. The single home of
#: each default, unit and range: SimConfig, the sim node's parameters and descriptors,
#: its ``--help``, the shipped sim.yaml and the docs table are derived from it.
SIM_SETTINGS: Settings = P.UNCERTAIN + [
    _s("actuation", "shared", "how the actuation-length error acts: one actuation_factor for "
       "all actuators, or each actuator its own (actuation_factor_a1..a6)",
       choices=ACTUATION_MODES, source="docs/parameters.md"),
    *(_s(name, 1.0, f"per_actuator only: the actuation factor of A{i + 1} (replaces "
         "actuation_factor for it)", "1", *P.UNCERTAIN["actuation_factor"].bounds,
         source="docs/parameters.md")
      for i, name in enumerate(ACTUATOR_FACTOR_FIELDS)),
    _s("stroke_end", "clipped", "clipped: the 156-256 mm end stops are exact and an actuation "
       "is limited to them; uncertain: the factor scales the stroke ends too",
       choices=STROKE_ENDS, source="docs/parameters.md"),
    _s("slope_direction", 0.0, "direction the ground falls towards, in the ground frame",
       "rad", -math.pi, math.pi, display_unit="deg", display_factor=_DEG),
    _s("payload_mode", "body", "where the control box is: a body hung on ropes, or lumped "
       "into the nodes", choices=PAYLOAD_MODES),
    _s("mass_model", "lumped", "where a strut's mass is: lumped at its two nodes (the paper's "
       "equivalent node mass) or distributed over the actuator's body and rod",
       choices=MASS_MODELS, source="docs/simulation.md"),
    _s("start_face", DEFAULT_START_FACE, "face ~/reset places the robot on",
       choices=tuple(robot_description().face_names())),
    _s("face_sensor", "contact", "how the twin names the face it rests on: contact (the "
       "triangle whose three nodes alone touch the ground) or imu (as the robot does: the "
       "face closest to gravity read by an accelerometer fixed to the body)",
       choices=FACE_SENSORS, source="docs/calibration.md"),
    _s("cable_damping_ratio", 0.1, "damping ratio zeta of every cable, c = 2 zeta sqrt(k m_ref)",
       "1", 0.0, 2.0, source="rubber loss factor ~0.2 (docs/simulation.md)"),
    _s("friction", 0.8, "node-ground Coulomb friction coefficient", "1", 0.0, 5.0,
       source="PLA on a floor (docs/simulation.md)"),
    _s("rolling_friction", 0.001, "node-ground rolling resistance (lever arm)", "m", 0.0, 0.01,
       display_unit="mm", display_factor=1e3, source="contact patch of a block node"),
    _s("spinning_friction", 0.001, "node-ground spinning resistance (lever arm)", "m", 0.0, 0.01,
       display_unit="mm", display_factor=1e3, source="contact patch of a block node"),
    _s("restitution", 0.0, "node-ground restitution", "1", 0.0, 1.0),
    _s("contact_stiffness", 0.0, "node-ground contact stiffness (0 = rigid: Bullet's hard "
       "contact, today's; else at least 100 N/m; pybullet only)", "N/m", 0.0, 1e7,
       source="docs/simulation.md"),
    _s("contact_damping_ratio", 1.0, "soft contact only: damping ratio zeta of the node-ground "
       "contact, c = 2 zeta sqrt(k m_c), m_c = a third of the design robot", "1", 0.0, 10.0,
       source="docs/simulation.md"),
    _s("node_radius", 0.010, "contact radius of a node sphere", "m", 0.001, 0.03,
       display_unit="mm", display_factor=1e3, source="half-size of a printed node"),
    _s("actuator_force", 50.0, "force limit of a servo linear actuator", "N", 0.0, 1000.0,
       low_open=True, source="stall force of a small lead-screw actuator"),
    _s("time_step", 0.004, "largest physics step (converged: docs/simulation.md)", "s",
       1e-4, 5e-3, display_unit="ms", display_factor=1e3,
       source="tensegrity-eval convergence"),
    _s("gravity", 9.81, "magnitude of gravity", "m/s^2", 0.0, 20.0),
    _s("settle_speed", 0.001, "settled: motion energy below 1/2 M v^2 at this speed", "m/s",
       0.0, 1.0, low_open=True, display_unit="mm/s", display_factor=1e3),
    _s("placement_time", 2.0, "reset: gravity ramped up over this time", "s", 0.0, 10.0),
    _s("settle_hold", 1.0, "settled: for this long", "s", 0.0, 5.0),
    _s("real_time_factor", 1.0, "sim speed against wall time (0 = as fast as possible)", "1",
       0.0, 1000.0),
    _s("physics", DEFAULT_ENGINE, "the physics engine (chosen at start: docs/simulation.md)",
       choices=ENGINE_NAMES, read_only=True),
    _s("mujoco_time_step", 0.004, "mujoco engine only: its largest physics step (converged: "
       "docs/simulation.md)", "s", 1e-4, 5e-3, display_unit="ms", display_factor=1e3,
       source="tensegrity-eval convergence --physics mujoco"),
]


#: Longest settling after a reset places the robot on its face (tensegrity_msgs_py's
#: interfaces: the robot's reset waits as long).
RESET_SETTLE_TIMEOUT = I.RESET_SETTLE_TIMEOUT

#: The sim node's own parameters (not physics: SimConfig does not hold them).
NODE_PARAMETERS = Settings([
    Setting("publish_rate", 50.0, "state publication rate, in sim time", "Hz", 1.0, 1000.0),
    Setting("marker_rate", 10.0, "marker publication rate, in sim time (0 = off)", "Hz",
            0.0, 100.0),
    Setting("settle_timeout", RESET_SETTLE_TIMEOUT, "longest settling on ~/reset, in sim time", "s",
            0.1, 120.0),
    Setting("gui", False, "open the PyBullet GUI", read_only=True),
    Setting("lockstep", False, "sim time advances only on ~/step requests (a campaign's "
            "clients drive it: reproducible); false = free-running, paced by "
            "real_time_factor"),
])

#: What the shipped sim.yaml sets (the rest keeps its default).
SIM_YAML_FIELDS = (*P.UNCERTAIN, "slope_direction", "payload_mode", "start_face",
                   "real_time_factor", "publish_rate", "marker_rate")


def sim_yaml() -> str:
    """The shipped config/sim.yaml (ROS parameter file of the sim node)."""
    return (SIM_SETTINGS + NODE_PARAMETERS).yaml(
        "# Parameters of the digital twin (SI units), generated from\n"
        "# tensegrity_sim.config.SIM_SETTINGS (`make docs`): change them here or at run time\n"
        "# with `ros2 param set`. Physical parameters take effect at the next ~/reset.\n"
        "/**:\n  ros__parameters:", indent=4, names=SIM_YAML_FIELDS)


def settings_markdown() -> str:
    """The docs table of every twin and sim-node setting."""
    return (SIM_SETTINGS + NODE_PARAMETERS).markdown()


def _default(name: str) -> Any:
    return SIM_SETTINGS[name].default


@dataclass(frozen=True)
class SimConfig:
    """All parameters of the twin (SI units); defaults, units and ranges in
    :data:`SIM_SETTINGS`.

    The five uncertain parameters:
        tendon_stiffness: k of every tendon and payload rope [N/m].
        initial_prestress: tendon force at the reference state [N]; tendon rest length
            L0 = L_ref - F0 / k with L_ref = 122.47 mm.
        equivalent_node_mass: mass of each node body [kg] (see parameters.UNCERTAIN).
        actuation_factor: scales each commanded deviation from 200 mm [-].
        slope: ground slope [rad]; gravity is tilted by this angle towards
            ``slope_direction`` in the ground frame (z = ground normal).

    How the actuation error acts (docs/parameters.md): ``actuation`` ``shared`` (every
    actuator uses ``actuation_factor``) or ``per_actuator`` (actuator Ai uses
    ``actuation_factor_ai``, which are not used otherwise); ``stroke_end`` ``clipped``
    (limited to 156-256 mm) or ``uncertain`` (the stroke ends scale with the factor).
    """

    tendon_stiffness: float = _default("tendon_stiffness")
    initial_prestress: float = _default("initial_prestress")
    equivalent_node_mass: float = _default("equivalent_node_mass")
    actuation_factor: float = _default("actuation_factor")
    slope: float = _default("slope")
    actuation: str = _default("actuation")
    actuation_factor_a1: float = _default("actuation_factor_a1")
    actuation_factor_a2: float = _default("actuation_factor_a2")
    actuation_factor_a3: float = _default("actuation_factor_a3")
    actuation_factor_a4: float = _default("actuation_factor_a4")
    actuation_factor_a5: float = _default("actuation_factor_a5")
    actuation_factor_a6: float = _default("actuation_factor_a6")
    stroke_end: str = _default("stroke_end")
    slope_direction: float = _default("slope_direction")
    payload_mode: str = _default("payload_mode")
    mass_model: str = _default("mass_model")
    start_face: str = _default("start_face")
    face_sensor: str = _default("face_sensor")
    cable_damping_ratio: float = _default("cable_damping_ratio")
    friction: float = _default("friction")
    rolling_friction: float = _default("rolling_friction")
    spinning_friction: float = _default("spinning_friction")
    restitution: float = _default("restitution")
    contact_stiffness: float = _default("contact_stiffness")
    contact_damping_ratio: float = _default("contact_damping_ratio")
    node_radius: float = _default("node_radius")
    actuator_force: float = _default("actuator_force")
    time_step: float = _default("time_step")
    gravity: float = _default("gravity")
    settle_speed: float = _default("settle_speed")
    placement_time: float = _default("placement_time")
    settle_hold: float = _default("settle_hold")
    real_time_factor: float = _default("real_time_factor")
    physics: str = _default("physics")
    mujoco_time_step: float = _default("mujoco_time_step")

    # ---- derived quantities ----------------------------------------------------------
    @property
    def tendon_rest_length(self) -> float:
        """L0 = L_ref - F0/k [m]."""
        return robot_description().tendon_reference_length - self.initial_prestress / self.tendon_stiffness

    @property
    def rope_rest_length(self) -> float:
        """Payload ropes are the prototype's rubber ropes: 60 mm rest length [m]."""
        return P.PROTOTYPE["tendon_rest_length"].value

    @property
    def payload_mass(self) -> float:
        """Control box plus its 24 ropes [kg]."""
        return (P.PROTOTYPE["box_mass"].value
                + P.PROTOTYPE["box_rope_count"].value * P.PROTOTYPE["tendon_mass"].value)

    @property
    def node_body_mass(self) -> float:
        """Mass of each node body [kg]: lumped mode adds 1/12 of the payload."""
        extra = self.payload_mass / N_NODES if self.payload_mode == "lumped" else 0.0
        return self.equivalent_node_mass + extra

    @property
    def cable_damping(self) -> float:
        """Viscous damping coefficient c of every cable [N s/m].

        c = 2 zeta sqrt(k m_ref) with m_ref the *design* equivalent node mass: the loss of
        a rubber rope is a property of the rope (it scales with its stiffness), not of the
        node it happens to pull, so a sampled node mass changes the bodies only.
        """
        m_ref = P.UNCERTAIN["equivalent_node_mass"].value
        return 2.0 * self.cable_damping_ratio * math.sqrt(self.tendon_stiffness * m_ref)

    @property
    def step_size(self) -> float:
        """The physics step the twin takes [s]: ``time_step`` divided by the smallest whole
        n that keeps the fastest explicit cable rate times the step at most
        MAX_RATE_STEP (1.0).

        Cables are explicit springs and dampers on the nodes: a node on 6 cables (4 tendons,
        2 box ropes) has omega = sqrt(6 k / m) and a damping rate 6 c / m, and the explicit
        step is stable only while rate x dt stays below ~1.4 (measured: a sampled 5.3 g
        node on 144 N/m cables, rate 404 1/s, blew up at 4 ms (1.6) and was stable at
        3 ms (1.2)). The time-step convergence study (docs/simulation.md) covers samples up
        to 1.2 at 4 ms. At design (k 104 N/m, 34.5 g) the rate is 134 1/s: one 4 ms step.
        ``mass_model`` distributed: m is the lightest end of a rigid strut over its stroke
        (:func:`tensegrity_sim.mass_model.end_mass`, 13.6 g at design: 213 1/s).

        The rule looks at the nodes only: the payload box (151.6 g whatever the node mass)
        on its 24 ropes has a stiffer mode, which sets the limit at design (8.2 ms) and
        for heavy nodes on stiff cables lies below this step
        (:func:`tensegrity_sim.divergence.step_stability` says so, from the
        configuration alone; docs/simulation.md "Divergence").
        """
        cables = 6 if self.payload_mode == "body" else 4
        m = self.node_body_mass
        if self.mass_model == "distributed":  # the lightest end of a rigid strut
            halves = self.strut_halves()
            m = min(end_mass(halves, L) for L in (P.ACTUATOR_MIN_LENGTH, P.ACTUATOR_MAX_LENGTH))
        rate = max(math.sqrt(cables * self.tendon_stiffness / m), cables * self.cable_damping / m)
        # each engine's own largest step (the MuJoCo model's springs are explicit too)
        largest = getattr(self, time_step_setting(self.physics))
        n = max(1, math.ceil(rate * largest / MAX_RATE_STEP - 1e-9))
        return largest / n

    def strut_halves(self) -> tuple[Half, Half]:
        """mass_model distributed: each strut's two rigid halves (node a with the
        actuator body, node b with its rod; tensegrity_sim.mass_model) [SI]."""
        extra = self.payload_mass / N_NODES if self.payload_mode == "lumped" else 0.0
        return strut_halves(self.equivalent_node_mass, self.node_radius, extra)

    @property
    def contact_damping(self) -> float:
        """Damping coefficient of a soft node-ground contact [N s/m]: c = 2 zeta
        sqrt(k m_c), m_c = CONTACT_REFERENCE_MASS (0 with rigid contact)."""
        return 2.0 * self.contact_damping_ratio * math.sqrt(
            self.contact_stiffness * CONTACT_REFERENCE_MASS)

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot [kg]: 12 node bodies plus the payload (body mode)."""
        return N_NODES * self.node_body_mass + (self.payload_mass if self.payload_mode == "body" else 0.0)

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """Gravity in the ground frame [m/s^2]: tilted by ``slope`` towards ``slope_direction``."""
        s, c = math.sin(self.slope), math.cos(self.slope)
        return (self.gravity * s * math.cos(self.slope_direction),
                self.gravity * s * math.sin(self.slope_direction), -self.gravity * c)

    @property
    def actuation_factors(self) -> tuple[float, ...]:
        """The factor of each actuator A1..A6 [-]: ``actuation_factor`` for all when
        ``actuation`` is shared, ``actuation_factor_a1..a6`` when per_actuator."""
        if self.actuation == "per_actuator":
            return tuple(float(getattr(self, f)) for f in ACTUATOR_FACTOR_FIELDS)
        return (float(self.actuation_factor),) * 6

    @property
    def stroke(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(shortest, longest) length each actuator A1..A6 can reach [m]: 156 / 256 mm
        (``stroke_end`` clipped), or the stroke ends scaled by its factor about the
        200 mm rest length (uncertain)."""
        lo, hi, rest = P.ACTUATOR_MIN_LENGTH, P.ACTUATOR_MAX_LENGTH, P.ACTUATOR_REST_LENGTH
        if self.stroke_end == "clipped":
            return (lo,) * 6, (hi,) * 6
        f = self.actuation_factors
        return (tuple(rest + k * (lo - rest) for k in f), tuple(rest + k * (hi - rest) for k in f))

    def uncertain(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in P.UNCERTAIN}

    # ---- validation ------------------------------------------------------------------
    def validated(self) -> "SimConfig":
        try:
            SIM_SETTINGS.check(self.as_dict(), "sim parameter")
        except SettingError as e:
            raise SimConfigError(str(e)) from None
        for name, why in engine_spec(self.physics).unsupported_settings.items():
            setting, value = SIM_SETTINGS[name], getattr(self, name)
            if value != setting.default:
                raise SimConfigError(f"{name} {_text(value, setting.unit)} is not implemented "
                                     f"on the {self.physics} engine ({why}); leave it at its "
                                     f"default {_text(setting.default, setting.unit)}")
        if 0.0 < self.contact_stiffness < MIN_CONTACT_STIFFNESS:
            raise SimConfigError(f"contact_stiffness {self.contact_stiffness:g} N/m: 0 (rigid) or at "
                                 f"least {MIN_CONTACT_STIFFNESS:g} N/m (a node would sink by "
                                 "centimetres under its share of the robot)")
        if self.tendon_rest_length <= 0.0:
            raise SimConfigError(
                f"initial_prestress {self.initial_prestress:g} N with tendon_stiffness "
                f"{self.tendon_stiffness:g} N/m gives a non-positive tendon rest length")
        return self

    def with_values(self, values: Mapping[str, Any]) -> "SimConfig":
        """A validated copy with ``values`` replaced; unknown names raise SimConfigError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SimConfigError(f"unknown sim parameter(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(known))}")
        return replace(self, **dict(values)).validated()

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
