"""MuJoCo model of the six-strut tensegrity: a second, independent engine behind the seam.

Generated from the robot description of :mod:`tensegrity_msgs_py` (no retyped geometry)
and the same :class:`SimConfig` as the PyBullet twin; judged by the same observables and
settle rule (:class:`tensegrity_sim.engine.Physics`). What differs is how the physics
is formulated, each choice here and in docs/simulation.md ("The MuJoCo engine"):

* **Struts**: node ``a`` a free body, node ``b`` its child on a slide joint along the
  strut (range 156-256 mm as a joint limit: MuJoCo's limits are soft constraints, the
  PyBullet prismatic limit is a hard one). Node spheres of the node mass; their
  inertia is MuJoCo's solid sphere, 2/5 m r^2, as the twin's URDF.
* **Cables**: the 24 tendons and 24 payload ropes are native spatial tendons between
  node (and box-corner) sites with a *dead-band* spring of length [0, L0]: a spring only
  beyond L0, i.e. it only pulls, computed by MuJoCo inside its step. Their damping acts
  along the tendon whether it is taut or slack (MuJoCo has no tension-only damper): a
  slack cable shortening at v pushes with c v, where the twin's Kelvin-Voigt cable is
  exactly 0 (c = 0.38 N s/m at design: 4 mN at 1 cm/s).
* **Servo**: each actuator is a joint-equality constraint that holds its slide on the
  servo's reference, solved by MuJoCo together with the contacts (stiff: 0.02 mm under
  20 N). The reference moves at v* = clip(KP (L* - L), +-v_max) from the measured length,
  the twin's servo law, updated at the twin's servo period (SERVO_PERIOD, counted in
  whole steps); Python sets the moving reference before each MuJoCo step (one array
  write: MuJoCo has no ramped equality reference). A constraint has no force limit:
  the servo stalls instead (holds, v* = 0) at a period whose actuator force exceeds
  ``actuator_force`` in the direction it drives -- the force limit acts at the servo's
  period, and resistance to being back-driven is unlimited (a lead screw is not
  back-drivable).
* **Contact**: MuJoCo's soft contact (penetration ~0.1 mm under a node's weight at the
  chosen :data:`CONTACT_TIMECONST`) with an elliptic friction cone and condim 6: one
  cone for sliding (``friction``), torsion (``spinning_friction``) and rolling
  (``rolling_friction``, a lever arm in metres as in Bullet), the node-ground values
  directly (no combination rule to undo). Nodes and the box collide with the ground
  only, as in the twin.
* **Mass model**: ``lumped`` node spheres of the node mass, or ``distributed``: each node
  body carries its strut half's inertial (tensegrity_sim.mass_model), offset along the
  strut from the node, as the twin's URDF; the nodes are the body frames either way.
* **Payload**: the control box a free body hung on its 24 ropes (``body``) or lumped
  into the nodes (``lumped``), as in the twin. Gravity is tilted for the slope.

Engine-only settings are the module constants below (not SimConfig fields: they say
how MuJoCo is asked to solve, not what the robot is).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import mujoco
import numpy as np

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH,
                                           ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import N_NODES, N_TENDONS, robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from .config import SimConfig
from .engine import (ACTUATOR_KP, BOX_SIZE, CONTACT_TOLERANCE, SERVO_PERIOD,
                     PhysicsError, Physics, quat_from_matrix, rotation_between)


#: Stiffness of the servo: each actuator is a joint-equality constraint holding the slide
#: on the servo's reference, with MuJoCo's solref time constant SERVO_TIMECONST_STEPS x
#: the step (MuJoCo's floor is 2) and a near-hard impedance: the slide lags its reference
#: by 0.02 mm under a 20 N load at 2 ms, 0.16 mm at 4 ms (measured). A stiff velocity
#: actuator instead (kv 1e4, implicit) made a strut lying on a frictional floor hop off
#: it at 0.5 m/s when its command changed by 2 mm/s (implicit damping is applied after
#: the constraint solver): measured, not used.
SERVO_TIMECONST_STEPS = 2
SERVO_SOLIMP = "0.999 0.9999 0.001"
#: Time constant of the node-ground contact [s] (MuJoCo's solref; damping ratio 1).
#: MuJoCo wants it at least twice the step; 8 ms is twice the twin's 4 ms step.
CONTACT_TIMECONST = 0.008
#: Constraint solver: Newton, at most this many iterations, to this tolerance.
SOLVER_ITERATIONS = 100
SOLVER_TOLERANCE = 1e-8
SOLVER = "Newton"
#: Friction cone: elliptic (the physical one; pyramidal approximates it by facets).
CONE = "elliptic"
#: MuJoCo's semi-implicit Euler (the twin's integrator too). ``implicitfast``, used before,
#: treats the cables' damping implicitly, and that step does not conserve linear momentum:
#: a free-floating robot's momentum drifted 23 % in 2 s at 4 ms (0.1 % with Euler, first
#: order in the step with either; tests/test_physics_engines.py). Euler integrates only
#: joint damping implicitly (the model has none): the tendons' springs and dampers are
#: explicit, with the same stability limit as the PyBullet twin's cables
#: (tensegrity_sim.divergence.step_stability), and Euler is ~10 % cheaper per step.
INTEGRATOR = "Euler"
#: MuJoCo's no-slip post-pass iterations (0: off). Soft contacts creep under a
#: tangential load; the no-slip pass removes that creep at some cost per step.
NOSLIP_ITERATIONS = 10
#: Contact dimensionality: 6 = sliding, torsional and rolling friction in one cone.
CONDIM = 6


class MuJoCoError(PhysicsError):
    """MuJoCo rejected the generated model (the message names what)."""


def _f(x: float) -> str:
    return repr(float(x))


def contact_attributes(config: SimConfig) -> str:
    """MJCF attributes of a node-ground contact: condim, the friction cone (sliding,
    torsional, rolling: the node-ground values of ``config``), the contact softness."""
    friction = (f"{_f(config.friction)} {_f(config.spinning_friction)} "
                f"{_f(config.rolling_friction)}")
    return f'condim="{CONDIM}" friction="{friction}" solref="{_f(CONTACT_TIMECONST)} 1"'


def option_attributes(config: SimConfig) -> str:
    """MJCF ``<option>`` attributes: the step, the integrator and the solver settings."""
    return (f'timestep="{_f(config.step_size)}" gravity="0 0 0" integrator="{INTEGRATOR}" '
            f'cone="{CONE}" solver="{SOLVER}" iterations="{SOLVER_ITERATIONS}" '
            f'tolerance="{_f(SOLVER_TOLERANCE)}" noslip_iterations="{NOSLIP_ITERATIONS}"')


def _slide_ranges(config: SimConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Each slide joint's stroke relative to the 200 mm rest length [m]: 156-256 mm, or
    the actuator's own scaled stroke when ``stroke_end`` is uncertain (SimConfig.stroke)."""
    if config.stroke_end != "uncertain":
        lo, hi = ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH, ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH
        return (lo,) * 6, (hi,) * 6
    lows, highs = config.stroke
    return (tuple(x - ACTUATOR_REST_LENGTH for x in lows),
            tuple(x - ACTUATOR_REST_LENGTH for x in highs))


def mjcf(config: SimConfig, rope_nodes: np.ndarray, rope_corners: np.ndarray,
         corners: np.ndarray, ground: bool = True) -> str:
    """The MJCF model of ``config`` (every value SI). The bodies are created at the
    origin; :meth:`MuJoCoPhysics._build` poses them."""
    desc = robot_description()
    c = config
    m, r = c.node_body_mass, c.node_radius
    contact = contact_attributes(c)
    lows, highs = _slide_ranges(c)
    out = ['<mujoco model="tensegrity">',
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option {option_attributes(c)}>',
           '    <flag energy="disable"/>',
           '  </option>',
           '  <worldbody>']
    if ground:
        # the plane collides with the robot (contype 0, conaffinity 1; robot 1, 0)
        out.append(f'    <geom name="ground" type="plane" size="0 0 1" contype="0" '
                   f'conaffinity="1" {contact}/>')
    robot = f'contype="1" conaffinity="0" {contact}'
    # lumped: each node body is its sphere of the node mass; distributed: each carries
    # its strut half's inertial (the body and rod of tensegrity_sim.mass_model), its
    # frame still at the node (the sites, the sphere, what the twin reads)
    node = [f'mass="{_f(m)}"'] * 2
    inertial = ["", ""]
    if c.mass_model == "distributed":
        node = ['mass="0"'] * 2
        inertial = [f'<inertial pos="{_f(h.com)} 0 0" mass="{_f(h.mass)}" '
                    f'diaginertia="{_f(h.axial)} {_f(h.transverse)} {_f(h.transverse)}"/>'
                    for h in c.strut_halves()]
    for s, (a, b) in enumerate(desc.struts):
        out += [f'    <body name="strut{s}">',
                f'      <freejoint name="free{s}"/>',
                *([f'      {inertial[0]}'] if inertial[0] else []),
                f'      <geom name="node{a}" type="sphere" size="{_f(r)}" {node[0]} {robot}/>',
                f'      <site name="n{a}"/>',
                f'      <body name="strut{s}_b" pos="{_f(ACTUATOR_REST_LENGTH)} 0 0">',
                f'        <joint name="act{s}" type="slide" axis="1 0 0" range="{_f(lows[s])} {_f(highs[s])}"/>',
                *([f'        {inertial[1]}'] if inertial[1] else []),
                f'        <geom name="node{b}" type="sphere" size="{_f(r)}" {node[1]} {robot}/>',
                f'        <site name="n{b}"/>',
                '      </body>',
                '    </body>']
    if c.payload_mode == "body":
        hx, hy, hz = BOX_SIZE / 2
        out += ['    <body name="box">', '      <freejoint name="box"/>',
                f'      <geom name="box" type="box" size="{_f(hx)} {_f(hy)} {_f(hz)}" '
                f'mass="{_f(c.payload_mass)}" contype="1" conaffinity="0" condim="3" '
                f'friction="{_f(c.friction)} 0 0" solref="{_f(CONTACT_TIMECONST)} 1"/>']
        out += [f'      <site name="corner{k}" pos="{_f(x)} {_f(y)} {_f(z)}"/>'
                for k, (x, y, z) in enumerate(corners)]
        out.append('    </body>')
    out.append('  </worldbody>')
    out.append('  <tendon>')
    k, damp = c.tendon_stiffness, c.cable_damping
    for i, (a, b) in enumerate(desc.tendons):
        out.append(f'    <spatial name="tendon{i}" stiffness="{_f(k)}" damping="{_f(damp)}" '
                   f'springlength="0 {_f(c.tendon_rest_length)}"><site site="n{a}"/>'
                   f'<site site="n{b}"/></spatial>')
    if c.payload_mode == "body":
        for i, (n, q) in enumerate(zip(rope_nodes, rope_corners, strict=True)):
            out.append(f'    <spatial name="rope{i}" stiffness="{_f(k)}" damping="{_f(damp)}" '
                       f'springlength="0 {_f(c.rope_rest_length)}"><site site="n{int(n)}"/>'
                       f'<site site="corner{int(q)}"/></spatial>')
    out.append('  </tendon>')
    out.append('  <equality>')
    tc = SERVO_TIMECONST_STEPS * c.step_size
    for s in range(len(desc.struts)):
        out.append(f'    <joint name="A{s + 1}" joint1="act{s}" polycoef="0 0 0 0 0" '
                   f'solref="{_f(tc)} 1" solimp="{SERVO_SOLIMP}"/>')
    out.append('  </equality>')
    out.append('</mujoco>')
    return "\n".join(out)


@dataclass(frozen=True)
class MuJoCoPlacement:
    """A settled placement (see :class:`tensegrity_sim.physics.Placement`): MuJoCo's
    whole integration state (positions, velocities, warm start), the servo's reference,
    the step count that sets the servo phase and the settle detector's state."""

    state: np.ndarray
    reference: np.ndarray  #: the servo constraints' slide positions [m]
    servo: tuple  #: (slide positions at the last update, reference speeds, steps since)
    steps: int
    quiet_since: int | None
    quiet_contacts: tuple[int, ...] | None
    settled: bool
    face: str


def _on_mujoco_warning(text: str) -> None:
    """MuJoCo's warnings go to Python's logging: its default handler writes
    MUJOCO_LOG.TXT into the working directory. A diverged step is detected from the
    warning counters and raised as PhysicsError (:meth:`MuJoCoPhysics.step`)."""
    logging.getLogger("tensegrity_sim.mujoco").warning("MuJoCo: %s", text.strip())


mujoco.set_mju_user_warning(_on_mujoco_warning)

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
#: MuJoCo's own divergence signs: a position, velocity or acceleration that is not finite
#: or beyond mjMAXVAL (1e10); it then resets the state to the model's rest (mj_step).
_BAD_STATE = ((mujoco.mjtWarning.mjWARN_BADQPOS, "bad positions"),
              (mujoco.mjtWarning.mjWARN_BADQVEL, "bad velocities"),
              (mujoco.mjtWarning.mjWARN_BADQACC, "unstable accelerations"))
#: as a plain int: numpy compares an array with a pybind11 enum element by element in
#: Python (60 us per servo update, measured)
_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
#: The slide joints' stroke [m] (relative to the 200 mm rest length).
_SLIDE_LOW = ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH
_SLIDE_HIGH = ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH
#: How far the servo's reference may run past a stroke end [m]. The slide lags its
#: reference by the constraint's compliance (0.16 mm under 20 N at 4 ms), so a reference
#: clipped at the stroke end left a loaded actuator 0.13 mm short of it (measured: 255.87
#: mm for a 256 mm target under 34 N). The targets are inside the stroke (set_targets
#: clips them) and the servo law stops the reference where the measured length reaches
#: its target; the slide joint's range is the stroke's hard stop.
_REFERENCE_MARGIN = 0.001
_REF_LOW, _REF_HIGH = _SLIDE_LOW - _REFERENCE_MARGIN, _SLIDE_HIGH + _REFERENCE_MARGIN


class MuJoCoPhysics(Physics):
    """The twin's physics on MuJoCo. Use as a context manager."""

    ENGINE = "mujoco"

    def __init__(self, config: SimConfig | None = None, *, gui: bool = False,
                 ground: bool = True):
        if gui:
            raise PhysicsError("the mujoco engine has no GUI here; view a run in Foxglove or "
                               "RViz (its markers), or use physics 'pybullet' with gui")
        self._init_common(config)
        if [tuple(s) for s in self._desc.struts] != [(2 * s, 2 * s + 1) for s in range(6)]:
            raise PhysicsError("the MuJoCo model expects strut s to join nodes 2s and 2s+1")
        self._ground = ground
        self._rope_nodes, self._rope_corners, self._corners = self._rope_layout()
        self._models: dict[SimConfig, mujoco.MjModel] = {}
        self.model: Any = None
        self.data: Any = None
        self._steps = 0
        self.reset(self.config.start_face)

    def close(self) -> None:
        self.model = self.data = None
        self._models.clear()

    # ---- building ------------------------------------------------------------------------
    def _model(self) -> Any:
        key = self.config.with_values({"start_face": DEFAULT_START_FACE, "slope": 0.0,
                                       "slope_direction": 0.0, "real_time_factor": 0.0})
        model = self._models.get(key)
        if model is None:
            xml = mjcf(self.config, self._rope_nodes, self._rope_corners, self._corners,
                       self._ground)
            try:
                model = mujoco.MjModel.from_xml_string(xml)
            except ValueError as e:
                raise MuJoCoError(f"MuJoCo rejected the generated model: {e}") from None
            if len(self._models) >= 8:
                self._models.pop(next(iter(self._models)))
            self._models[key] = model
        return model

    def _build(self, rotation: np.ndarray, offset: np.ndarray, nodes_ref: np.ndarray) -> None:
        c = self.config
        m = self._model()
        self.model = m
        self._dt = float(m.opt.timestep)
        self._total_mass = c.total_mass
        d = mujoco.MjData(m)
        self.data = d
        jid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        self._slide = np.array([m.jnt_qposadr[jid(f"act{s}")] for s in range(6)])
        self._slide_v = np.array([m.jnt_dofadr[jid(f"act{s}")] for s in range(6)])
        self._free = [int(m.jnt_qposadr[jid(f"free{s}")]) for s in range(6)]
        self._free_v = [int(m.jnt_dofadr[jid(f"free{s}")]) for s in range(6)]
        bid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        self._node_body = np.array([bid(f"strut{s // 2}" + ("" if s % 2 == 0 else "_b"))
                                    for s in range(12)])
        gid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self._ground_geom = gid("ground") if self._ground else -1
        self._eq = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"A{s + 1}")
                             for s in range(6)])
        # the servo constraints' rows as a slice where they are contiguous (they are, in
        # the generated model): a view is cheaper to write every step than a fancy index
        eq = self._eq
        self._eq_rows: slice | np.ndarray = (
            slice(int(eq[0]), int(eq[0]) + len(eq))
            if np.array_equal(eq, np.arange(eq[0], eq[0] + len(eq))) else eq)
        self._actuator_of_eq = np.zeros(m.neq, dtype=int)  # equality id -> actuator index
        self._actuator_of_eq[self._eq] = np.arange(6)
        # where the servo reference may run: each slide's own stroke (_slide_ranges) when
        # uncertain, else the constant one, _REFERENCE_MARGIN past either end
        self._ref_low: np.ndarray | float = _REF_LOW
        self._ref_high: np.ndarray | float = _REF_HIGH
        if c.stroke_end == "uncertain":
            lows, highs = _slide_ranges(c)
            self._ref_low = np.array(lows) - _REFERENCE_MARGIN
            self._ref_high = np.array(highs) + _REFERENCE_MARGIN
        self._ref0 = np.zeros(6)  # slide position at the last servo update [m]
        self._vref = np.zeros(6)  # the reference's speed since then [m/s]
        self._since = 0  # steps since the last servo update
        self._geom_node = {gid(f"node{n}"): n for n in range(12)}
        for s, (a, b) in enumerate(self._desc.struts):
            pa, pbp = nodes_ref[a], nodes_ref[b]
            axis = (pbp - pa) / np.linalg.norm(pbp - pa)
            rot = rotation_between(np.array([1.0, 0, 0]), rotation @ axis)
            x, y, z, w = quat_from_matrix(rot)
            q = self._free[s]
            d.qpos[q:q + 3] = rotation @ pa + offset
            d.qpos[q + 3:q + 7] = (w, x, y, z)
            d.qpos[self._slide[s]] = float(np.linalg.norm(pbp - pa)) - ACTUATOR_REST_LENGTH
            m.eq_data[self._eq[s], 0] = d.qpos[self._slide[s]]
        self._box = None
        if c.payload_mode == "body":
            self._box = bid("box")
            q = int(m.jnt_qposadr[jid("box")])
            x, y, z, w = quat_from_matrix(rotation)
            d.qpos[q:q + 3] = offset
            d.qpos[q + 3:q + 7] = (w, x, y, z)
        self._gravity = np.array(c.gravity_vector)
        m.opt.gravity[:] = self._gravity if self._ground else 0.0
        self._masses = np.full(N_NODES, c.node_body_mass)
        self._distributed = c.mass_model == "distributed"
        if self._distributed:
            self._half = np.array([[h.mass, h.com, h.transverse, h.axial]
                                   for h in c.strut_halves()] * 6)
            self._masses = self._half[:, 0].copy()
        # servo updates per physics step, as an exact ratio (as the twin counts them)
        ratio = (Fraction(self.dt).limit_denominator(10**9)
                 / Fraction(SERVO_PERIOD).limit_denominator(10**6))
        self._servo_num, self._servo_den = ratio.numerator, ratio.denominator
        self._steps = 0
        mujoco.mj_forward(m, d)
        self._read_state()

    def _read_state(self) -> None:
        """Node (and box) positions and velocities from MuJoCo (after mj_forward)."""
        m, d = self.model, self.data
        self.P = d.xpos[self._node_body].copy()
        vel = np.empty((12, 6))
        res = np.empty(6)
        for i, b in enumerate(self._node_body):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, int(b), res, 0)
            vel[i] = res
        self.W, self.V = vel[:, :3], vel[:, 3:]
        if self._distributed:  # each half's COM (MuJoCo's inertial frame: XBODY)
            self._Pc = d.xipos[self._node_body].copy()
            self._Vc = np.empty((12, 3))
            for i, b in enumerate(self._node_body):
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, int(b), res, 0)
                self._Vc[i] = res[3:]
            self._U = d.xmat[self._node_body].reshape(12, 3, 3)[:, :, 0].copy()
        if self._box is not None:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, int(self._box), res, 0)
            self.box_pos = d.xpos[self._box].copy()
            self.box_rot = d.xmat[self._box].reshape(3, 3).copy()
            self.box_ang, self.box_vel = res[:3].copy(), res[3:].copy()

    def _place(self) -> None:
        """Ramp gravity from 0 to full over placement_time (as the twin does)."""
        g = self._gravity if self._ground else np.zeros(3)
        n = int(round(self.config.placement_time / self.dt))
        for k in range(1, n + 1):
            s = k / n
            self.model.opt.gravity[:] = g * (s * s * (3.0 - 2.0 * s))
            self.step(1)
        self.model.opt.gravity[:] = g

    # ---- stepping --------------------------------------------------------------------------
    def _drive(self) -> None:
        """A servo update: the reference restarts from the measured slide positions and
        moves at v* (the twin's servo law) until the next one; an actuator whose force
        exceeds actuator_force in the direction it would drive stalls (v* = 0)."""
        d = self.data
        q = d.qpos[self._slide]
        v = np.minimum(np.maximum(ACTUATOR_KP * (self._targets - (q + ACTUATOR_REST_LENGTH)),
                                  -self._speeds), self._speeds)
        f = self.actuator_forces()
        stalled = (np.abs(f) > self.config.actuator_force) & (np.sign(f) == np.sign(v))
        v[stalled] = 0.0
        # the reference integrates v* from where it is (the slide follows it ~0.02 mm
        # behind): restarting it from the measured position would lose that lag every
        # period and run slower than v*
        self._ref0 = np.array(self.model.eq_data[self._eq, 0])
        self._vref, self._since = v, 0

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of :attr:`dt` (the servo reference is set before
        each); the state is read once at the end."""
        m, d = self.model, self.data
        dt = self.dt
        eq = self._eq_rows
        for _ in range(n):
            if self.servo_due(self._steps):
                self._drive()
            self._since += 1
            # np.clip's dispatch costs more than MuJoCo's step here: its own min/max
            m.eq_data[eq, 0] = np.minimum(np.maximum(self._ref0 + self._vref * (self._since * dt),
                                                     self._ref_low), self._ref_high)
            mujoco.mj_step(m, d)
            self._steps += 1
            self.time += dt
        bad = [what for w, what in _BAD_STATE if d.warning[w].number]
        if bad:  # MuJoCo has reset the state to the model's rest: nothing to report
            raise PhysicsError(f"the simulation diverged (MuJoCo: {' and '.join(bad)} at "
                               f"{self.time:.3f} s; time step {self.dt * 1e3:.4g} ms)")
        mujoco.mj_forward(m, d)
        self._read_state()
        self._check_diverged()
        self._update_quiet()

    def perturb(self, node_velocities: np.ndarray) -> None:
        """Kick the structure (as the twin's): each strut gets the rigid-body velocity
        closest to the requested velocities of its two nodes; the box is left as it is."""
        v = np.asarray(node_velocities, dtype=float).reshape(12, 3)
        d = self.data
        for s in range(6):
            va, vb = v[2 * s], v[2 * s + 1]
            r = self.P[2 * s + 1] - self.P[2 * s]
            u = r / np.linalg.norm(r)
            dv = vb - va
            omega = np.cross(r, dv) / float(r @ r)
            q = self._free_v[s]
            R = d.xmat[self._node_body[2 * s]].reshape(3, 3)
            d.qvel[q:q + 3] = va
            d.qvel[q + 3:q + 6] = R.T @ omega  # a free joint's angular velocity is local
            d.qvel[self._slide_v[s]] = float(dv @ u)
        mujoco.mj_forward(self.model, d)
        self._read_state()
        self._quiet_since = None
        self._quiet_contacts = None

    def _snapshot(self, settled: bool, face: str) -> MuJoCoPlacement:
        state = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, state, _STATE)
        return MuJoCoPlacement(state, np.array(self.model.eq_data[self._eq, 0]),
                               (self._ref0.copy(), self._vref.copy(), self._since),
                               self._steps, self._quiet_since, self._quiet_contacts,
                               settled, face)

    def _stand(self, s: MuJoCoPlacement) -> None:
        self._build_on_start_face()
        mujoco.mj_setState(self.model, self.data, s.state, _STATE)
        self.model.eq_data[self._eq, 0] = s.reference
        ref0, vref, since = s.servo
        self._ref0, self._vref, self._since = ref0.copy(), vref.copy(), since
        self.model.opt.gravity[:] = self._gravity if self._ground else 0.0
        self._steps = s.steps
        self._quiet_since, self._quiet_contacts = s.quiet_since, s.quiet_contacts
        mujoco.mj_forward(self.model, self.data)
        self._read_state()

    # ---- engine observables ----------------------------------------------------------------
    def actuator_forces(self) -> np.ndarray:
        """Actuator force [N] (positive pushes the nodes apart): the servo constraints'
        forces on their slide joints."""
        d = self.data
        out = np.zeros(6)
        rows = np.flatnonzero(d.efc_type[:d.nefc] == _EQUALITY)
        out[self._actuator_of_eq[d.efc_id[rows]]] = d.efc_force[rows]
        return out

    def _cable_tensions(self) -> np.ndarray:
        """Tension of every cable as MuJoCo applies it: k (L - L0)+ + c dL/dt [N]."""
        m, d = self.model, self.data
        L = d.ten_length
        lo_hi = m.tendon_lengthspring
        stretch = np.maximum(L - lo_hi[:, 1], 0.0)
        return m.tendon_stiffness * stretch + m.tendon_damping * d.ten_velocity

    def tendon_forces(self) -> np.ndarray:
        return self._cable_tensions()[:N_TENDONS]

    def rope_forces(self) -> np.ndarray:
        return self._cable_tensions()[N_TENDONS:]

    def ground_forces(self) -> np.ndarray:
        f = np.zeros(12)
        if self._ground_geom < 0:
            return f
        m, d = self.model, self.data
        res = np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            node = self._geom_node.get(g2 if g1 == self._ground_geom else
                                       g1 if g2 == self._ground_geom else -1)
            if node is None:
                continue
            mujoco.mj_contactForce(m, d, i, res)
            f[node] += res[0]
        return f

    def touching_nodes(self) -> tuple[int, ...]:
        """Nodes within CONTACT_TOLERANCE of the ground plane (beyond their radius)."""
        if not self._ground:
            return ()
        gap = self.P[:, 2] - self.config.node_radius
        return tuple(int(i) for i in np.flatnonzero(gap <= CONTACT_TOLERANCE))
