"""PyBullet model of the six-strut tensegrity: the digital twin's physics core.

Model (see docs/simulation.md for the reasoning):

* Each actuated strut is a PyBullet multibody of two node spheres joined by a
  prismatic joint (URDF limits 156-256 mm). The joint is driven like the servo
  linear actuator: a velocity motor whose speed is ``clip(kp (L* - L), +-v_max)``
  with v_max <= 14 mm/s and a force limit, so the length slews at a bounded rate.
* Tendons (24) and payload ropes (24) are tension-only Kelvin-Voigt springs
  ``F = max(0, k (L - L0) + c dL/dt)`` computed in numpy from the node states and
  applied equal and opposite at the node points every physics step.
* The control box is its own rigid body hung by 24 ropes, two per node, each node
  tied to the two box corners nearest to it (three ropes per corner). In the
  ``lumped`` payload mode the box and its ropes are replaced by 1/12 of their mass
  on every node, as in the paper's numerical model.
* The world frame is the ground frame: z is the ground normal, the ground is the
  plane z = 0 and the slope is modelled by tilting gravity (equivalent for a plane).

Physics knows no task: this module reports, the evaluation decides.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from ._pybullet import pb

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import N_NODES, N_STRUTS, N_TENDONS

from .config import SimConfig
# the engine-neutral names, importable from here as before
from .engine import (ACTUATOR_KP, BOX_SIZE, CONTACT_TOLERANCE,  # noqa: F401
                     PLACEMENT_CACHE, SERVO_PERIOD, SOLVER_ITERATIONS, Observation,
                     PhysicsError, Physics, einsum, quat_from_matrix, rotation_between,
                     placement_rotation)

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False

_GROUP_ROBOT, _GROUP_GROUND = 1, 2
#: Bullet's default contact damping of a collision object [N s/m] (btCollisionObject),
#: the ground's: a contact's damping is the sum of its two bodies'.
BULLET_CONTACT_DAMPING = 0.1
#: Bullet clamps every generalised velocity of a multibody to this, m/s or rad/s
#: (btMultiBody::m_maxCoordinateVelocity, 100): a body there is no longer integrated
#: by the equations of motion. An explicit step beyond the cables' stability limit
#: saturates there instead of blowing up (docs/simulation.md "Divergence").
BULLET_MAX_VELOCITY = 100.0


@dataclass(frozen=True)
class Placement:
    """A settled placement of one configuration on one face: the complete dynamic state
    of the world after :meth:`TensegrityPhysics.place` (generalised coordinates and
    velocities of every body, the servo commands in force, the step count that sets the
    servo's phase and the settle detector's state), enough to stand the robot there again
    in a freshly built world.

    Attributes:
        struts: per strut (base position [m], base orientation (x, y, z, w), base linear
            velocity [m/s], base angular velocity [rad/s], actuator joint position [m],
            joint velocity [m/s]).
        box: the control box's (position, orientation, linear, angular velocity), or None.
        motor: the velocity commanded to each actuator motor [m/s] (NaN: none yet).
        steps: physics steps from the build to the settled state.
        quiet_since: the step since which the robot has been quiet, or None.
        quiet_contacts: the touching nodes while quiet.
        settled: whether the settle ended settled; face: the face it rests on.
    """

    struts: tuple[tuple[Any, ...], ...]
    box: tuple[Any, ...] | None
    motor: tuple[float, ...]
    steps: int
    quiet_since: int | None
    quiet_contacts: tuple[int, ...] | None
    settled: bool
    face: str


_STRUT_URDF = """<?xml version="1.0"?>
<robot name="strut">
  <link name="node_a">
    <inertial><origin xyz="0 0 0"/><mass value="{m}"/>
      <inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="{r}"/></geometry></collision>
  </link>
  <link name="node_b">
    <inertial><origin xyz="0 0 0"/><mass value="{m}"/>
      <inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="{r}"/></geometry></collision>
  </link>
  <joint name="actuator" type="prismatic">
    <parent link="node_a"/><child link="node_b"/>
    <origin xyz="{l0} 0 0"/><axis xyz="1 0 0"/>
    <limit lower="{lo}" upper="{hi}" effort="{f}" velocity="{v}"/>
  </joint>
</robot>
"""


_HALF_LINK = """  <link name="{name}">
    <inertial><origin xyz="{com} 0 0"/><mass value="{m}"/>
      <inertia ixx="{ia}" iyy="{it}" izz="{it}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="{r}"/></geometry></collision>
  </link>
"""


def strut_urdf(config: SimConfig) -> str:
    """URDF of one actuated strut: two node spheres on a prismatic joint (SI). Under
    ``mass_model`` distributed each link is a half of :func:`tensegrity_sim.mass_model.strut_halves`
    (its inertial frame at the half's centre of mass, on the strut axis; the collision
    sphere stays at the node, the link frame's origin)."""
    m, r = config.node_body_mass, config.node_radius
    if config.mass_model == "distributed":
        head, rest = _STRUT_URDF.split('  <link name="node_a">', 1)
        joint = rest[rest.index("  <joint"):]
        links = "".join(_HALF_LINK.format(name=name, com=h.com, m=h.mass, ia=h.axial,
                                          it=h.transverse, r=r)
                        for name, h in zip(("node_a", "node_b"), config.strut_halves(),
                                           strict=True))
        return (head + links + joint).format(
            l0=ACTUATOR_REST_LENGTH, lo=ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH,
            hi=ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH, f=config.actuator_force,
            v=ACTUATOR_MAX_SPEED)
    return _STRUT_URDF.format(
        m=m, i=0.4 * m * r * r, r=r, l0=ACTUATOR_REST_LENGTH,
        lo=ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH,
        hi=ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH, f=config.actuator_force,
        v=ACTUATOR_MAX_SPEED)


def ground_dynamics(config: SimConfig) -> dict[str, float]:
    """``changeDynamics`` values of the ground plane.

    Bullet combines the two bodies of a contact as mu = mu_a mu_b and
    r_roll = r_a mu_b + r_b mu_a (likewise spinning; btManifoldResult): a ground of
    mu 1 without rolling/spinning resistance makes the *effective* coefficients of a
    node-ground contact exactly the documented node values of :func:`node_dynamics`.
    """
    return {"lateralFriction": 1.0, "rollingFriction": 0.0, "spinningFriction": 0.0,
            "restitution": 1.0}  # Bullet multiplies restitutions too: the node's is effective


def node_dynamics(config: SimConfig) -> dict[str, float]:
    """``changeDynamics`` values of every node sphere (see :func:`ground_dynamics`).

    A soft contact (``contact_stiffness`` > 0) adds Bullet's contact stiffness and
    damping: Bullet combines a contact's two bodies as 1/k = 1/k_a + 1/k_b (the ground
    keeps Bullet's default, BT_LARGE_FLOAT >= 1e18 N/m: k is the node's) and
    c = c_a + c_b (the ground's default 0.1 N s/m is subtracted from the node's, down to
    0), and turns them into the contact's ERP and CFM, an implicit spring-damper."""
    out = {"lateralFriction": config.friction, "rollingFriction": config.rolling_friction,
           "spinningFriction": config.spinning_friction, "restitution": config.restitution,
           "linearDamping": 0.0, "angularDamping": 0.0, "jointDamping": 0.0}
    if config.contact_stiffness > 0.0:
        out.update(contactStiffness=config.contact_stiffness,
                   contactDamping=max(0.0, config.contact_damping - BULLET_CONTACT_DAMPING))
    return out


class TensegrityPhysics(Physics):
    """The twin's physics on PyBullet (the default engine). Use as a context manager; it
    owns a PyBullet client.

    >>> with TensegrityPhysics(SimConfig()) as sim:   # doctest: +SKIP
    ...     sim.reset("TC-6"); sim.settle()
    """

    ENGINE = "pybullet"

    def __init__(self, config: SimConfig | None = None, *, gui: bool = False,
                 ground: bool = True):
        self._init_common(config)
        self._ground = ground
        self._client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self._client < 0:
            raise PhysicsError("could not start a PyBullet client")
        self._tmp = tempfile.TemporaryDirectory(prefix="tensegrity_sim_")
        desc = self._desc
        self._rope_nodes, self._rope_corners, self._corners = self._rope_layout()
        # cable incidence over X = [12 nodes; 8 box corners]: row = -1 at i, +1 at j,
        # so C @ X is the cable vector i -> j and -C^T (T u) the forces on the points
        pairs = list(desc.tendons) + [(int(n), N_NODES + int(k)) for n, k in
                                      zip(self._rope_nodes, self._rope_corners, strict=True)]
        self._Cfull = np.zeros((len(pairs), N_NODES + len(self._corners)))
        for r, (i, j) in enumerate(pairs):
            self._Cfull[r, i], self._Cfull[r, j] = -1.0, 1.0
        self._last_vcmd = np.full(N_STRUTS, np.nan)
        self._builds = 0
        self.reset(self.config.start_face)

    # ---- context manager ---------------------------------------------------------------
    def close(self) -> None:
        if self._client is not None and self._client >= 0:
            try:
                pb.disconnect(self._client)
            except pb.error:  # pragma: no cover - already gone
                pass
            self._client = None
            self._tmp.cleanup()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at interpreter exit anything may be gone
            pass

    # ---- building ------------------------------------------------------------------------
    def _build(self, rotation: np.ndarray, offset: np.ndarray, nodes_ref: np.ndarray) -> None:
        c = self.config
        cid = self._client
        pb.resetSimulation(physicsClientId=cid)
        # frictionERP = 0: static-friction anchors are not pulled back by position
        # correction, which otherwise injects velocity into the actuator joints on a
        # slope.
        self._dt = c.step_size  # fixed with the world: a reconfigure acts at the next reset
        self._total_mass = c.total_mass
        pb.setPhysicsEngineParameter(fixedTimeStep=self._dt,
                                     numSolverIterations=SOLVER_ITERATIONS, frictionERP=0.0,
                                     numSubSteps=0, physicsClientId=cid)
        g = c.gravity_vector if self._ground else (0.0, 0.0, 0.0)
        pb.setGravity(*g, physicsClientId=cid)
        self._gravity = np.array(c.gravity_vector)  # the slope of this world
        self._plane = None
        if self._ground:
            shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
            self._plane = pb.createMultiBody(0, shape, physicsClientId=cid)
            pb.changeDynamics(self._plane, -1, **ground_dynamics(c), physicsClientId=cid)
            pb.setCollisionFilterGroupMask(self._plane, -1, _GROUP_GROUND, _GROUP_ROBOT,
                                           physicsClientId=cid)
        m = c.node_body_mass
        self._distributed = c.mass_model == "distributed"
        expect = (m, m)
        if self._distributed:
            halves = c.strut_halves()
            expect = (halves[0].mass, halves[1].mass)
            # per node (a, b of each strut): mass, COM offset along the strut from the
            # node, transverse and axial inertia about the COM
            self._half = np.array([[h.mass, h.com, h.transverse, h.axial] for h in halves] * N_STRUTS)
        urdf = strut_urdf(c)
        # PyBullet caches a URDF by its path: a new file for every build, or a reused twin
        # keeps the masses of its first build.
        self._builds += 1
        path = os.path.join(self._tmp.name, f"strut_{self._builds}.urdf")
        with open(path, "w") as fh:
            fh.write(urdf)
        self._struts = []
        # stroke_end uncertain: each actuator's joint limits are its own scaled stroke
        uncertain_ends = c.stroke_end == "uncertain"
        lows, highs = c.stroke
        for s, (a, b) in enumerate(self._desc.struts):
            pa, pbp = nodes_ref[a], nodes_ref[b]
            axis = (pbp - pa) / np.linalg.norm(pbp - pa)
            rot = rotation_between(np.array([1.0, 0, 0]), rotation @ axis)
            body = pb.loadURDF(path, basePosition=(rotation @ pa + offset).tolist(),
                               baseOrientation=quat_from_matrix(rot),
                               flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
            for link, want in zip((-1, 0), expect, strict=True):
                got = pb.getDynamicsInfo(body, link, physicsClientId=cid)[0]
                if abs(got - want) > 1e-12 * max(1.0, want):
                    raise PhysicsError(f"PyBullet built a node of {got} kg, expected {want} kg")
            length = float(np.linalg.norm(pbp - pa))
            pb.resetJointState(body, 0, length - ACTUATOR_REST_LENGTH, 0.0, physicsClientId=cid)
            if uncertain_ends:
                pb.changeDynamics(body, 0, jointLowerLimit=lows[s] - ACTUATOR_REST_LENGTH,
                                  jointUpperLimit=highs[s] - ACTUATOR_REST_LENGTH,
                                  physicsClientId=cid)
            for link in (-1, 0):
                pb.changeDynamics(body, link, **node_dynamics(c), physicsClientId=cid)
                pb.setCollisionFilterGroupMask(body, link, _GROUP_ROBOT, _GROUP_GROUND,
                                               physicsClientId=cid)
            self._struts.append(body)
        self._box = None
        if c.payload_mode == "body":
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(BOX_SIZE / 2).tolist(),
                                            physicsClientId=cid)
            self._box = pb.createMultiBody(c.payload_mass, shape, basePosition=offset.tolist(),
                                           baseOrientation=quat_from_matrix(rotation),
                                           physicsClientId=cid)
            pb.changeDynamics(self._box, -1, linearDamping=0.0, angularDamping=0.0,
                              lateralFriction=c.friction, physicsClientId=cid)
            pb.setCollisionFilterGroupMask(self._box, -1, _GROUP_ROBOT, _GROUP_GROUND,
                                           physicsClientId=cid)
        # servo updates per physics step, as an exact ratio (dt / period, e.g. 4/10)
        ratio = (Fraction(self.dt).limit_denominator(10**9)
                 / Fraction(SERVO_PERIOD).limit_denominator(10**6))
        self._servo_num, self._servo_den = ratio.numerator, ratio.denominator
        self._k = c.tendon_stiffness
        self._c = c.cable_damping
        n_ropes = len(self._rope_nodes) if self._box is not None else 0
        self._C = self._Cfull if self._box is not None else self._Cfull[:N_TENDONS, :N_NODES].copy()
        self._CT = -self._C.T.copy()
        self._X = np.zeros((self._C.shape[1], 6))
        self._cable_L0 = np.concatenate((np.full(N_TENDONS, c.tendon_rest_length),
                                         np.full(n_ropes, c.rope_rest_length)))
        self._masses = np.full(N_NODES, m) if not self._distributed else self._half[:, 0].copy()
        self._last_vcmd[:] = np.nan
        self._steps = 0  # physics steps since this build (servo timing counts steps)
        self._read_state()

    # ---- state ----------------------------------------------------------------------------
    def _read_state(self) -> None:
        """Positions and velocities of the 12 nodes (and the box) from PyBullet.

        The hot path of a step: PyBullet's functions are called with positional
        arguments (parsing keywords costs more than the query itself)."""
        cid = self._client
        # one (position, velocity, angular velocity) row per node: one array call
        rows: list[tuple[float, ...]] = []
        base_pos, base_vel = pb.getBasePositionAndOrientation, pb.getBaseVelocity
        link_state = pb.getLinkState
        append = rows.append
        if self._distributed:
            self._read_distributed()
        else:
            for body in self._struts:
                v, w = base_vel(body, cid)
                ls = link_state(body, 0, 1, 1, cid)
                append(base_pos(body, cid)[0] + v + w)
                append(ls[0] + ls[6] + ls[7])
            A = np.array(rows)
            self._A = A
            self.P, self.V, self.W = A[:, 0:3], A[:, 3:6], A[:, 6:9]
        if self._box is not None:
            bpos, born = base_pos(self._box, cid)
            bv, bw = base_vel(self._box, cid)
            B = np.array((bpos, bv, bw))
            self.box_pos, self.box_vel, self.box_ang = B[0], B[1], B[2]
            self.box_rot = np.array(pb.getMatrixFromQuaternion(born)).reshape(3, 3)

    def _read_distributed(self) -> None:
        """:meth:`_read_state` of ``mass_model`` distributed: PyBullet reports each link's
        centre-of-mass frame, the node is the link frame's origin (the base: its COM pose
        less the inertial offset along the strut; the child: getLinkState's link frame),
        and its velocity is the COM's plus w x (node - COM)."""
        cid = self._client
        rows = []
        for body in self._struts:
            p, q = pb.getBasePositionAndOrientation(body, cid)
            v, w = pb.getBaseVelocity(body, cid)
            ls = pb.getLinkState(body, 0, 1, 1, cid)
            rows.append(p + q + v + w + ls[0] + ls[4] + ls[6] + ls[7])
        R = np.array(rows)
        x, y, z, qw = R[:, 3], R[:, 4], R[:, 5], R[:, 6]
        u = np.stack((1 - 2 * (y * y + z * z), 2 * (x * y + z * qw), 2 * (x * z - y * qw)), axis=1)
        w = R[:, 10:13]
        com_a, v_a = R[:, 0:3], R[:, 7:10]
        node_a = com_a - self._half[0::2, 1:2] * u
        com_b, node_b, v_b = R[:, 13:16], R[:, 16:19], R[:, 19:22]
        A = np.empty((N_NODES, 9))
        A[0::2, 0:3], A[1::2, 0:3] = node_a, node_b
        A[0::2, 3:6] = v_a + np.cross(w, node_a - com_a)
        A[1::2, 3:6] = v_b + np.cross(R[:, 22:25], node_b - com_b)
        A[0::2, 6:9], A[1::2, 6:9] = w, R[:, 22:25]
        self._A = A
        self.P, self.V, self.W = A[:, 0:3], A[:, 3:6], A[:, 6:9]
        self._Pc = np.empty((N_NODES, 3))
        self._Vc = np.empty((N_NODES, 3))
        self._Pc[0::2], self._Pc[1::2] = com_a, com_b
        self._Vc[0::2], self._Vc[1::2] = v_a, v_b
        self._U = np.repeat(u, 2, axis=0)  # each node's strut axis, a -> b

    def _cable_forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cable tensions and the forces they put on the bodies.

        All 48 cables (24 tendons, 24 payload ropes) in one vectorised pass over the
        points X = [12 nodes; 8 box corners] with velocities. Returns (node forces
        (12,3), box force (3,), box torque about its centre (3,), tensions (48,) [N]).
        """
        X = self._X  # [positions | velocities] of the 12 nodes and the 8 box corners
        X[:12] = self._A[:, :6]
        if self._box is not None:
            arm = self._corners @ self.box_rot.T
            wx, wy, wz = self.box_ang
            X[12:, :3] = self.box_pos + arm
            # anchor velocity v + w x arm, as arm @ skew(w)^T
            X[12:, 3:] = self.box_vel + arm @ np.array(((0.0, wz, -wy), (-wz, 0.0, wx),
                                                          (wy, -wx, 0.0)))
        else:
            arm = None
        D = self._C @ X  # cable vectors i -> j and their rates
        d = D[:, :3]
        # numpy's einsum without its Python dispatch (the same C routine it calls)
        L = np.sqrt(einsum("ij,ij->i", d, d))
        u = d / L[:, None]
        L0 = self._cable_L0
        T = self._k * (L - L0) + self._c * einsum("ij,ij->i", D[:, 3:], u)
        # tension only; a slack cable (L <= L0) carries exactly nothing
        T *= L > L0
        np.maximum(T, 0.0, out=T)
        F = self._CT @ (T[:, None] * u)
        if arm is None:
            return F, _ZERO3, _ZERO3, T
        fc = F[12:]
        m = arm.T @ fc  # m[a, b] = sum arm_a f_b
        torque = np.array((m[1, 2] - m[2, 1], m[2, 0] - m[0, 2], m[0, 1] - m[1, 0]))
        return F[:12], fc.sum(axis=0), torque, T

    def _apply(self, F: np.ndarray, box_force: np.ndarray, box_torque: np.ndarray) -> None:
        cid = self._client
        frame = pb.WORLD_FRAME
        force = pb.applyExternalForce  # positional arguments: see _read_state
        Fl, Pl = F.tolist(), self.P.tolist()
        for s, body in enumerate(self._struts):
            force(body, -1, Fl[2 * s], Pl[2 * s], frame, cid)
            force(body, 0, Fl[2 * s + 1], Pl[2 * s + 1], frame, cid)
        if self._box is not None:
            force(self._box, -1, box_force.tolist(), self.box_pos.tolist(), frame, cid)
            pb.applyExternalTorque(self._box, -1, box_torque.tolist(), frame, cid)

    def _drive(self) -> None:
        """Actuator servo: velocity motor towards the target, bounded speed and force.

        Runs at the servo's own period (SERVO_PERIOD), independent of the physics step:
        at the first physics step of each period since the build (counted in whole
        steps, so a reused twin and a fresh one update at the same steps); between
        updates the motor holds its commanded speed."""
        if not self.servo_due(self._steps):
            return
        L = self.actuator_lengths()
        # np.clip's own arithmetic, without its dispatch (the step's hot path)
        v = np.minimum(np.maximum(ACTUATOR_KP * (self._targets - L), -self._speeds), self._speeds)
        changed = ~(np.abs(v - self._last_vcmd) < 1e-7)
        for s in np.flatnonzero(changed):
            pb.setJointMotorControl2(self._struts[s], 0, pb.VELOCITY_CONTROL,
                                     targetVelocity=float(v[s]), force=self.config.actuator_force,
                                     physicsClientId=self._client)
        self._last_vcmd = v

    # ---- public API ---------------------------------------------------------------------
    def _place(self) -> None:
        """Ramp gravity from 0 to full over placement_time (see :meth:`reset`)."""
        g = self._gravity if self._ground else np.zeros(3)
        n = int(round(self.config.placement_time / self.dt))
        cid = self._client
        for k in range(1, n + 1):
            s = k / n
            pb.setGravity(*(g * (s * s * (3.0 - 2.0 * s))).tolist(), physicsClientId=cid)
            self.step(1)
        pb.setGravity(*g.tolist(), physicsClientId=cid)

    def perturb(self, node_velocities: np.ndarray) -> None:
        """Kick the structure: give each strut the rigid-body velocity closest to the
        requested velocities of its two nodes (12 x 3, m/s); the box is left as it is."""
        v = np.asarray(node_velocities, dtype=float).reshape(12, 3)
        cid = self._client
        for s, body in enumerate(self._struts):
            va, vb = v[2 * s], v[2 * s + 1]
            r = self.P[2 * s + 1] - self.P[2 * s]
            u = r / np.linalg.norm(r)
            dv = vb - va
            omega = np.cross(r, dv) / float(r @ r)  # rotation explaining the transverse part
            v_base = va if not self._distributed else va + np.cross(
                omega, self._half[2 * s, 1] * u)  # the base's COM, off node a
            pb.resetBaseVelocity(body, v_base.tolist(), omega.tolist(), physicsClientId=cid)
            q = pb.getJointState(body, 0, physicsClientId=cid)[0]
            pb.resetJointState(body, 0, q, float(dv @ u), physicsClientId=cid)
        self._read_state()
        self._quiet_since = None
        self._quiet_contacts = None

    def _snapshot(self, settled: bool, face: str) -> Placement:
        """The world's dynamic state now, as a :class:`Placement`."""
        cid = self._client
        struts = []
        for body in self._struts:
            p, o = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
            v, w = pb.getBaseVelocity(body, physicsClientId=cid)
            q, qd = pb.getJointState(body, 0, physicsClientId=cid)[:2]
            struts.append((p, o, v, w, q, qd))
        box = None
        if self._box is not None:
            p, o = pb.getBasePositionAndOrientation(self._box, physicsClientId=cid)
            v, w = pb.getBaseVelocity(self._box, physicsClientId=cid)
            box = (p, o, v, w)
        return Placement(tuple(struts), box, tuple(float(v) for v in self._last_vcmd),
                         self._steps, self._quiet_since, self._quiet_contacts, settled, face)

    def _stand(self, s: Placement) -> None:
        """Build a fresh world of the current configuration and put it in state ``s``
        (gravity at full value; contacts are found anew at the next step)."""
        self._build_on_start_face()
        cid = self._client
        g = self._gravity if self._ground else np.zeros(3)
        pb.setGravity(*g.tolist(), physicsClientId=cid)
        for body, (p, o, v, w, q, qd), vcmd in zip(self._struts, s.struts, s.motor, strict=True):
            pb.resetBasePositionAndOrientation(body, p, o, physicsClientId=cid)
            pb.resetBaseVelocity(body, v, w, physicsClientId=cid)
            pb.resetJointState(body, 0, q, qd, physicsClientId=cid)
            if math.isfinite(vcmd):
                pb.setJointMotorControl2(body, 0, pb.VELOCITY_CONTROL, targetVelocity=vcmd,
                                         force=self.config.actuator_force, physicsClientId=cid)
        if s.box is not None and self._box is not None:
            p, o, v, w = s.box
            pb.resetBasePositionAndOrientation(self._box, p, o, physicsClientId=cid)
            pb.resetBaseVelocity(self._box, v, w, physicsClientId=cid)
        self._last_vcmd = np.array(s.motor)
        self._steps = s.steps
        self._quiet_since, self._quiet_contacts = s.quiet_since, s.quiet_contacts
        self._read_state()

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of :attr:`dt` each."""
        cid = self._client
        dt = self.dt
        for _ in range(n):
            F, bf, bt, _ = self._cable_forces()
            self._apply(F, bf, bt)
            self._drive()
            pb.stepSimulation(physicsClientId=cid)
            self._steps += 1
            self.time += dt
            self._read_state()
        self._check_diverged()
        self._update_quiet()

    def _engine_divergence(self) -> str | None:
        """A body at Bullet's velocity clamp (BULLET_MAX_VELOCITY, 1 % short of it): the
        box turning or moving, a strut turning about a transverse axis, a node moving.
        A strut's spin about its own axis is left out: it moves no node and nothing in
        the model damps it (it reaches tens of rad/s in ordinary runs)."""
        lim = 0.99 * BULLET_MAX_VELOCITY
        fastest = float(np.abs(self._A[:, 3:9]).max())  # no norm reaches lim below lim / sqrt 3
        if self._box is not None:
            fastest = max(fastest, float(np.abs(self.box_vel).max()),
                          float(np.abs(self.box_ang).max()))
        if fastest < lim / math.sqrt(3.0):
            return None
        if self._box is not None:
            for what, v, unit in (("box turns at", self.box_ang, "rad/s"),
                                  ("box moves at", self.box_vel, "m/s")):
                if float(np.linalg.norm(v)) >= lim:
                    return f"the {what} {float(np.linalg.norm(v)):.4g} {unit}: Bullet's clamp"
        d = self.P[1::2] - self.P[0::2]
        u = d / np.linalg.norm(d, axis=1)[:, None]
        w = self.W[0::2]
        transverse = np.linalg.norm(w - einsum("ij,ij->i", w, u)[:, None] * u, axis=1)
        if float(transverse.max()) >= lim:
            s = int(np.argmax(transverse))
            return (f"strut A{s + 1} turns at {float(transverse[s]):.4g} rad/s: Bullet's clamp "
                    f"({BULLET_MAX_VELOCITY:g})")
        speed = np.sqrt(einsum("ij,ij->i", self.V, self.V))
        if float(speed.max()) >= lim:
            n = int(np.argmax(speed))
            return f"node N{n + 1} moves at {float(speed[n]):.4g} m/s: Bullet's clamp"
        return None

    # ---- observables ---------------------------------------------------------------------
    def actuator_forces(self) -> np.ndarray:
        """Motor force of each actuator [N] (positive pushes the nodes apart)."""
        return np.array([pb.getJointState(b, 0, physicsClientId=self._client)[3]
                         for b in self._struts])

    def tendon_forces(self) -> np.ndarray:
        """Tension of the 24 tendons [N] (in robot_description().tendons order)."""
        return self._cable_forces()[3][:24]

    def rope_forces(self) -> np.ndarray:
        """Tension of the 24 payload ropes [N] (empty in lumped mode)."""
        return self._cable_forces()[3][24:]

    def ground_forces(self) -> np.ndarray:
        """Normal force of the ground on each of the 12 nodes [N] (0 where no contact)."""
        f = np.zeros(12)
        if self._plane is None:
            return f
        for s, body in enumerate(self._struts):
            for cp in pb.getContactPoints(bodyA=self._plane, bodyB=body,
                                          physicsClientId=self._client):
                f[2 * s + (0 if cp[4] == -1 else 1)] += cp[9]
        return f

    def touching_nodes(self) -> tuple[int, ...]:
        """Nodes in contact with (or within CONTACT_TOLERANCE of) the ground."""
        if self._plane is None:
            return ()
        cid = self._client
        body_node = {}
        for s, body in enumerate(self._struts):
            body_node[(body, -1)] = 2 * s
            body_node[(body, 0)] = 2 * s + 1
        out = set()
        for body in self._struts:
            for cp in pb.getClosestPoints(self._plane, body, CONTACT_TOLERANCE,
                                          physicsClientId=cid):
                key = (cp[2], cp[4])
                if key in body_node:
                    out.add(body_node[key])
        return tuple(sorted(out))
