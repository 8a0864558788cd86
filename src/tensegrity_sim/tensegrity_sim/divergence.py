"""What the twin calls diverged, and whether a configuration's cables are stable at its step.

Two questions, both answered from a :class:`~tensegrity_sim.config.SimConfig` alone
(no physics world is built; docs/simulation.md "Divergence: what the twin calls
diverged" has the reasoning and the measurements):

* **Has a run blown up?** (``Physics.divergence``, which ``_check_diverged`` raises.)
  A state is diverged when it is not finite, when the engine says so (MuJoCo resets a
  bad state; a PyBullet body at Bullet's velocity clamp), or when the robot's kinetic
  energy exceeds DIVERGED_MARGIN times what it can supply: its energy scale
  (:func:`energy_scale`: the elastic energy its cables store in the reference shape,
  the work its actuators can do over their whole strokes at their force limit, the
  potential energy of its whole mass falling by its own size) plus its weight times the
  height its centre of mass has fallen since the world was built (down a slope). A
  fixed limit cannot be right for every sample: 10 J is a quarter of the design
  robot's scale and 2 % of the 99 000 N/m robot's, whose ropes store 475 J.
* **Are the explicit cables stable at the step?** (:func:`step_stability`,
  :func:`largest_stable_step`.) Both engines integrate the cables explicitly with
  semi-implicit (symplectic) Euler: PyBullet applies them as external forces computed
  from the state at the start of each step; MuJoCo's ``Euler`` integrator puts its
  tendons' springs and dampers in the passive force, computed from the state at the
  start of the step (it integrates only joint damping implicitly, and the model has
  none). For the linearised robot M x'' + C x' + K x = 0 the step h is stable if and
  only if every eigenvalue of M^-1 (h^2 K + 2 h C) is below 4 (the step's amplification
  matrix reaches the unit circle only at z = -1, where M (z - 1)^2 + h (z - 1) C +
  h^2 z K = 0 gives 4 M = h^2 K + 2 h C); for one undamped spring, omega h < 2, and with
  the cables' damping C = (c/k) K, lambda h (h + 2 c/k) < 4. K is the Hessian of the
  cables' elastic energy at the reference shape (material, geometric and load
  stiffness), through the rigid bodies: each strut with its actuator held (both
  engines' servos hold the slide against a small oscillation: PyBullet's velocity motor
  below its force limit, MuJoCo's equality constraint) and, in the ``body`` payload
  mode, the box on its 24 ropes -- which sets the limit at design (8.2 ms; 17.6 ms
  without it). Measured on both engines: the robot settles at 0.95 x the limit and its
  stiffest mode grows at 1.05 x, for the design, light-node, heavy-node, 99 000 N/m,
  lumped and distributed robots (docs/simulation.md).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.robot import N_NODES, N_STRUTS, robot_description

from .config import SimConfig

#: A run has diverged when its kinetic energy exceeds this many times what the robot can
#: supply (``Physics.divergence``: :func:`energy_scale` plus its weight times the height
#: it has fallen). A robot cannot move with more energy than it stores plus what its
#: actuators and gravity supply; 2 covers every actuator stroking out and back once more
#: at its force limit with all of that work turned into motion. Measured on physical
#: runs: at most 0.70 (the 99 000 N/m robot snapping onto its box, 412 J; docs/simulation.md).
DIVERGED_MARGIN = 2.0
#: :func:`step_stability` reports a step from this fraction of the cables' stability
#: limit on: the linearisation predicts the engines' limit within 5 % (measured: every
#: configuration tried settles at 0.95 x the limit and oscillates at 1.05 x), and a
#: sample at 0.99 x ran its whole trial with its box swinging at 38-76 rad/s.
STABILITY_MARGIN = 0.95
#: Control box size [m] (full lengths along x, y, z of its own frame).
BOX_SIZE = np.array([P.PROTOTYPE[f"box_size_{a}"].value for a in "xyz"])


def rope_layout() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The payload ropes: each node tied to the two box corners nearest to it in the
    reference frame. Returns (rope node indices (24,), rope corner indices (24,), the
    8 box corners (8, 3) [m] in the box frame)."""
    hx, hy, hz = BOX_SIZE / 2
    corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (1, -1) for sy in (1, -1)
                        for sz in (1, -1)])
    nodes, cidx = [], []
    for n, p in enumerate(robot_description().nodes):
        d = np.linalg.norm(corners - p, axis=1)
        for c in np.argsort(d, kind="stable")[:2]:
            nodes.append(n)
            cidx.append(int(c))
    return np.array(nodes), np.array(cidx), corners


@lru_cache(maxsize=1)
def _reference_geometry() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(tendon lengths (24,), rope lengths (24,), rope node indices, largest node
    distance) of the reference shape with the box at its centre [m]."""
    desc = robot_description()
    nodes = np.array(desc.nodes)
    t = np.array(desc.tendons)
    rn, rc, corners = rope_layout()
    tendons = np.linalg.norm(nodes[t[:, 1]] - nodes[t[:, 0]], axis=1)
    ropes = np.linalg.norm(corners[rc] - nodes[rn], axis=1)
    span = float(np.max(np.linalg.norm(nodes[:, None] - nodes[None], axis=2)))
    return tendons, ropes, rn, span


def energy_scale(config: SimConfig) -> float:
    """The robot's own energy scale [J]: what it can turn into motion.

    The sum of: the elastic energy of its 24 tendons (and, payload ``body``, 24 ropes) in
    the reference shape, 1/2 k (L - L0)^2 each where taut; the work its six actuators
    can do over their whole strokes at their force limit, ``actuator_force`` x
    (longest - shortest length) each (``SimConfig.stroke``: the stroke ends scale with
    the factor when ``stroke_end`` is uncertain); and the potential energy of its whole
    mass falling by its largest extent, M g D (D the reference shape's largest node
    distance, 223.6 mm, scaled with the longest stroke, plus a node diameter).

    Design: 4.87 J tendons + 0.59 J ropes + 30.0 J actuators + 1.70 J gravity = 37.2 J.
    """
    tendons, ropes, _, span = _reference_geometry()
    k = config.tendon_stiffness
    elastic = 0.5 * k * float(np.sum(np.maximum(tendons - config.tendon_rest_length, 0.0) ** 2))
    if config.payload_mode == "body":
        elastic += 0.5 * k * float(np.sum(np.maximum(ropes - config.rope_rest_length, 0.0) ** 2))
    lo, hi = config.stroke
    work = config.actuator_force * float(sum(h - low for low, h in zip(lo, hi, strict=True)))
    size = span * max(hi) / P.ACTUATOR_REST_LENGTH + 2.0 * config.node_radius
    gravity = config.total_mass * config.gravity * size
    return elastic + work + gravity


# ---- the explicit cables' stability limit -------------------------------------------------

def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


#: A state of the robot to linearise at: node positions (12, 3) [m], the box's centre [m]
#: and rotation matrix (None: the reference shape, the box at its centre, unturned).
Geometry = tuple[np.ndarray, np.ndarray, np.ndarray]


def _network(config: SimConfig, slide_free: bool, geometry: Geometry | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot linearised at ``geometry`` (default the reference shape): stiffness K,
    damping C and mass M of its cables [SI], in generalised velocities: per strut node
    a's velocity, the strut's angular velocity and (``slide_free``) the actuator's slide
    rate; the box's linear and angular velocity (payload ``body``).

    K is the Hessian of the cables' elastic energy 1/2 k (L - L0)^2 in these coordinates:
    each cable's tangent stiffness k u u^T + (T/L)(I - u u^T) seen through the bodies,
    plus the load stiffness of its tension T acting on a rotating body (the second
    derivative of the attachment points' positions). C is the cables' damping along
    their axes, c u u^T. Gravity's load stiffness (m g times a lever arm, 1e-3 of the
    cables') and the contacts (implicit in both engines) are left out."""
    desc = robot_description()
    box = config.payload_mode == "body"
    rn, rc, corners = rope_layout()
    if geometry is None:
        X, centre, R = np.array(desc.nodes, dtype=float), np.zeros(3), np.eye(3)
    else:
        X, centre, R = (np.asarray(a, dtype=float) for a in geometry)
    corners = corners @ R.T  # the box's corners about its centre, in the world's axes
    n_pts = N_NODES + (len(corners) if box else 0)
    per = 7 if slide_free else 6
    n_q = N_STRUTS * per + (6 if box else 0)
    J = np.zeros((3 * n_pts, n_q))  # point velocities from the generalised ones
    M = np.zeros((n_q, n_q))
    # per point: its body's rotation coordinates, its arm from the body's origin, and
    # (node b of a free slide) the slide coordinate and axis
    rot_of: list[int] = [0] * n_pts
    arm = np.zeros((n_pts, 3))
    slide_of: dict[int, tuple[int, np.ndarray]] = {}
    if config.mass_model == "distributed":
        ha, hb = config.strut_halves()
        halves = ((ha.mass, ha.com, ha.axial, ha.transverse),
                  (hb.mass, hb.com, hb.axial, hb.transverse))
    else:
        m, r = config.node_body_mass, config.node_radius
        halves = ((m, 0.0, 0.4 * m * r * r, 0.4 * m * r * r),) * 2
    eye = np.eye(3)
    for s, (a, b) in enumerate(desc.struts):
        d = X[b] - X[a]
        L = float(np.linalg.norm(d))
        u = d / L
        q = s * per
        uu = np.outer(u, u)
        # node a: v; node b: v + w x (L u) (+ u sdot); the strut turns about node a
        J[3 * a:3 * a + 3, q:q + 3] = eye
        J[3 * b:3 * b + 3, q:q + 3] = eye
        J[3 * b:3 * b + 3, q + 3:q + 6] = -_skew(L * u)
        rot_of[a] = rot_of[b] = q + 3
        arm[b] = L * u
        if slide_free:
            J[3 * b:3 * b + 3, q + 6] = u
            slide_of[b] = (q + 6, u)
        for (mass, com, axial, transverse), origin, slides in ((halves[0], 0.0, False),
                                                               (halves[1], L, True)):
            Jc = np.zeros((3, per))  # the half's COM velocity
            Jc[:, 0:3] = eye
            Jc[:, 3:6] = -_skew((origin + com) * u)
            if slides and slide_free:
                Jc[:, 6] = u
            M[q:q + per, q:q + per] += mass * Jc.T @ Jc
            M[q + 3:q + 6, q + 3:q + 6] += axial * uu + transverse * (eye - uu)
    if box:
        q = N_STRUTS * per
        mb = config.payload_mass
        x, y, z = BOX_SIZE
        M[q:q + 3, q:q + 3] = mb * eye
        M[q + 3:q + 6, q + 3:q + 6] = R @ (mb / 12.0 * np.diag(
            [y * y + z * z, x * x + z * z, x * x + y * y])) @ R.T
        for n, c in enumerate(corners):
            p = N_NODES + n
            J[3 * p:3 * p + 3, q:q + 3] = eye
            J[3 * p:3 * p + 3, q + 3:q + 6] = -_skew(c)
            rot_of[p] = q + 3
            arm[p] = c
    pairs = [(int(i), int(j), config.tendon_rest_length) for i, j in desc.tendons]
    if box:
        pairs += [(int(n), N_NODES + int(c), config.rope_rest_length)
                  for n, c in zip(rn, rc, strict=True)]
    pts = np.vstack([X, corners + centre]) if box else X
    k, damping = config.tendon_stiffness, config.cable_damping
    K = np.zeros((n_q, n_q))
    C = np.zeros((n_q, n_q))
    for i, j, L0 in pairs:
        d = pts[j] - pts[i]
        L = float(np.linalg.norm(d))
        u = d / L
        T = k * (L - L0)
        if T <= 0.0:  # slack in the reference shape: no stiffness
            continue
        G = J[3 * j:3 * j + 3] - J[3 * i:3 * i + 3]  # the cable vector's rate
        uu = np.outer(u, u)
        K += G.T @ (k * uu + (T / L) * (eye - uu)) @ G
        C += damping * G.T @ uu @ G
        # the load stiffness: T u . d2(P_j - P_i)/dq2 (a point at arm r of a turning
        # body: d2P/dth2 is the Hessian of 1/2 th x (th x r); a slide: d2P/dth ds = e x u)
        for p, w in ((j, T * u), (i, -T * u)):
            rq, r = rot_of[p], arm[p]
            K[rq:rq + 3, rq:rq + 3] += 0.5 * (np.outer(w, r) + np.outer(r, w)) - float(w @ r) * eye
            if p in slide_of:
                sq, us = slide_of[p]
                mixed = np.cross(us, w)
                K[rq:rq + 3, sq] += mixed
                K[sq, rq:rq + 3] += mixed
    return 0.5 * (K + K.T), C, M


def _pencil(config: SimConfig, slide_free: bool = False, geometry: Geometry | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """L^-1 K L^-T and L^-1 C L^-T with M = L L^T (:func:`_network`)."""
    K, C, M = _network(config, slide_free, geometry)
    Lc = np.linalg.cholesky(M)

    def scaled(A: np.ndarray) -> np.ndarray:
        B = np.linalg.solve(Lc, np.linalg.solve(Lc, A).T)
        return 0.5 * (B + B.T)

    return scaled(K), scaled(C)


def top_eigenvalue(config: SimConfig, slide_free: bool = False,
                   geometry: Geometry | None = None) -> float:
    """Largest eigenvalue lambda = omega^2 of M^-1 K of the linearised robot
    (:func:`_network`) [1/s^2]."""
    return float(np.linalg.eigvalsh(_pencil(config, slide_free, geometry)[0])[-1])


def _flips(AK: np.ndarray, AC: np.ndarray, h: float) -> bool:
    """Whether the step h is beyond the limit: an eigenvalue of M^-1 (h^2 K + 2 h C)
    at 4 or above (a root z = -1 of M (z - 1)^2 + h (z - 1) C + h^2 z K)."""
    return float(np.linalg.eigvalsh(h * h * AK + 2.0 * h * AC)[-1]) >= 4.0


def largest_stable_step(config: SimConfig, slide_free: bool = False,
                        geometry: Geometry | None = None) -> float:
    """The largest step [s] at which ``config``'s explicit cables are stable on its
    engine (module docstring): the smallest h > 0 at which M^-1 (h^2 K + 2 h C) reaches
    an eigenvalue 4, to 0.1 %. With proportional damping C = (c/k) K that is
    lambda h (h + 2 c/k) = 4 for the top eigenvalue, h = sqrt((c/k)^2 + 4/lambda) - c/k."""
    AK, AC = _pencil(config, slide_free, geometry)
    lam = float(np.linalg.eigvalsh(AK)[-1])
    ck = config.cable_damping / config.tendon_stiffness
    guess = math.sqrt(ck * ck + 4.0 / lam) - ck  # the stiffest mode, fully damped
    lo, hi = 0.25 * guess, 4.0 * guess
    while _flips(AK, AC, lo):
        lo *= 0.5
    while not _flips(AK, AC, hi):
        hi *= 2.0
    while hi / lo > 1.001:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _flips(AK, AC, mid) else (mid, hi)
    return lo


def step_stability(config: SimConfig, step: float | None = None) -> str | None:
    """Whether the twin's explicit cables are stable at its physics step, from the
    configuration alone: no physics world is built (about 12 ms: a 42-coordinate
    symmetric eigenproblem, bisected).

    Args:
        config: the configuration as the twin would run it (SI units: tendon_stiffness
            N/m, equivalent_node_mass kg, time_step s, ...); its ``physics`` names the
            engine, which sets the step (``time_step`` on pybullet, ``mujoco_time_step``
            on mujoco). The limit itself is the same on both (module docstring).
        step: the physics step to judge [s]; default ``config.step_size``, the step the
            twin takes (its largest step divided by the whole number that keeps its
            nodes' cable rate x step <= 1; it does not look at the payload box).

    Returns:
        None when ``step`` is below STABILITY_MARGIN (0.95) x the stability limit
        (:func:`largest_stable_step`, the limit's accuracy); else one line naming the
        parameter values, the step and the limit, e.g. ``"tendon_stiffness 2215 N/m,
        node mass 433.9 g: the 4 ms step is beyond the cables' stability limit 1.82 ms
        on pybullet (omega_max 931 1/s, damping c/k 0.789 ms)"`` (``"within 5 % of the
        cables' stability limit"`` for a step between 0.95 and 1 x the limit).

    At or beyond the limit every disturbance of the stiffest mode grows each step: a
    true numerical blow-up, which the tension-only cables may saturate into a bounded
    oscillation that no energy bound sees (on PyBullet at Bullet's 100 rad/s clamp,
    which the runtime check does see; on MuJoCo the box spun at ~140 rad/s with under
    1 J at 1.05 x the limit). Raises ValueError for a step that is not a positive number.
    """
    h = config.step_size if step is None else float(step)
    if not (h > 0.0 and math.isfinite(h)):
        raise ValueError(f"step must be a positive number of seconds, got {step!r}")
    limit = largest_stable_step(config)
    if h < STABILITY_MARGIN * limit:
        return None
    lam = top_eigenvalue(config)
    ck = config.cable_damping / config.tendon_stiffness
    mass = (f"node mass {config.node_body_mass * 1e3:.4g} g" if config.mass_model == "lumped"
            else f"equivalent node mass {config.equivalent_node_mass * 1e3:.4g} g (distributed)")
    where = "beyond" if h >= limit else f"within {(1.0 - STABILITY_MARGIN) * 100:.0f} % of"
    return (f"tendon_stiffness {config.tendon_stiffness:.6g} N/m, {mass}: the {h * 1e3:.4g} ms "
            f"step is {where} the cables' stability limit {limit * 1e3:.3g} ms on "
            f"{config.physics} (omega_max {math.sqrt(lam):.0f} 1/s, damping c/k "
            f"{ck * 1e3:.3g} ms)")
