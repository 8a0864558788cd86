"""Configuration of the digital twin: the five uncertain parameters plus the rest.

Every field is SI. :func:`SimConfig.validated` checks each value against its physical
validity range and raises :class:`SimConfigError` naming the field, the value and the
range. Design values of the uncertain parameters come from
:data:`tensegrity_msgs_py.parameters.UNCERTAIN`; nothing is retyped here.

Choices where the paper is silent (documented in docs/simulation.md):

* ``node_radius`` 10 mm -- roughly the half-size of a 3D-printed node; the paper's
  numerical model had volume-less nodes, contact needs a finite radius.
* ``cable_damping_ratio`` 0.1 -- per-cable viscous damping c = 2 zeta sqrt(k m_ref), m_ref
  the design node mass (a property of the rope, not of the sampled node mass); a loss
  factor of about 0.2 is typical of natural rubber at low frequency.
* ``friction`` 0.8, ``rolling_friction`` 1e-3 m, ``spinning_friction`` 1e-3 m,
  ``restitution`` 0 -- the *effective* node-ground coefficients (the ground body is set
  so that Bullet's combination rules give exactly these). PLA nodes on a floor: a
  printed node is a block, not a ball, and 1 mm is the lever arm of a contact patch a
  couple of millimetres wide; much less lets the sphere nodes act as wheels (the
  robot creeps down a 5 deg slope), much more holds it on two nodes (docs/simulation.md).
* ``actuator_force`` 50 N -- force limit of the servo linear actuator (a small
  lead-screw actuator of this stroke and speed stalls at some tens of newtons).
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

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.robot import robot_description

PAYLOAD_MODES = ("body", "lumped")
#: Largest (fastest cable rate x physics step) the twin allows (see SimConfig.step_size).
MAX_RATE_STEP = 1.0


class SimConfigError(ValueError):
    """A simulation parameter is unknown, of the wrong type or out of range."""


@dataclass(frozen=True)
class Range:
    low: float
    high: float
    unit: str
    low_open: bool = False

    def check(self, name: str, v: Any) -> float:
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise SimConfigError(f"{name}: {v!r} is not a number") from None
        if not math.isfinite(x):
            raise SimConfigError(f"{name}: {x!r} is not finite")
        if x < self.low or x > self.high or (self.low_open and x == self.low):
            lo = "(" if self.low_open else "["
            raise SimConfigError(f"{name} = {x:g} {self.unit} is outside the valid range "
                                 f"{lo}{self.low:g}, {self.high:g}] {self.unit}")
        return x


#: Validity ranges of the non-uncertain fields (the uncertain ones use parameters.UNCERTAIN).
RANGES: dict[str, Range] = {
    "slope_direction": Range(-math.pi, math.pi, "rad"),
    "cable_damping_ratio": Range(0.0, 2.0, "1"),
    "friction": Range(0.0, 5.0, "1"),
    "rolling_friction": Range(0.0, 0.01, "m"),
    "spinning_friction": Range(0.0, 0.01, "m"),
    "restitution": Range(0.0, 1.0, "1"),
    "node_radius": Range(0.001, 0.03, "m"),
    "actuator_force": Range(0.0, 1000.0, "N", low_open=True),
    "time_step": Range(1e-4, 5e-3, "s"),
    "gravity": Range(0.0, 20.0, "m/s^2"),
    "settle_speed": Range(0.0, 1.0, "m/s", low_open=True),
    "settle_hold": Range(0.0, 5.0, "s"),
    "placement_time": Range(0.0, 10.0, "s"),
    "real_time_factor": Range(0.0, 1000.0, "1"),
}


@dataclass(frozen=True)
class SimConfig:
    """All parameters of the twin (SI units).

    The five uncertain parameters:
        tendon_stiffness: k of every tendon and payload rope [N/m].
        initial_prestress: tendon force at the reference state [N]; tendon rest length
            L0 = L_ref - F0 / k with L_ref = 122.47 mm.
        equivalent_node_mass: mass of each node body [kg] (see parameters.UNCERTAIN).
        actuation_factor: scales each commanded deviation from 200 mm [-].
        slope: ground slope [rad]; gravity is tilted by this angle towards
            ``slope_direction`` in the ground frame (z = ground normal).
    """

    tendon_stiffness: float = P.UNCERTAIN["tendon_stiffness"].value
    initial_prestress: float = P.UNCERTAIN["initial_prestress"].value
    equivalent_node_mass: float = P.UNCERTAIN["equivalent_node_mass"].value
    actuation_factor: float = P.UNCERTAIN["actuation_factor"].value
    slope: float = P.UNCERTAIN["slope"].value
    slope_direction: float = 0.0
    payload_mode: str = "body"
    start_face: str = "TC-6"
    cable_damping_ratio: float = 0.1
    friction: float = 0.8
    rolling_friction: float = 0.001
    spinning_friction: float = 0.001
    restitution: float = 0.0
    node_radius: float = 0.010
    actuator_force: float = 50.0
    time_step: float = 0.004
    gravity: float = 9.81
    settle_speed: float = 0.001
    placement_time: float = 2.0
    settle_hold: float = 1.0
    real_time_factor: float = 1.0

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
        return P.PROTOTYPE["box_mass"].value + 24 * P.PROTOTYPE["tendon_mass"].value

    @property
    def node_body_mass(self) -> float:
        """Mass of each node body [kg]: lumped mode adds 1/12 of the payload."""
        extra = self.payload_mass / 12.0 if self.payload_mode == "lumped" else 0.0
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
        """
        cables = 6 if self.payload_mode == "body" else 4
        m = self.node_body_mass
        rate = max(math.sqrt(cables * self.tendon_stiffness / m), cables * self.cable_damping / m)
        n = max(1, math.ceil(rate * self.time_step / MAX_RATE_STEP - 1e-9))
        return self.time_step / n

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot [kg]: 12 node bodies plus the payload (body mode)."""
        return 12 * self.node_body_mass + (self.payload_mass if self.payload_mode == "body" else 0.0)

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """Gravity in the ground frame [m/s^2]: tilted by ``slope`` towards ``slope_direction``."""
        s, c = math.sin(self.slope), math.cos(self.slope)
        return (self.gravity * s * math.cos(self.slope_direction),
                self.gravity * s * math.sin(self.slope_direction), -self.gravity * c)

    def uncertain(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in P.UNCERTAIN}

    # ---- validation ------------------------------------------------------------------
    def validated(self) -> "SimConfig":
        for f in fields(self):
            name, v = f.name, getattr(self, f.name)
            if name in P.UNCERTAIN:
                try:
                    P.UNCERTAIN[name].validate(v)
                except P.ParameterError as e:
                    raise SimConfigError(str(e)) from None
            elif name in RANGES:
                RANGES[name].check(name, v)
        if self.payload_mode not in PAYLOAD_MODES:
            raise SimConfigError(f"payload_mode {self.payload_mode!r}: use one of "
                                 f"{', '.join(PAYLOAD_MODES)}")
        if self.start_face not in robot_description().face_names():
            raise SimConfigError(f"start_face {self.start_face!r}: use TC-1..TC-8 or TO-1..TO-12")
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
