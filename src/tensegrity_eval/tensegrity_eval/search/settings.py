"""The gait search's settings (:class:`SearchSettings`, every field checked before a trial
runs), its necessity rules (:data:`RULES`) and the constants of its encoding and tie-breaks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH, ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import robot_description
from tensegrity_msgs_py.symmetry import CANONICAL_FACES
from tensegrity_sim.registry import DEFAULT_ENGINE, ENGINE_NAMES

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.campaigns.loading import gait_executor_settings
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.trial.gait import ACTUATOR_COUNTS, SCALES


#: The rules every used actuator of a finalist must satisfy, by name (SearchSettings.rule;
#: each is an arm of the F1 experiment, searched into its own library; docs/gaits.md says
#: what each means physically).
RULES = {
    "none": "no rule: every candidate that rolls onto its target at the design point "
            "competes (an n-actuator gait may be an (n-1)-actuator one plus an actuator "
            "that changes nothing)",
    "outcome": "leaving any one used actuator out changes the outcome (onto the target or "
               "not) of at least outcome_k of the search samples, either way",
    "loss": "leaving any one used actuator out costs at least outcome_k of the search "
            "samples' rolls onto the target, net (lost minus gained): every actuator earns "
            "its place under the uncertainty (an actuator whose removal helps does not)",
    "design": "at the design point, leaving any one used actuator out stops the roll onto "
              "the target or costs >= NECESSITY_MARGIN of margin",
}

#: The rules judged on the search samples' outcomes with the full set's probes (their k:
#: SearchSettings.outcome_k): ``outcome`` counts a change either way, ``loss`` the net loss.
OUTCOME_RULES = ("outcome", "loss")


#: Gait type -> the canonical face its gaits start from (symmetry.CANONICAL_FACES).
CANONICAL = {f"{k}-{'TO' if k == 'TC' else 'TC'}": f for k, f in CANONICAL_FACES.items()}


#: Smallest |dL| of a used actuator in a base gait [m]: 10 mm at the smallest scale.
MIN_ACTUATION = 0.010 / min(SCALES)


DL_MIN = ACTUATOR_MIN_LENGTH - ACTUATOR_REST_LENGTH  #: -44 mm


DL_MAX = ACTUATOR_MAX_LENGTH - ACTUATOR_REST_LENGTH  #: +56 mm


#: An actuator matters if leaving it out costs at least this design-point margin (1).
NECESSITY_MARGIN = 0.05


#: The stress tie-breaker: this many tied candidates per direction, actuation x scale.
STRESS_TOP = 3


STRESS_SCALE = min(SCALES)


class SearchError(RuntimeError):
    """The search could not do what it was asked; the text says what to change."""


@dataclass(frozen=True)
class SearchSettings:
    """Budget and seeds of a search (see the module docstring)."""

    seed: int = seeds.SEARCH  #: search samples (not the campaign's seeds.CAMPAIGN)
    eval_seed: int = seeds.SEARCH_EVAL  #: independent evaluation samples
    samples: int = 24
    eval_samples: int = 50
    screen: int = 128  #: a power of 2 (scrambled Sobol balance)
    race_cap: int = 27
    rungs: tuple[int, ...] = (3, 8, 24)
    keep: float = 1 / 3
    parents: int = 3
    children: int = 4
    seed_sets: int = 4  #: actuator sets seeded per direction from the COM response
    seed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5)
    sigma: float = 0.006  #: [m]
    workers: int = 2
    #: where the probe trials run, an in-process executor (runtime/executors.py) and so the
    #: pool's mode: local processes, or "dask" (a Dask cluster)
    pool_mode: str = "local"
    scheduler: str | None = None  #: dask: a running scheduler's address (else a LocalCluster)
    physics: str = DEFAULT_ENGINE  #: the twin's physics engine (tensegrity_sim.registry)
    start_faces: tuple[str, ...] = tuple(CANONICAL_FACES.values())  #: TC-6, TO-5
    counts: tuple[int, ...] = ACTUATOR_COUNTS
    #: how the executor runs every probe: the robustness campaign's (the study it serves)
    executor: ExecutorSettings = field(default_factory=gait_executor_settings)
    #: what every used actuator of a finalist must satisfy (:data:`RULES`): an arm of the
    #: experiment, each searched into its own library
    rule: str = "design"
    #: the outcome rules' k: leaving an actuator out changes >= k search samples' outcomes
    #: (``outcome``), or costs >= k of their successes net (``loss``)
    outcome_k: int = 2
    #: the cell's budget: candidates per (start face, target, n) evaluated on every
    #: search sample, each passing the rule (fewer only where fewer exist; logged)
    finalists: int = 4
    #: the most candidates per cell the rule is checked on before the cell is short
    rule_checks: int = 16

    def validated(self) -> "SearchSettings":
        def need(ok, name, msg):
            if not ok:
                raise SearchError(f"search setting '{name}': {msg}")
        need(self.samples >= 1, "samples", "must be >= 1")
        need(self.eval_samples >= 1, "eval_samples", "must be >= 1")
        need(self.seed != self.eval_seed, "eval_seed", "must differ from seed (the "
             "evaluation must not reuse the search samples)")
        need(len(self.rungs) >= 1 and list(self.rungs) == sorted(set(self.rungs))
             and self.rungs[-1] == self.samples, "rungs",
             f"increasing sample counts ending at samples={self.samples}, got {self.rungs}")
        need(self.screen >= 1 and self.race_cap >= 1, "screen", "must be >= 1")
        need(0 < self.keep <= 1, "keep", "a fraction in (0, 1]")
        need(self.workers >= 1, "workers", "must be >= 1")
        need(self.sigma > 0, "sigma", "must be > 0")
        need(self.rule in RULES, "rule", f"one of {', '.join(RULES)}")
        need(self.rule not in OUTCOME_RULES or 1 <= self.outcome_k <= self.samples,
             "outcome_k",
             f"a count of search samples, 1..{self.samples}")
        need(self.finalists >= 1, "finalists", "must be >= 1")
        need(self.rule_checks >= self.finalists, "rule_checks", "must be >= finalists")
        need(self.physics in ENGINE_NAMES, "physics", f"one of {', '.join(ENGINE_NAMES)}")
        desc = robot_description()
        for f in self.start_faces:
            desc.face(f)
        for n in self.counts:
            need(1 <= n <= 6, "counts", f"actuator counts lie in 1..6, got {n}")
        return self
