"""The twin's mass model (issue 24, item 4): ``lumped`` (the paper's equivalent node
masses, today's twin, bit for bit) or ``distributed`` (each strut's mass on the
actuator's body, rigid with node a, and its rod, rigid with node b: docs/simulation.md
"Mass model").

What the distributed model changes is measured from PyBullet's own dynamics: the
strut's rotational inertia (a couple's angular acceleration), its centre of mass as it
extends, the settled robot's centre of mass; what it keeps is the robot's mass.
"""
from __future__ import annotations

import hashlib
import math
import os
import tempfile

import numpy as np
import pytest

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH,
                                           ACTUATOR_REST_LENGTH, PROTOTYPE)
from tensegrity_sim import mass_model as M
from tensegrity_sim._pybullet import pb
from tensegrity_sim.config import SimConfig, SimConfigError
from tensegrity_sim.twin import make_twin
from tensegrity_sim.physics import TensegrityPhysics, strut_urdf

DISTRIBUTED = SimConfig(mass_model="distributed")


def _trajectory_digest(config: SimConfig) -> str:
    h = hashlib.sha256()
    with make_twin(config) as ph:
        ph.place("TC-6")
        h.update(ph.P.tobytes())
        ph.set_targets({"A1": 0.25, "A4": 0.16})
        for _ in range(30):
            ph.run(0.1)
            h.update(ph.P.tobytes())
            h.update(ph.V.tobytes())
    return h.hexdigest()


def blas_kernel() -> str:
    """The kernel numpy's OpenBLAS runs on this machine (threadpoolctl's 'architecture',
    e.g. Haswell, SkylakeX): it sets the last bits of the cable forces PyBullet is given,
    so a PyBullet trajectory's digest is recorded per kernel (MuJoCo's cables are its
    own: one digest)."""
    from threadpoolctl import threadpool_info

    return next((i.get("architecture") or "?" for i in threadpool_info()
                 if i.get("internal_api") == "openblas"), "?")


#: node positions and velocities of the code before the option existed (commit c7bcc48,
#: this platform's pinned pybullet and mujoco), every 0.1 s of a placement and 3 s of two
#: actuators moving; PyBullet's by BLAS kernel (SkylakeX recorded at this commit's
#: parent's physics, which gives Haswell's recorded digests under OPENBLAS_CORETYPE=Haswell)
DESIGN_DIGESTS = {"Haswell": "f5b717972f9995b98361fc32ea35e314482c33e03f0af710029e561e7406bd1d",
                  "SkylakeX": "35bb9c51e208c91a35e1728561ab1716e9fa9d54cd80497cbf11610357cf9b94"}
MUJOCO_DIGEST = {"*": "ccbcf124f3bae0be6f07544d170bc814f3dd8cdcf183a63572defc170cd2b76a"}


@pytest.mark.parametrize("values, digests", [
    ({}, DESIGN_DIGESTS),
    ({"mass_model": "lumped"}, DESIGN_DIGESTS),
    # rigid contact (contact_stiffness 0, tests/test_contact_softness.py) is today's too
    ({"mass_model": "lumped", "contact_stiffness": 0.0, "contact_damping_ratio": 3.0},
     DESIGN_DIGESTS),
    ({"payload_mode": "lumped", "slope": 0.1},
     {"Haswell": "62a444de8e76dc106bc73f98ea3ec6ebf5ecf4fc9c38691540ae2ad73c308a90",
      "SkylakeX": "032af72dd0fd4c2a1d6fa30d72e61e10daf5cd4ddc905192eeb1813f2663ab49"}),
    ({"physics": "mujoco"}, MUJOCO_DIGEST),
    ({"physics": "mujoco", "mass_model": "lumped"}, MUJOCO_DIGEST),
])
def test_the_lumped_mass_model_is_todays_twin_bit_for_bit(values, digests):
    kernel = blas_kernel()
    want = digests.get("*", digests.get(kernel))
    if want is None:  # the same-run comparison below still holds on this kernel
        pytest.skip(f"no PyBullet digest recorded for the BLAS kernel {kernel!r}")
    assert _trajectory_digest(SimConfig(**values)) == want, f"BLAS kernel {kernel}"


def test_the_lumped_options_give_the_default_trajectory_on_any_blas_kernel():
    """The options that are today's twin give its trajectory bit for bit, whatever
    kernel numpy runs (compared in one run, not against a recorded digest)."""
    default = _trajectory_digest(SimConfig())
    assert _trajectory_digest(SimConfig(mass_model="lumped")) == default
    assert _trajectory_digest(SimConfig(mass_model="lumped", contact_stiffness=0.0,
                                        contact_damping_ratio=3.0)) == default


def test_the_distributed_layout_accounts_for_every_gram_of_the_strut_assembly():
    a, b = M.strut_halves(SimConfig().equivalent_node_mass, 0.010)
    # 56 g actuator + 2 x 4 g nodes + 1 g unaccounted (65 g weighed) + 4 tendon halves
    assert a.mass + b.mass == pytest.approx(0.069, abs=1e-12)
    assert a.mass - b.mass == pytest.approx(PROTOTYPE["actuator_mass"].value
                                            * (2 * M.BODY_MASS_FRACTION - 1), abs=1e-12)
    assert M.node_point_mass_design() == pytest.approx(0.004 + 4 * 0.001 / 2 + 0.001 / 2)


def _bodies_mass(ph: TensegrityPhysics) -> float:
    cid = ph._client
    total = 0.0
    for body in range(pb.getNumBodies(physicsClientId=cid)):
        uid = pb.getBodyUniqueId(body, physicsClientId=cid)
        for link in range(-1, pb.getNumJoints(uid, physicsClientId=cid)):
            total += pb.getDynamicsInfo(uid, link, physicsClientId=cid)[0]
    return total


@pytest.mark.parametrize("values", [{}, {"payload_mode": "lumped"},
                                    {"equivalent_node_mass": 0.021}])
def test_the_robot_weighs_the_same_in_either_mass_model(values):
    masses = []
    for model in M.MASS_MODELS:
        with TensegrityPhysics(SimConfig(mass_model=model, **values), ground=False) as ph:
            masses.append(_bodies_mass(ph))
    assert masses[1] == pytest.approx(masses[0], rel=1e-12)
    assert masses[0] == pytest.approx(SimConfig(**values).total_mass, rel=1e-12)


class _Strut:
    """One strut URDF in a bare PyBullet world without gravity, at ``length``."""

    def __init__(self, config: SimConfig, length: float):
        self.cid = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, 0, physicsClientId=self.cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=0.001, physicsClientId=self.cid)
        self.dir = tempfile.TemporaryDirectory()
        path = os.path.join(self.dir.name, "strut.urdf")
        with open(path, "w") as fh:
            fh.write(strut_urdf(config))
        self.body = pb.loadURDF(path, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.cid)
        pb.resetJointState(self.body, 0, length - ACTUATOR_REST_LENGTH, 0.0,
                           physicsClientId=self.cid)
        self.length = length

    def close(self) -> None:
        pb.disconnect(self.cid)
        self.dir.cleanup()

    def com(self) -> float:
        """The strut's centre of mass from node a along it, from PyBullet's link COMs [m]."""
        c, b = self.cid, self.body
        ma, mb = (pb.getDynamicsInfo(b, k, physicsClientId=c)[0] for k in (-1, 0))
        pa = np.array(pb.getBasePositionAndOrientation(b, physicsClientId=c)[0])
        pl = np.array(pb.getLinkState(b, 0, computeForwardKinematics=1, physicsClientId=c)[0])
        node_a = np.zeros(3)  # loadURDF puts the base's link frame (node a) at the origin
        return float(((ma * pa + mb * pl) / (ma + mb) - node_a)[0])

    def inertia(self, force: float = 0.01) -> float:
        """Transverse moment of inertia about the COM, measured: a couple of two forces
        +-``force`` normal to the strut at its nodes, one step of dt from rest; I = tau dt / w."""
        c, b = self.cid, self.body
        pb.applyExternalForce(b, -1, (0, force, 0), (0, 0, 0), pb.WORLD_FRAME, physicsClientId=c)
        pb.applyExternalForce(b, 0, (0, -force, 0), (self.length, 0, 0), pb.WORLD_FRAME,
                              physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
        w = pb.getBaseVelocity(b, physicsClientId=c)[1]
        return force * self.length * 0.001 / abs(w[2])


@pytest.mark.parametrize("length", [ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH, ACTUATOR_MAX_LENGTH])
def test_a_distributed_struts_rotational_inertia_is_that_of_its_cylinders(length):
    lumped, dist = SimConfig(), DISTRIBUTED
    measured = []
    for config in (lumped, dist):
        s = _Strut(config, length)
        try:
            measured.append(s.inertia())
        finally:
            s.close()
    want_lumped = M.lumped_inertia(lumped.node_body_mass, lumped.node_radius, length)
    want_dist = M.strut_inertia(dist.strut_halves(), length)
    assert measured[0] == pytest.approx(want_lumped, rel=1e-3)
    assert measured[1] == pytest.approx(want_dist, rel=1e-3)
    # the lumped model's two end masses: 2.4-2.7 x the inertia of the real strut
    assert measured[0] / measured[1] == pytest.approx(want_lumped / want_dist, rel=2e-3)
    assert 2.4 < measured[0] / measured[1] < 2.7


@pytest.mark.parametrize("link", [-1, 0])
def test_a_force_at_a_distributed_node_turns_the_strut_about_its_centre_of_mass(link):
    """A cable pulls at the node point: PyBullet turns the strut by (node - COM) x F / I,
    the lever arm from the half's offset centre of mass, not from the node."""
    length, force, dt = ACTUATOR_REST_LENGTH, 0.01, 0.001
    s = _Strut(DISTRIBUTED, length)
    try:
        node = (0.0, 0.0, 0.0) if link == -1 else (length, 0.0, 0.0)
        pb.applyExternalForce(s.body, link, (0, force, 0), node, pb.WORLD_FRAME,
                              physicsClientId=s.cid)
        pb.stepSimulation(physicsClientId=s.cid)
        w = pb.getBaseVelocity(s.body, physicsClientId=s.cid)[1][2]
    finally:
        s.close()
    halves = DISTRIBUTED.strut_halves()
    arm = node[0] - M.strut_com(halves, length)
    assert w == pytest.approx(arm * force * dt / M.strut_inertia(halves, length), rel=1e-6)


def test_a_distributed_struts_centre_of_mass_moves_towards_its_body_as_it_extends():
    coms = {}
    for config in (SimConfig(), DISTRIBUTED):
        for L in (ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH):
            s = _Strut(config, L)
            try:
                coms[config.mass_model, L] = s.com()
            finally:
                s.close()
    lo, hi = ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH
    # lumped: always the middle of the strut
    assert coms["lumped", lo] == pytest.approx(lo / 2, abs=1e-9)
    assert coms["lumped", hi] == pytest.approx(hi / 2, abs=1e-9)
    halves = DISTRIBUTED.strut_halves()
    for L in (lo, hi):
        assert coms["distributed", L] == pytest.approx(M.strut_com(halves, L), abs=1e-9)
    # the rod (14.5 of 69 g) slides 100 mm out: the COM moves 21 mm, not the lumped 50 mm
    assert coms["distributed", hi] - coms["distributed", lo] == pytest.approx(
        halves[1].mass / (halves[0].mass + halves[1].mass) * (hi - lo), abs=1e-9)
    assert coms["distributed", lo] / lo > 0.47 and coms["distributed", hi] / hi < 0.38


def _settled(config: SimConfig):
    ph = TensegrityPhysics(config.with_values({"slope": 0.0}))
    settled, face = ph.place("TC-6")
    assert settled and face == "TC-6"
    return ph


def test_the_settled_robots_centre_of_mass_differs_between_the_mass_models():
    lumped, dist = _settled(SimConfig()), _settled(DISTRIBUTED)
    try:
        com_l, com_d = lumped.center_of_mass(), dist.center_of_mass()
        # the distributed COM is PyBullet's: the mass-weighted link centres of mass
        cid, total, c = dist._client, 0.0, np.zeros(3)
        for body in dist._struts:
            for link in (-1, 0):
                m = pb.getDynamicsInfo(body, link, physicsClientId=cid)[0]
                p = (pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0] if link < 0
                     else pb.getLinkState(body, 0, physicsClientId=cid)[0])
                c += m * np.array(p)
                total += m
        box = dist.config.payload_mass
        assert com_d == pytest.approx((c + box * dist.box_pos) / (total + box), abs=1e-12)
        # the bodies of the actuators sit off the struts' middles: a shift of millimetres
        assert np.linalg.norm(com_d[:2] - com_l[:2]) > 2e-3
        # the nodes are the link frames, not the link COMs: the resting face's three nodes
        # lie on the ground (centre one radius up) in both models
        for ph in (lumped, dist):
            z = ph.P[list(ph.observe().touching), 2]
            assert len(z) == 3 and np.all(np.abs(z - ph.config.node_radius) < 0.3e-3)
    finally:
        lumped.close()
        dist.close()


def test_a_distributed_perturbation_gives_the_nodes_the_requested_rigid_velocity():
    # no box (the payload lumped into the nodes): perturb moves the struts only
    with TensegrityPhysics(DISTRIBUTED.with_values({"payload_mode": "lumped"}),
                           ground=False) as ph:
        v = np.tile([0.01, -0.02, 0.03], (12, 1))
        ph.perturb(v)
        assert ph.V == pytest.approx(v, abs=1e-12)
        lin, _ = ph.momentum()
        assert lin == pytest.approx(ph.config.total_mass * v[0], rel=1e-9)
        assert ph.kinetic_energy() == pytest.approx(
            0.5 * ph.config.total_mass * float(v[0] @ v[0]), rel=1e-9)


@pytest.mark.parametrize("values, match", [
    ({"mass_model": "spread"}, "mass_model"),
    ({"mass_model": 1}, "mass_model"),
])
def test_a_bad_mass_model_is_refused_naming_the_field(values, match):
    with pytest.raises(SimConfigError, match=match):
        SimConfig().with_values(values)


def test_mujocos_distributed_bodies_are_the_strut_halves_and_it_settles_as_pybullet():
    config = DISTRIBUTED.with_values({"slope": 0.0})
    with make_twin(config.with_values({"physics": "mujoco"})) as mj:
        m = mj.model
        halves = config.strut_halves()
        for k, h in enumerate(halves):  # MuJoCo's compiled model: mass, COM, inertia
            b = mj._node_body[k]
            assert m.body_mass[b] == pytest.approx(h.mass, rel=1e-12)
            assert m.body_ipos[b] == pytest.approx([h.com, 0, 0], abs=1e-12)
            assert m.body_inertia[b] == pytest.approx([h.axial, h.transverse, h.transverse],
                                                      rel=1e-9)
        assert float(np.sum(m.body_mass)) == pytest.approx(config.total_mass, rel=1e-12)
        assert mj.place("TC-6") == (True, "TC-6")
        com_mj = mj.center_of_mass()
        # the COM is MuJoCo's: its bodies' mass-weighted inertial frames
        assert com_mj == pytest.approx(
            (m.body_mass[:, None] * mj.data.xipos).sum(axis=0) / m.body_mass.sum(), abs=1e-12)
    pb_twin = _settled(DISTRIBUTED)
    try:
        lumped = _settled(SimConfig())
        # the engines' distributed robots rest within 1.5 mm of each other, 6 mm from lumped
        assert np.linalg.norm(com_mj[:2] - pb_twin.center_of_mass()[:2]) < 1.5e-3
        assert np.linalg.norm(com_mj[:2] - lumped.center_of_mass()[:2]) > 4e-3
        lumped.close()
    finally:
        pb_twin.close()


def test_a_distributed_twin_steps_stably_at_its_step_with_its_lightest_end():
    c = DISTRIBUTED
    m = min(M.end_mass(c.strut_halves(), L) for L in (ACTUATOR_MIN_LENGTH, ACTUATOR_MAX_LENGTH))
    assert m < c.node_body_mass / 2  # a rigid strut's end is lighter than a lumped node
    rate = math.sqrt(6 * c.tendon_stiffness / m)
    assert rate * c.step_size <= 1.0
