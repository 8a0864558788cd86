"""Gait search: evolutionary optimisation of actuations in the twin, as the paper did.

The paper generated its gait library with a genetic algorithm over strut actuations
evaluated by dynamic simulation; we use scipy's ``differential_evolution`` over dL of
A1..A6 within the actuator range, on the twin in-process at design parameters.

Encoding: DE searches all six dL; the ``n`` largest in magnitude are kept and the rest
set to 0 (so a 3-actuator family really uses three actuators).

Objective (minimised):

* the gait must roll from the canonical face (TC-6 or TO-5) onto an adjacent face of the
  other kind at design parameters; if it does not, f = 1 - 0.5 min(1, travel / 7 cm)
  in [0.5, 1] (more centroid travel = closer to rolling, which gives DE a gradient);
* if it does, f = -(successes on K mildly perturbed parameter sets) / K
  + 0.1 x (sum |dL|) / (n x 56 mm), in [-1, 0.1]: robustness margin first, then
  smaller actuation. A perturbed trial succeeds if it ends on the same face.

The perturbed sets are a seeded Latin hypercube of +-10 % on stiffness, prestress, node
mass and actuation factor and +-1 deg on the slope around the design values.
A search is reproducible from its seed (PyBullet DIRECT mode is deterministic; DE runs
with ``updating='deferred'`` so the result does not depend on the number of workers).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.parameters import ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import robot_description

from .gait import ACTUATOR_COUNTS, SCALES, Gait, GaitLibrary, sparsify

CANONICAL = {"TC-TO": "TC-6", "TO-TC": "TO-5"}
BOUNDS = [(ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH, ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH)] * 6
TRAVEL_SCALE = 0.07  #: typical centroid travel of one roll [m]


@dataclass(frozen=True)
class SearchSettings:
    seed: int = 20261212
    maxiter: int = 6
    popsize: int = 4
    perturbations: int = 3
    workers: int = 1


def perturbation_sets(seed: int, k: int) -> list[dict[str, float]]:
    """K mildly perturbed parameter sets around the design values (SI)."""
    if k == 0:
        return []
    design = P.design_values()
    u = qmc.LatinHypercube(d=5, seed=seed).random(k) * 2.0 - 1.0  # in [-1, 1]
    out = []
    for row in u:
        s = dict(design)
        for j, name in enumerate(("tendon_stiffness", "initial_prestress",
                                  "equivalent_node_mass", "actuation_factor")):
            s[name] = design[name] * (1.0 + 0.1 * row[j])
        s["slope"] = design["slope"] + math.radians(1.0) * row[4]
        out.append(s)
    return out


_PHYSICS = {}


def _twin(start_face: str):
    """One twin per worker process, reused across evaluations."""
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    if "twin" not in _PHYSICS:
        _PHYSICS["twin"] = TensegrityPhysics(SimConfig(start_face=start_face))
    return _PHYSICS["twin"]


def run_trial(gait: Gait, params: dict[str, float] | None = None):
    """Run ``gait`` from its start face on the in-process twin at ``params`` (SI)."""
    from .backend import TwinBackend
    from .executor import GaitExecutor

    ph = _twin(gait.start_face)
    backend = TwinBackend(ph)
    values = dict(P.design_values())
    values.update(params or {})
    values["start_face"] = gait.start_face
    backend.configure(values)
    backend.reset()
    return GaitExecutor(backend).run(gait)


def _rolled_face(gait_type: str, start: str, face: str) -> bool:
    other = "TO" if gait_type == "TC-TO" else "TC"
    return face.startswith(other) and face in robot_description().neighbours(start)


class Objective:
    """Picklable objective for one (gait type, actuator count)."""

    def __init__(self, gait_type: str, n: int, perturbed: Sequence[dict[str, float]]):
        self.gait_type, self.n, self.perturbed = gait_type, n, list(perturbed)
        self.start = CANONICAL[gait_type]

    def evaluate(self, x: np.ndarray) -> tuple[float, str, list[str]]:
        delta = sparsify(list(x), self.n)
        probe = Gait(0, self.start, robot_description().neighbours(self.start)[0], delta)
        r = run_trial(probe)
        if not _rolled_face(self.gait_type, self.start, r.final_face):
            t = 0.0 if math.isnan(r.travel) else r.travel
            return 1.0 - 0.5 * min(1.0, t / TRAVEL_SCALE), r.final_face, []
        target = r.final_face
        gait = Gait(0, self.start, target, delta)
        faces = [run_trial(gait, p).final_face for p in self.perturbed]
        wins = sum(f == target for f in faces)
        size = sum(abs(d) for d in delta) / (self.n * 0.056)
        frac = wins / len(self.perturbed) if self.perturbed else 1.0
        return -frac + 0.1 * size, target, faces

    def __call__(self, x: np.ndarray) -> float:
        return self.evaluate(x)[0]


def differential_search(gait_type: str, n: int, settings: SearchSettings, seed: int):
    """Run DE for one (type, actuator count); returns (scipy result, objective)."""
    obj = Objective(gait_type, n, perturbation_sets(seed, settings.perturbations))
    res = differential_evolution(obj, BOUNDS, seed=seed, maxiter=settings.maxiter,
                                 popsize=settings.popsize, init="latinhypercube", polish=False,
                                 updating="deferred", workers=settings.workers, tol=0.0)
    return res, obj


def search_base_gait(gait_type: str, n: int, settings: SearchSettings, seed: int
                     ) -> tuple[Gait, dict[str, Any]]:
    """Search one base gait; returns it (id 0) and its provenance record."""
    t0 = time.perf_counter()
    res, obj = differential_search(gait_type, n, settings, seed)
    f, face, faces = obj.evaluate(res.x)
    delta = sparsify(list(res.x), n)
    if f >= 0.5:
        raise RuntimeError(f"search for a {n}-actuator {gait_type} gait found no rolling "
                           f"actuation (best objective {f:.3f}); raise maxiter/popsize")
    gait = Gait(0, CANONICAL[gait_type], face, tuple(round(d, 6) for d in delta))
    prov = {"gait_type": gait_type, "n_actuators": n, "seed": seed, "objective": round(f, 6),
            "perturbed_successes": sum(x == face for x in faces), "perturbed_trials": len(faces),
            "nfev": int(res.nfev), "nit": int(res.nit), "wall_s": round(time.perf_counter() - t0, 1)}
    return gait, prov


def build_library(settings: SearchSettings, progress=print) -> GaitLibrary:
    """Search the six base gaits and assemble the 18-gait library."""
    from . import code_version
    from tensegrity_sim.config import SimConfig

    gaits: list[Gait] = []
    records = []
    t0 = time.perf_counter()
    gid = 1
    for ti, gait_type in enumerate(("TC-TO", "TO-TC")):
        for ni, n in enumerate(ACTUATOR_COUNTS):
            seed = settings.seed + 10 * ti + ni
            base, prov = search_base_gait(gait_type, n, settings, seed)
            progress(f"{gait_type} n={n}: {base.start_face} -> {base.expected_face}, "
                     f"dL = {[round(d * 1e3, 1) for d in base.delta]} mm, objective "
                     f"{prov['objective']:.3f} ({prov['nfev']} trials sets, {prov['wall_s']} s)")
            base = Gait(gid, base.start_face, base.expected_face, base.delta, 1.0, gid)
            prov["gait_id"] = gid
            records.append(prov)
            gaits.append(base)
            for k, s in enumerate(SCALES[1:], start=1):
                gaits.append(base.scaled(s, gid + k))
            gid += len(SCALES)
    provenance = {
        "method": "scipy.optimize.differential_evolution over dL of A1..A6 (n largest kept)",
        "objective": "see tensegrity_eval.search docstring",
        "seed": settings.seed, "maxiter": settings.maxiter, "popsize": settings.popsize,
        "perturbations": settings.perturbations, "workers": settings.workers,
        "design_parameters": P.design_values(), "sim_config": SimConfig().as_dict(),
        "code_version": code_version(), "total_wall_s": round(time.perf_counter() - t0, 1),
        "base_gaits": records,
    }
    return GaitLibrary(gaits, provenance)
