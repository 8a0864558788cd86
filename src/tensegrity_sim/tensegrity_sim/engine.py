"""The physics seam: what an engine of the twin is.

Like dm_control's Physics/Task split, an engine reports and knows no task: the
evaluation decides what a success is. :class:`Physics` is the one abstract class every
engine subclasses (the PyBullet twin, :class:`tensegrity_sim.physics.TensegrityPhysics`,
and the MuJoCo model, :class:`tensegrity_sim.mujoco_physics.MuJoCoPhysics`), each named in
:data:`tensegrity_sim.registry.REGISTRY`; :func:`tensegrity_sim.twin.make_twin` is the one
place that builds one from a :class:`SimConfig` (``config.physics`` names the engine).
Nothing outside an engine's module imports its simulator.

:class:`Physics` holds what does not depend on the engine -- the servo law and its
period, placing with the settled-placement cache, the settle rule, every observable
computed from the node states (faces, energies, centroid, travel) -- so the two engines
are judged by the same arithmetic. An engine fills in (its abstract methods) building the
world, stepping, reading the node states, the kick, the force and contact queries.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping

import numpy as np

from tensegrity_msgs_py.imu import sensed_face
from tensegrity_msgs_py.interfaces import FACE_NONE, RobotState
from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MAX_SPEED,
                                           ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, N_NODES, N_STRUTS, robot_description
from tensegrity_msgs_py.symmetry import CANONICAL_FACES, element_mapping

from .config import RESET_SETTLE_TIMEOUT, SimConfig, SimConfigError
# what the twin calls diverged, and the explicit cables' stability limit (re-exported here:
# step_stability is the engine seam's, a campaign asks it before it runs)
from .divergence import (DIVERGED_MARGIN, energy_scale, largest_stable_step,  # noqa: F401
                         rope_layout, step_stability)
from .divergence import BOX_SIZE as BOX_SIZE  # the engines import it from here

#: numpy's einsum without its Python dispatch (the twins' hot path; same results)
try:  # numpy.einsum calls this C routine when optimize is off (its default)
    from numpy._core._multiarray_umath import c_einsum as einsum
except ImportError:  # pragma: no cover - another numpy layout: the public function
    einsum = np.einsum

#: Position gain of the actuator servo [1/s]: speed = clip(KP (L* - L), +-v_max).
ACTUATOR_KP = 20.0
#: Update period of the actuator servo loop [s] (a hobby servo controller runs at 50-100 Hz).
SERVO_PERIOD = 0.01
#: Constraint solver iterations per step (joint motors, limits and contacts).
SOLVER_ITERATIONS = 50
#: Nodes closer than this to the ground (beyond their radius) count as touching [m].
CONTACT_TOLERANCE = 1e-3


class PhysicsError(RuntimeError):
    """The simulation cannot be built or has blown up (every engine raises this one)."""


#: Settled placements a twin keeps (:meth:`TensegrityPhysics.place`): one per start face
#: of the sample being run, and some room for a worker that alternates samples.
PLACEMENT_CACHE = 8


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation matrix taking unit vector a onto unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-12:  # antiparallel: rotate by pi about any axis normal to a
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def placement_rotation(face: str) -> np.ndarray:
    """Rotation from reference to ground frame that puts ``face`` on the ground.

    The canonical faces TC-6 / TO-5 are turned by the smallest rotation taking their
    outward normal to -z; any other face F = g(canonical) is placed as
    ``R_c g^-1`` (mirrored in the xz plane when g is improper), so a gait mapped by g
    meets the same ground and slope as the canonical gait.
    """
    desc = robot_description()
    f = desc.face(face)
    canonical = CANONICAL_FACES[f.kind]
    r_c = rotation_between(np.array(desc.face(canonical).normal), np.array([0.0, 0.0, -1.0]))
    g = element_mapping(canonical, face)
    r = r_c @ g.matrix.T
    if np.linalg.det(r) < 0:
        r = np.diag([1.0, -1.0, 1.0]) @ r
    return r


def quat_from_matrix(m: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) quaternion of a rotation matrix."""
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return (x, y, z, w)


@dataclass(frozen=True)
class Observation:
    """What the twin reports about the robot (SI, ground frame).

    Attributes:
        time: simulated time since the world was built [s].
        face: the face the robot rests on as ``face_sensor`` names it: ``contact`` the
            touching-ground face, or ``"none"`` when the contact estimate and the normal
            estimate disagree or other than three nodes touch; ``imu`` the face the
            robot's accelerometer reads (:meth:`Physics.observe`).
        contact_face: the face whose nodes are exactly the touching nodes, or None.
        normal_face: face whose outward normal is closest to the gravity direction.
        touching: indices of nodes within CONTACT_TOLERANCE of the ground.
        settled: kinetic energy and centroid speed below thresholds for settle_hold.
        kinetic_energy: of all bodies [J]; centroid: mean of the 12 nodes [m];
        centroid_speed [m/s]; travel: centroid distance from its reset position in
        the ground plane [m]; nodes: (12, 3) positions [m].
    """

    time: float
    face: str
    contact_face: str | None
    normal_face: str
    touching: tuple[int, ...]
    settled: bool
    kinetic_energy: float
    centroid: np.ndarray
    centroid_speed: float
    travel: float
    nodes: np.ndarray

    def robot_state(self, with_nodes: bool = True) -> RobotState:
        """The shared-interface view of this observation, stamped with its sim time."""
        return RobotState(face=self.face, settled=self.settled, centroid=tuple(self.centroid),
                          travel=self.travel,
                          nodes=tuple(map(tuple, self.nodes)) if with_nodes else None,
                          source="sim", stamp_ns=int(round(self.time * 1e9)))


class Physics(ABC):
    """One engine of the twin (SI units, ground frame: z up, the ground the plane z = 0,
    the slope as tilted gravity). ``P``/``V``/``W``: (12, 3) node positions [m],
    velocities [m/s] and angular velocities [rad/s] after the last step.

    What every engine shares is implemented here (see the module docstring); what an
    engine provides is abstract, so an engine that lacks a method cannot be built.
    Subclasses set, in their ``__init__``, the attributes the shared code reads and call
    :meth:`_init_common`; ``ENGINE`` is their registry name
    (:data:`tensegrity_sim.registry.REGISTRY`)."""

    ENGINE: ClassVar[str] = ""
    config: SimConfig
    time: float
    P: np.ndarray
    V: np.ndarray
    W: np.ndarray
    box_pos: np.ndarray
    box_rot: np.ndarray
    box_vel: np.ndarray
    box_ang: np.ndarray
    _box: Any
    _dt: float
    _steps: int  # physics steps since the last build (the servo's phase counts them)
    _servo_num: int  # servo updates per physics step, as the exact ratio num / den
    _servo_den: int
    _masses: np.ndarray
    _total_mass: float
    _distributed: bool = False
    _half: np.ndarray
    _Pc: np.ndarray
    _Vc: np.ndarray
    _U: np.ndarray
    _gravity: np.ndarray

    # ---- what an engine provides ----------------------------------------------------------
    @abstractmethod
    def __init__(self, config: SimConfig | None = None, *, gui: bool = False,
                 ground: bool = True) -> None:
        """Build the engine's world for ``config`` (the design's when None), the robot on
        its ``start_face``; ``gui``: a viewer where the engine has one (else PhysicsError);
        ``ground``: without it the robot floats (the statics tests). Calls
        :meth:`_init_common` first."""

    @abstractmethod
    def _build(self, rotation: np.ndarray, offset: np.ndarray, nodes_ref: np.ndarray) -> None:
        """A fresh world: the reference shape ``nodes_ref`` turned by ``rotation`` and
        moved by ``offset`` [m], the servo at rest, ``_steps`` 0, the state read."""

    @abstractmethod
    def _place(self) -> None:
        """Lower the robot: gravity ramped from 0 to full over placement_time."""

    @abstractmethod
    def _snapshot(self, settled: bool, face: str) -> Any:
        """The world's whole dynamic state, to stand it again (:meth:`_stand`)."""

    @abstractmethod
    def _stand(self, s: Any) -> None:
        """A fresh world of the current configuration in the state ``s``."""

    @abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps; raise PhysicsError when the world diverged."""

    @abstractmethod
    def touching_nodes(self) -> tuple[int, ...]:
        """Nodes within CONTACT_TOLERANCE of the ground."""

    @abstractmethod
    def close(self) -> None:
        """Release the engine's world (a closed twin cannot step)."""

    @abstractmethod
    def perturb(self, node_velocities: np.ndarray) -> None:
        """Kick the structure: give each strut the rigid-body velocity closest to the
        requested velocities of its two nodes ((12, 3) [m/s]); the box is left as it is."""

    @abstractmethod
    def actuator_forces(self) -> np.ndarray:
        """Force of each actuator A1..A6 [N] (positive pushes its nodes apart)."""

    @abstractmethod
    def tendon_forces(self) -> np.ndarray:
        """Tension of the 24 tendons [N] (in robot_description().tendons order)."""

    @abstractmethod
    def rope_forces(self) -> np.ndarray:
        """Tension of the 24 payload ropes [N] (empty when the payload is lumped)."""

    @abstractmethod
    def ground_forces(self) -> np.ndarray:
        """Normal force of the ground on each of the 12 nodes [N] (0 where no contact)."""

    def _engine_divergence(self) -> str | None:
        """The engine's own sign that its world is no longer the model (PyBullet: a body
        at its velocity clamp), or None. MuJoCo's (a bad state it reset) is raised by
        its step, before the state is read."""
        return None

    def divergence(self) -> str | None:
        """Why the world has diverged, or None (docs/simulation.md "Divergence: what the
        twin calls diverged"): a state that is not finite; a kinetic energy above
        DIVERGED_MARGIN x what the robot can supply -- its energy scale
        (:func:`tensegrity_sim.divergence.energy_scale`: the cables' elastic energy in
        the reference shape, its actuators' work over their strokes, its weight falling
        by its size) plus its weight times the height its centre of mass has fallen
        since the world was built (down a slope); or the engine's own sign
        (:meth:`_engine_divergence`)."""
        ke = self.kinetic_energy()  # not finite when a velocity is not
        where = float(self.P.sum()) + (float(self.box_pos.sum()) if self._box is not None else 0.0)
        if not (math.isfinite(ke) and math.isfinite(where)):
            return "non-finite node or box state"
        if ke > DIVERGED_MARGIN * self._energy_scale:  # what it has fallen adds to it
            g = self._gravity if getattr(self, "_ground", True) else np.zeros(3)
            fall = max(0.0, float((self.center_of_mass() - self._energy_origin) @ g))  # [J/kg]
            supply = self._energy_scale + self._total_mass * fall
            if ke > DIVERGED_MARGIN * supply:
                return (f"kinetic energy {ke:.3g} J, above {DIVERGED_MARGIN:g} x the "
                        f"{supply:.3g} J the robot can supply: energy scale "
                        f"{self._energy_scale:.3g} J + its weight falling "
                        f"{fall / max(float(np.linalg.norm(g)), 1e-12):.3g} m")
        return self._engine_divergence()

    def _check_diverged(self) -> None:
        """Raise PhysicsError if the world has blown up (:meth:`divergence`): no state of
        it is reported."""
        why = self.divergence()
        if why is not None:
            raise PhysicsError(f"the simulation diverged ({why}; time step {self.dt * 1e3:.4g} ms)")

    def _init_common(self, config: SimConfig | None) -> None:
        self.config = (config or SimConfig()).validated()
        self.time = 0.0
        desc = robot_description()
        self._desc = desc
        self._face_nodes = np.array([f.nodes for f in desc.faces])
        self._targets = np.full(N_STRUTS, ACTUATOR_REST_LENGTH)
        self._speeds = np.full(N_STRUTS, ACTUATOR_MAX_SPEED)
        self._start_centroid = np.zeros(3)
        self._quiet_since: int | None = None  # [steps]
        self._quiet_contacts: tuple[int, ...] | None = None
        self._placements: OrderedDict[tuple[SimConfig, float], Any] = OrderedDict()
        self.placements_reused = 0  # place() calls answered from a settled placement

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- layout ---------------------------------------------------------------------
    def _rope_layout(self):
        """Each node is tied to the two box corners nearest to it (reference frame):
        :func:`tensegrity_sim.divergence.rope_layout`."""
        return rope_layout()

    @property
    def dt(self) -> float:
        """The physics step [s] of the world as built (``config.step_size`` at the last
        reset: time_step, or a whole fraction of it for light nodes on stiff cables). A
        reconfigure takes effect at the next reset, the step included."""
        return self._dt

    def servo_due(self, step: int) -> bool:
        """Whether the servo updates at physics step ``step`` since the build: at step 0
        and at the first step of every later SERVO_PERIOD (exact integer arithmetic)."""
        a, b = self._servo_num, self._servo_den
        return step == 0 or (step * a) // b != ((step - 1) * a) // b

    def reset(self, face: str | None = None) -> None:
        """Rebuild the world with the robot at the reference shape resting on ``face``
        (default: ``config.start_face``) and set it down gently: gravity ramps from 0 to
        its full value over ``config.placement_time`` (smoothstep), as an operator lowers
        the robot onto the ground: a weightless reference shape dropped into full gravity
        sags dynamically and overshoots, and a robot that can stand may fall off its face
        (docs/simulation.md). Time keeps running forward."""
        face = face or self.config.start_face
        self.config = self.config.with_values({"start_face": face})
        self._build_on_start_face()
        self._start_centroid = self.P.mean(axis=0)
        self._quiet_since = None
        self._quiet_contacts = None
        self._place()

    def _build_on_start_face(self) -> None:
        """A fresh world with the robot at the reference shape, its start face's nodes
        on the ground, every actuator at rest length and full speed."""
        rot = placement_rotation(self.config.start_face)
        nodes = self._desc.nodes @ rot.T
        offset = np.array([0.0, 0.0, self.config.node_radius - nodes[:, 2].min()])
        self._targets[:] = ACTUATOR_REST_LENGTH
        self._speeds[:] = ACTUATOR_MAX_SPEED
        self._build(rot, offset, self._desc.nodes)
        # what the divergence check measures the robot's energy against (divergence())
        self._energy_scale = energy_scale(self.config)
        self._energy_origin = self.center_of_mass()

    def place(self, face: str | None = None,
              settle_timeout: float = RESET_SETTLE_TIMEOUT) -> tuple[bool, str]:
        """What ``~/reset`` does: set the robot down on ``face`` (:meth:`reset`), settle
        (at most ``settle_timeout`` s), measure travel from there. Returns (settled, the
        face it rests on). Raises PhysicsError when the twin diverges.

        The settled state is the dynamic equilibrium of this configuration on this face,
        and it is kept (:class:`Placement`, the last PLACEMENT_CACHE configurations): a
        later ``place`` of the same configuration (every parameter equal) on the same
        face rebuilds the world and stands the robot in that state instead of lowering
        and settling it again. Every placement, the first included, ends by standing
        the saved state in a fresh world, so a trial that follows starts from the same
        state whether its placement was computed or reused, on a fresh twin or on one
        that ran anything before; the clock advances by the placement's steps either way.
        """
        face = face or self.config.start_face
        key = (self.config.with_values({"start_face": face}), float(settle_timeout))
        t0 = self.time
        saved = self._placements.get(key)
        if saved is None:
            self.reset(face)
            settled = self.settle(settle_timeout)
            saved = self._snapshot(settled, self.observe().face)
            self._placements[key] = saved
            while len(self._placements) > PLACEMENT_CACHE:
                self._placements.popitem(last=False)
        else:
            self._placements.move_to_end(key)
            self.placements_reused += 1
            self.config = key[0]
        self._stand(saved)
        self.time = t0 + saved.steps * self.dt
        self.mark_origin()  # travel is measured from the settled start pose
        return saved.settled, saved.face

    def mark_origin(self) -> None:
        """Measure travel from the current centroid from now on (e.g. after settling)."""
        self._start_centroid = self.centroid()

    def reconfigure(self, values: Mapping[str, float | str]) -> None:
        """Validate and apply new parameter values; takes effect at the next reset. The
        engine is chosen when the twin is built: another ``physics`` is refused."""
        config = self.config.with_values(values)
        if config.physics != self.config.physics:
            raise SimConfigError(f"physics is chosen at start: this twin runs "
                                 f"{self.config.physics}, not {config.physics}")
        self.config = config

    def set_targets(self, targets: Mapping[str, float],
                    speeds: Mapping[str, float] | None = None) -> np.ndarray:
        """Command target lengths [m] for a subset of A1..A6 at speeds [m/s].

        The actuation factor of each actuator (``config.actuation_factors``: the shared
        one, or its own under ``actuation`` per_actuator) scales its deviation from
        200 mm, modelling the real actuator's length error. ``stroke_end`` clipped: the
        result is limited to 156-256 mm; uncertain: the command is limited to 156-256 mm
        and then scaled, so the stroke ends move with the factor (``config.stroke``).
        Speeds are limited to 14 mm/s. Returns the effective targets of all six actuators.
        """
        factors = self.config.actuation_factors
        uncertain_ends = self.config.stroke_end == "uncertain"
        lo, hi = self.config.stroke
        for name, L in targets.items():
            i = ACTUATOR_NAMES.index(name)
            f, cmd = factors[i], float(L)
            if uncertain_ends:
                cmd = min(ACTUATOR_MAX_LENGTH, max(ACTUATOR_MIN_LENGTH, cmd))
            eff = ACTUATOR_REST_LENGTH + f * (cmd - ACTUATOR_REST_LENGTH)
            self._targets[i] = min(hi[i], max(lo[i], eff))
            v = (speeds or {}).get(name, ACTUATOR_MAX_SPEED)
            self._speeds[i] = min(ACTUATOR_MAX_SPEED, max(0.0, float(v)))
        return self._targets.copy()

    def stop(self) -> None:
        """Hold every actuator where it is (within its stroke)."""
        lo, hi = self.config.stroke
        self._targets[:] = np.clip(self.actuator_lengths(), lo, hi)

    def run(self, duration: float) -> None:
        """Advance by ``duration`` seconds (rounded to whole steps)."""
        self.step(max(0, int(round(duration / self.dt))))

    def settle(self, timeout: float = 10.0, chunk: float = 0.02) -> bool:
        """Step until settled or ``timeout`` seconds pass; returns whether settled."""
        n = max(1, int(round(chunk / self.dt)))
        k0 = self._steps  # counted in steps: the result does not depend on the clock's value
        while (self._steps - k0) * self.dt < timeout - 1e-12:
            self.step(n)
            if self.is_settled():
                return True
        return False

    def actuator_lengths(self) -> np.ndarray:
        d = self.P[1::2] - self.P[0::2]
        return np.sqrt(einsum("ij,ij->i", d, d))

    def actuator_rates(self) -> np.ndarray:
        d = self.P[1::2] - self.P[0::2]
        u = d / np.linalg.norm(d, axis=1)[:, None]
        return np.einsum("ij,ij->i", self.V[1::2] - self.V[0::2], u)

    @property
    def targets(self) -> np.ndarray:
        return self._targets.copy()

    def tendon_lengths(self) -> np.ndarray:
        """Current length of the 24 tendons [m]."""
        t = np.array(self._desc.tendons)
        return np.linalg.norm(self.P[t[:, 1]] - self.P[t[:, 0]], axis=1)

    def _lumped_center_of_mass(self) -> np.ndarray:
        """Centre of mass of nodes and (in body mode) the box [m]."""
        m = self._masses
        total = float(m.sum())
        c = (m[:, None] * self.P).sum(axis=0)
        if self._box is not None:
            c = c + self.config.payload_mass * self.box_pos
            total += self.config.payload_mass
        return c / total

    def _box_inertia(self) -> np.ndarray:
        """Inertia of the box about its centre, in its own frame [kg m^2]."""
        x, y, z = BOX_SIZE
        return self.config.payload_mass / N_NODES * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])

    def _lumped_kinetic_energy(self) -> float:
        """Kinetic energy of all bodies [J]: :meth:`motion_energy` plus the node spheres'
        rotation."""
        m, r = self._masses, self.config.node_radius
        spin = 0.5 * float(np.sum(0.4 * m * r * r * np.einsum("ij,ij->i", self.W, self.W)))
        return self.motion_energy() + spin

    def _lumped_motion_energy(self) -> float:
        """Kinetic energy of the motion that moves the robot [J]: node translations plus
        the box, without the spin of the node spheres.

        A strut spinning about its own axis moves no node (the cables attach on the axis)
        and nothing in the model damps it (on the prototype the tendon attachments on the
        node surfaces would), so a strut set spinning by an impact keeps ~1e-5 J for
        ever while the robot is at rest; "settled" looks at this energy instead.
        """
        ke = 0.5 * float(np.sum(self._masses * np.einsum("ij,ij->i", self.V, self.V)))
        if self._box is not None:  # translation and rotation of the box
            ke += self._box_energy()
        return ke

    def _box_energy(self) -> float:
        """Kinetic energy of the payload box [J] (translation and rotation)."""
        mb, I = self.config.payload_mass, self._box_inertia()
        wb = self.box_rot.T @ self.box_ang
        return 0.5 * mb * float(self.box_vel @ self.box_vel) + 0.5 * float(wb @ I @ wb)

    def _with_box_momentum(self, lin: np.ndarray, ang: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """``lin``, ``ang`` plus the payload box's linear and angular momentum."""
        mb, I = self.config.payload_mass, self._box_inertia()
        Iw = self.box_rot @ I @ self.box_rot.T
        return (lin + mb * self.box_vel,
                ang + np.cross(self.box_pos, mb * self.box_vel) + Iw @ self.box_ang)

    def _lumped_momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear [kg m/s] and angular momentum about the origin [kg m^2/s] of all bodies."""
        m = self._masses[:, None]
        r = self.config.node_radius
        lin = np.sum(m * self.V, axis=0)
        ang = np.sum(np.cross(self.P, m * self.V), axis=0) + np.sum(0.4 * m * r * r * self.W, axis=0)
        if self._box is not None:
            lin, ang = self._with_box_momentum(lin, ang)
        return lin, ang

    # ---- the observables of either mass model ---------------------------------------------
    # mass_model distributed (tensegrity_sim.mass_model): an engine sets ``_distributed``,
    # ``_half`` (per node: its half's mass, COM offset along the strut from the node,
    # transverse and axial inertia about its COM) when it builds, and ``_Pc`` / ``_Vc``
    # (each half's COM position and velocity) and ``_U`` (each node's strut axis, a -> b)
    # when it reads the state; lumped, the node masses are all there is.
    def _inertia_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """mass_model distributed: each link's angular velocity split into its part about
        the strut axis and normal to it (12, 3) each."""
        W, U = self.W, self._U
        axial = einsum("ij,ij->i", W, U)[:, None] * U
        return axial, W - axial

    def center_of_mass(self) -> np.ndarray:
        if not self._distributed:
            return self._lumped_center_of_mass()
        m = self._masses
        c, total = (m[:, None] * self._Pc).sum(axis=0), float(m.sum())
        if self._box is not None:
            c = c + self.config.payload_mass * self.box_pos
            total += self.config.payload_mass
        return c / total

    def motion_energy(self) -> float:
        """Kinetic energy of the motion that moves the robot [J] (see
        :meth:`_lumped_motion_energy`); distributed: each link's COM translation and its
        rotation normal to the strut (the spin about the strut axis moves no node)."""
        if not self._distributed:
            return self._lumped_motion_energy()
        _, perp = self._inertia_terms()
        ke = 0.5 * float(np.sum(self._masses * einsum("ij,ij->i", self._Vc, self._Vc)))
        ke += 0.5 * float(np.sum(self._half[:, 2] * einsum("ij,ij->i", perp, perp)))
        if self._box is not None:  # translation and rotation of the box
            ke += self._box_energy()
        return ke

    def kinetic_energy(self) -> float:
        if not self._distributed:
            return self._lumped_kinetic_energy()
        axial, _ = self._inertia_terms()
        return self.motion_energy() + 0.5 * float(np.sum(self._half[:, 3] * einsum(
            "ij,ij->i", axial, axial)))

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._distributed:
            return self._lumped_momentum()
        m = self._masses[:, None]
        axial, perp = self._inertia_terms()
        lin = np.sum(m * self._Vc, axis=0)
        ang = (np.sum(np.cross(self._Pc, m * self._Vc), axis=0)
               + np.sum(self._half[:, 2:3] * perp + self._half[:, 3:4] * axial, axis=0))
        if self._box is not None:
            lin, ang = self._with_box_momentum(lin, ang)
        return lin, ang

    def centroid(self) -> np.ndarray:
        """Mean of the 12 node positions [m] (the geometric centroid of the tensegrity)."""
        return self.P.mean(axis=0)

    def centroid_speed(self) -> float:
        return float(np.linalg.norm(self.V.mean(axis=0)))

    def travel(self) -> float:
        """Centroid displacement in the ground plane since the last reset [m]."""
        d = self.centroid() - self._start_centroid
        return float(math.hypot(d[0], d[1]))

    def settle_energy(self) -> float:
        """Kinetic-energy bound of "settled" [J]: the whole robot moving rigidly at
        ``settle_speed``, 1/2 M v^2 (2.8e-7 J at design: 565.6 g at 1 mm/s)."""
        return 0.5 * self._total_mass * self.config.settle_speed ** 2

    def _update_quiet(self) -> None:
        quiet = (self.motion_energy() < self.settle_energy()
                 and self.centroid_speed() < self.config.settle_speed)
        touching = self.touching_nodes() if quiet else None
        if not quiet or touching != self._quiet_contacts:
            self._quiet_since = self._steps if quiet else None  # [steps]
            self._quiet_contacts = touching

    def is_settled(self) -> bool:
        """Settled: for at least ``settle_hold`` seconds the set of touching nodes has not
        changed, the motion energy (:meth:`motion_energy`) stayed below
        :meth:`settle_energy` and the centroid speed below ``settle_speed``.

        At 1 mm/s for 1 s no node moves by more than about CONTACT_TOLERANCE, so a tip
        that has started (a node lifting 1 mm) or a node landing restarts the hold: a slow
        tip cannot pass for settled half-way.
        """
        return (self._quiet_since is not None
                and (self._steps - self._quiet_since) * self.dt >= self.config.settle_hold - 1e-9)

    def normal_face(self) -> str:
        """Face whose current outward normal is closest to the gravity direction."""
        P = self.P
        c = P.mean(axis=0)
        tri = P[self._face_nodes]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1)[:, None]
        flip = np.einsum("ij,ij->i", n, tri.mean(axis=1) - c) < 0
        n[flip] *= -1
        g = self._gravity
        if not np.any(g):
            g = np.array([0.0, 0.0, -1.0])
        return self._desc.faces[int(np.argmax(n @ (g / np.linalg.norm(g))))].name

    def observe(self) -> Observation:
        """The robot's observables now (see :class:`Observation`).

        The contact face is the triangle whose three nodes are exactly the nodes that
        touch the ground; with four or more touching nodes no single triangle rests on
        the ground and the face is ``"none"``, as it is when the contact face and the
        normal face disagree. With ``face_sensor`` ``imu`` the face is instead the one the
        robot's accelerometer would name (tensegrity_msgs_py.imu: the body's orientation
        fitted to the nodes, gravity read in it), as the hardware node names it.
        """
        touching = self.touching_nodes()
        tset = set(touching)
        contact = next((f.name for f in self._desc.faces if set(f.nodes) == tset), None)
        normal = self.normal_face()
        if self.config.face_sensor == "imu":
            face = sensed_face(self.P, self.config.gravity_vector)
        else:
            face = contact if contact is not None and contact == normal else FACE_NONE
        return Observation(time=self.time, face=face, contact_face=contact, normal_face=normal,
                           touching=touching, settled=self.is_settled(),
                           kinetic_energy=self.kinetic_energy(), centroid=self.centroid(),
                           centroid_speed=self.centroid_speed(), travel=self.travel(),
                           nodes=self.P.copy())

