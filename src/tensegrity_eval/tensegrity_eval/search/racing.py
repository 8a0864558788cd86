"""Gait search for robustness: racing over the campaign's own uncertainty, per direction.

The paper generated its gaits with a genetic algorithm over strut actuations evaluated
by dynamic simulation. Its table is not available; what matters for a robustness study
is that the search optimises *robustness*, not the nominal roll. An earlier search here
scored 3 mildly perturbed parameter sets: every candidate scored 3/3, the objective
saturated and the search optimised its tie-breaker (a small actuation) -- every gait
ended on the edge of tipping. This search:

* **Objective** -- success rate over ``samples`` (>= 24) parameter samples drawn from
  the campaign's own uncertainty distribution (the robustness config's marginals,
  sampler and correlation) with a seed different from the campaign's; the same samples
  for every candidate (common random numbers). Samples on which the robot cannot stand
  on the start face are dropped first (they say nothing about a gait, exactly as the
  campaign does not count them).
* **Tie-breakers** -- the TO->TC candidates saturate (24 of 24), so what breaks their
  ties decides their gaits. Two keys, in order:

  1. *stress rate*: among the candidates of a direction tied at its best full-set rate,
     the :data:`STRESS_TOP` best by margin are re-run on the same samples with their
     actuation scaled by :data:`STRESS_SCALE` (the study's smallest scale, 0.6: "the
     gait must still roll when the actuators deliver 60 %") and ranked by that rate
     (the others of the tie rank after them);
  2. *margin*, the mean over the samples of a per-trial value in [-1, 1]: for a trial
     that did not roll onto the target, how far the centre of mass (projected along
     gravity onto the ground) got towards the tipping edge -- the edge shared by the
     start and target faces -- as (distance past the edge) / :data:`MARGIN_CAP`, in
     [-1, 0]; for a trial that did, 1 - (the largest actuator excursion from 200 mm
     when the centre of mass crossed the edge) / :data:`STROKE_REF` (56 mm), in [0, 1]:
     a gait that tips early in absolute stroke needs little actuation, whatever it
     commands (a tip during the return phase counts 0). Unlike a fraction of the
     *commanded* stroke, it does not reward commanding the stroke ends, and it does not
     depend on which actuators are used, so a gait and the gait with one actuator left
     out are measured on one scale (the necessity rule).

* **Every used actuator matters, by a rule** (:data:`RULES`, ``SearchSettings.rule``;
  an arm of the F1 experiment, each rule searched into its own library): ``design``
  (:func:`necessity`) -- at the design point, leaving out any one of its actuators
  either stops the roll onto its target or costs at least :data:`NECESSITY_MARGIN` of
  design-point margin (2.8 mm more excursion before the tip), a threshold set above what
  a known-inert actuator costs (the previous library's gait 4 is its gait 1 plus A3 at
  +56 mm: leaving A3 out costs 0.025, 0.539 vs 0.514, and changes no outcome on any of
  the study's 45 samples on either engine); ``outcome`` (:func:`outcome_necessity`) --
  leaving it out changes whether the gait rolls onto its target on at least
  ``outcome_k`` of the search samples, either way; ``loss`` (the same function, net) --
  leaving it out costs at least ``outcome_k`` of those rolls, lost minus gained;
  ``none``. Each actuator count is searched on its
  own (its set and lengths jointly), so nesting is a result, not a construction
  (reported per direction) -- except that from n = 4 on a cell is also seeded with the
  (n-1)-actuator winner plus each unused actuator, so a nested winner may be that seed.
* **Encoding** -- a candidate is a set of ``n`` actuators and their dL, each of
  magnitude >= :data:`MIN_ACTUATION` (so every actuator a gait claims to use moves at
  least 10 mm even in the 0.6-scaled study gait) and within the 156-256 mm stroke.
* **Racing (successive halving), an equal budget per cell** -- from each canonical
  start face and each n, a scrambled Sobol screen of ``screen`` candidates at the design
  point sorts candidates by the face they roll onto (the *direction*; a *cell* is a
  start face, target and n), with per face the COM-seeded actuations and the face's
  (n-1)-actuator winner plus each unused actuator (:func:`nested_candidates`). Each
  cell's candidates are raced (those extensions first, then the seeded, then the screen,
  up to ``race_cap``): all get ``rungs[0]`` samples, the best third (ranked by success
  rate, then margin) the next rung, up to the last but one. A refinement generation then
  perturbs the best ``parents`` (Gaussian, ``sigma`` on their actuators) into
  ``children`` each; children that still reach the face at the design point are raced
  the same way. Then the cell's budget (:func:`select_finalists`): the first
  ``finalists`` of all its candidates (deepest rung first, then by rank) that pass the
  rule run on the full set; the best of them wins.
* **Independent evaluation** -- each winner is re-run on ``eval_samples`` samples of a
  third seed (neither the search's nor the campaign's); the library records that
  success rate and its Wilson 95 % CI, the rolling direction relative to the slope and
  the mean ground displacement.

Every trial starts at sim time 0 on a rebuilt world, so its result is bit-identical to
a fresh twin whatever the worker ran before (tested): a search is reproducible from its
seed on any number of workers. Every evaluated candidate is logged (``search_log``), so
the distribution of objective values at each rung can be inspected for saturation.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.stats import qmc

from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_sim.config import SimConfig

from tensegrity_eval import code_version
from tensegrity_eval.runtime.pool import Pool
from tensegrity_eval.search.encoding import decode, project
from tensegrity_eval.search.library import SearchResult, assemble
from tensegrity_eval.search.seeding import (nested_candidates, quasi_static_response,
                                            seeded_candidates)
from tensegrity_eval.search.settings import (MIN_ACTUATION, NECESSITY_MARGIN,
                                             OUTCOME_RULES, RULES,
                                             STRESS_SCALE, STRESS_TOP, SearchError, SearchSettings)
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.trial.gait import Gait
from tensegrity_eval.trial.probe import (MARGIN_CAP, Probe, edge_push, evaluate, feasible_on,
                                         probe_trial, uncertainty_samples)


@dataclass
class Candidate:
    """One actuation raced towards one target face; probes[k] is its trial on sample k,
    stress[k] the same trial with the actuation x STRESS_SCALE (only for tied leaders);
    ``necessary`` is None until :func:`necessity` has looked at it."""

    key: str
    delta: tuple[float, ...]
    target: str
    origin: str  # "screen" or "child of <key>"
    probes: list[Probe] = field(default_factory=list)
    stress: list[Probe] = field(default_factory=list)
    necessary: bool | None = None
    why: str = ""  # necessity: what leaving each actuator out did

    @property
    def rate(self) -> float:
        return sum(p.success for p in self.probes) / len(self.probes) if self.probes else 0.0

    @property
    def stress_rate(self) -> float:
        """Success rate at STRESS_SCALE; -1 when not stressed (ranks after those that were)."""
        return sum(p.success for p in self.stress) / len(self.stress) if self.stress else -1.0

    @property
    def margin(self) -> float:
        return float(np.mean([p.margin for p in self.probes])) if self.probes else -1.0

    def rank_key(self):
        return (-self.rate, -self.stress_rate, -self.margin, self.key)


def _without(delta: Sequence[float], i: int) -> tuple[float, ...]:
    return tuple(0.0 if k == i else float(d) for k, d in enumerate(delta))


def necessity(pool: Pool, cands: Sequence[Candidate], start: str) -> None:
    """Set ``necessary`` and ``why`` of each candidate (one batch): at the design point,
    the candidate must roll onto its target, and leaving out any one used actuator must
    either not roll onto it or lose at least :data:`NECESSITY_MARGIN` of margin."""
    design = P.design_values()
    todo = [c for c in cands if c.necessary is None]
    tasks, owners = [], []
    for c in todo:
        tasks.append((c.delta, start, c.target, design))
        owners.append((c, -1))
        for i, d in enumerate(c.delta):
            if d != 0.0:
                tasks.append((_without(c.delta, i), start, c.target, design))
                owners.append((c, i))
    full: dict[str, Probe] = {}
    loo: dict[str, list[tuple[int, Probe]]] = {c.key: [] for c in todo}
    for (c, i), pr in zip(owners, pool.map(probe_trial, tasks), strict=True):
        if i < 0:
            full[c.key] = pr
        else:
            loo[c.key].append((i, pr))
    for c in todo:
        f = full[c.key]
        if not f.success:
            c.necessary, c.why = False, f"does not roll onto {c.target} at design ({f.face})"
            continue
        notes, ok = [], True
        for i, pr in loo[c.key]:
            name = ACTUATOR_NAMES[i]
            if not pr.success:
                notes.append(f"{name}: needed ({pr.outcome} without it)")
            elif f.margin - pr.margin >= NECESSITY_MARGIN:
                notes.append(f"{name}: margin {f.margin:.3f} vs {pr.margin:.3f} without it")
            else:
                ok = False
                notes.append(f"{name}: inert (margin {f.margin:.3f} vs {pr.margin:.3f})")
        c.necessary, c.why = ok, "; ".join(notes)


def outcome_necessity(pool: Pool, cands: Sequence[Candidate], start: str,
                      samples: Sequence[Mapping[str, float]], k: int,
                      push: Mapping[str, Sequence[float] | np.ndarray] | None = None,
                      net: bool = False) -> None:
    """Set ``necessary`` and ``why`` of each candidate by the outcome rule: leaving out
    any one used actuator must change whether the gait rolls onto its target on at least
    ``k`` of the search ``samples`` (either way: an actuator whose removal helps matters
    too) -- or, ``net`` (the ``loss`` rule), must cost at least ``k`` of those rolls,
    lost minus gained (an actuator whose removal helps is refused). Each candidate must
    have its probes on every sample. The actuators are left out one per round over all
    candidates at once (one batch), the weakest push across the candidate's edge first
    (``push``: per target, A1..A6); the first one that fails the rule ends that
    candidate's check (the rest are not needed to refuse it)."""
    todo = [c for c in cands if c.necessary is None]
    queue: dict[int, list[int]] = {}
    for c in todo:
        if len(c.probes) < len(samples):
            raise SearchError(f"candidate {c.key} has {len(c.probes)} of {len(samples)} probes")
        gain = push.get(c.target) if push else None
        used = [i for i, d in enumerate(c.delta) if d != 0.0]
        queue[id(c)] = sorted(used, key=lambda i: abs(gain[i])) if gain is not None else used
    notes: dict[int, list[str]] = {id(c): [] for c in todo}
    alive = list(todo)
    while alive:
        tasks, owners = [], []
        for c in alive:
            i = queue[id(c)].pop(0)
            for j, smp in enumerate(samples):
                tasks.append((_without(c.delta, i), start, c.target, smp))
                owners.append((c, i, j))
        flips: dict[int, list[int]] = {}
        for (c, i, j), pr in zip(owners, pool.map(probe_trial, tasks), strict=True):
            lost_gained = flips.setdefault(id(c), [i, 0, 0])
            if c.probes[j].success and not pr.success:
                lost_gained[1] += 1
            elif pr.success and not c.probes[j].success:
                lost_gained[2] += 1
        going = []
        for c in alive:
            i, lost, gained = flips[id(c)]
            what = f"{lost} lost, {gained} gained of {len(samples)} without it"
            if (lost - gained if net else lost + gained) >= k:
                notes[id(c)].append(f"{ACTUATOR_NAMES[i]}: "
                                    + (f"costs {lost - gained} net" if net
                                       else f"changes {lost + gained}") + f" ({what})")
                if queue[id(c)]:
                    going.append(c)
                else:
                    c.necessary, c.why = True, "; ".join(notes[id(c)])
            else:
                rest = " ".join(ACTUATOR_NAMES[x] for x in queue[id(c)])
                notes[id(c)].append(f"{ACTUATOR_NAMES[i]}: "
                                    + ("not needed" if net else "inert")
                                    + f" under uncertainty ({what})"
                                    + (f"; not checked: {rest}" if rest else ""))
                c.necessary, c.why = False, "; ".join(notes[id(c)])
        alive = going


def _run_to(pool: Pool, cands: Sequence[Candidate], k: int, start: str,
            samples: Sequence[Mapping[str, float]]) -> None:
    """Give every candidate its probes on the first ``k`` samples (one batch)."""
    tasks, owners = [], []
    for c in cands:
        for j in range(len(c.probes), k):
            tasks.append((c.delta, start, c.target, samples[j]))
            owners.append(c)
    for c, p in zip(owners, pool.map(probe_trial, tasks), strict=True):
        c.probes.append(p)


def select_finalists(pool: Pool, order: Mapping[str, Sequence[Candidate]], start: str,
                     samples: Sequence[Mapping[str, float]], settings: SearchSettings,
                     log: list[dict], stage: str, n: int,
                     push: Mapping[str, Sequence[float] | np.ndarray] | None = None
                     ) -> dict[str, list[Candidate]]:
    """The cell's budget: per target, the first ``settings.finalists`` candidates of
    ``order`` that pass ``settings.rule`` (:data:`RULES`), each evaluated on every
    search sample, ranked (``push``: the outcome rule's order of the actuators, per
    target, :func:`outcome_necessity`). The rule is checked in that order on at most
    ``settings.rule_checks`` candidates per target, lazily and over all targets at once
    (keeps the pool busy): ``design`` before the full set (it needs only design-point
    trials), ``outcome`` after it (it needs the full set's outcomes)."""
    full = len(samples)
    pending = {f: list(cs) for f, cs in order.items()}
    checked: dict[str, list[Candidate]] = {f: [] for f in order}
    kept: dict[str, list[Candidate]] = {f: [] for f in order}
    cap = settings.rule_checks if settings.rule != "none" else math.inf
    while True:
        batch = []
        for f, cs in pending.items():
            need = min(settings.finalists - len(kept[f]), cap - len(checked[f]))
            if need > 0 and cs:
                take = cs[:int(need)]
                pending[f] = cs[len(take):]
                checked[f] += take
                batch += take
        if not batch:
            break
        if settings.rule == "design":
            necessity(pool, batch, start)
            _run_to(pool, [c for c in batch if c.necessary], full, start, samples)
        else:
            _run_to(pool, batch, full, start, samples)
            if settings.rule in OUTCOME_RULES:
                outcome_necessity(pool, batch, start, samples, settings.outcome_k, push,
                                  net=settings.rule == "loss")
            else:
                for c in batch:
                    c.necessary, c.why = True, "no rule"
        if settings.rule != "none":
            for c in batch:
                log.append(_log_row(stage, "necessity", start, c))
        kept = {f: [c for c in checked[f] if c.necessary][:settings.finalists]
                for f in order}
    for f, cs in kept.items():
        cs.sort(key=Candidate.rank_key)
        for c in cs:
            log.append(_log_row(stage, f"rung{len(settings.rungs) - 1}", start, c))
        log.append({"stage": stage, "rung": "budget", "start_face": start, "target_face": f,
                    "n_actuators": n, "candidate": "",
                    "origin": "", "samples": full, "successes": "", "rate": "",
                    "margin": "", "necessary": "",
                    "note": f"{len(cs)} of {settings.finalists} finalist(s) on all {full} "
                            f"samples (rule {settings.rule}); {len(checked[f])} "
                            + ("taken" if settings.rule == "none" else
                               f"checked by the rule (at most {settings.rule_checks})")
                            + f" of {len(order[f])} raced", "delta_mm": ""})
    return kept


def _log_row(stage: str, rung: str, start: str, c: Candidate) -> dict:
    probes = c.stress if rung == "stress" else c.probes
    wins = sum(p.success for p in probes)
    note = c.why if rung == "necessity" else ""
    return {"stage": stage, "rung": rung, "start_face": start, "target_face": c.target,
            "n_actuators": sum(d != 0 for d in c.delta), "candidate": c.key,
            "origin": c.origin, "samples": len(probes), "successes": wins,
            "rate": round(wins / len(probes), 6) if probes else "",
            "margin": round(c.margin, 6), "necessary": "" if c.necessary is None
            else c.necessary, "note": note,
            "delta_mm": " ".join(f"{d * 1e3:.3f}" for d in c.delta)}


#: The order a cell's candidates are raced in (up to race_cap per target): the seeds
#: from the (n-1)-actuator winner, then the COM-seeded ones, then the Sobol screen.
ORIGIN_ORDER = {"nested": 0, "seeded": 1, "sobol": 2}


def search_direction_set(pool: Pool, start: str, n: int, samples: list[dict],
                         settings: SearchSettings, log: list[dict],
                         rng: np.random.Generator, response=None,
                         previous: Mapping[str, Candidate] | None = None
                         ) -> dict[str, Candidate]:
    """Best candidate per adjacent face from ``start`` with ``n`` actuators (a *cell*
    per face). The screen is a scrambled Sobol set plus, per adjacent face, actuations
    seeded by the quasi-static COM ``response`` (see :func:`seeded_candidates`: a
    closed triangle is so stable that few random actuations roll it at all) and the
    face's (n-1)-actuator winner in ``previous`` plus each actuator it leaves unused
    (:func:`nested_candidates`). Each cell races its candidates over every rung but the
    last, refines its best, and evaluates its budget -- ``settings.finalists``
    candidates that pass ``settings.rule`` -- on every sample
    (:func:`select_finalists`); the best of them wins."""
    design = P.design_values()
    neighbours = robot_description().neighbours(start)
    u = qmc.Sobol(d=7, scramble=True, seed=rng).random(settings.screen)
    deltas = [decode(row, n) for row in u]
    origins = ["sobol"] * len(deltas)
    push = edge_push(response) if response is not None else None
    if response is not None and push is not None:
        J, normals = response
        extra: list[tuple[tuple[float, ...], str]] = []
        for f in neighbours:
            extra += [(d, "seeded") for d in seeded_candidates(
                J, normals[f], n, settings.seed_sets, settings.seed_fractions)]
            if previous and f in previous:
                extra += [(d, "nested") for d in nested_candidates(
                    previous[f].delta, push[f], settings.seed_fractions)]
        for d, origin in extra:
            if d not in deltas:
                deltas.append(d)
                origins.append(origin)
            elif ORIGIN_ORDER[origin] < ORIGIN_ORDER[origins[deltas.index(d)]]:
                origins[deltas.index(d)] = origin  # an (n-1) extension is raced as one
    probes = pool.map(probe_trial, [(d, start, neighbours[0], design) for d in deltas])
    by_face: dict[str, list[Candidate]] = {f: [] for f in neighbours}
    stage = f"{start} n={n}"
    for i, (d, p) in enumerate(zip(deltas, probes, strict=True)):
        log.append({"stage": stage, "rung": "screen", "start_face": start,
                    "target_face": p.face, "n_actuators": n, "candidate": f"s{i:03d}",
                    "origin": origins[i], "samples": 0, "successes": 0, "rate": "",
                    "margin": "", "delta_mm": " ".join(f"{x * 1e3:.3f}" for x in d)})
        if p.face in by_face and p.outcome in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE):
            by_face[p.face].append(Candidate(f"s{i:03d}", d, p.face, origins[i]))
    pools = {f: sorted(c, key=lambda x: ORIGIN_ORDER[x.origin])[:settings.race_cap]
             for f, c in by_face.items() if c}
    head = settings.rungs[:-1] or settings.rungs  # the rungs before the full set
    # race every direction in one batch per rung (keeps the pool busy)
    survivors = _race_all(pool, pools, start, samples, settings, log, stage, head)
    # refinement: children of the best parents, raced among themselves; a child the
    # stroke clips back onto a candidate the cell already has is not a new candidate
    kids = {f: children(alive[:settings.parents], settings, rng,
                        {c.delta for c in pools[f]}) for f, alive in survivors.items()}
    flat = [c for f in kids for c in kids[f]]
    checks = pool.map(probe_trial, [(c.delta, start, c.target, design) for c in flat])
    for c, p in zip(flat, checks, strict=True):
        if not p.success:
            kids[c.target].remove(c)
    _race_all(pool, {f: k for f, k in kids.items() if k}, start, samples, settings, log,
              stage + " refine", head)
    # every candidate of the cell, deepest rung first, then by rank there: the order the
    # budget is filled in (a candidate cut early is run on, where the rule needs it)
    order = {f: sorted(pools[f] + kids.get(f, []), key=lambda c: (-len(c.probes),
                                                                  c.rank_key()))
             for f in pools}
    finalists = select_finalists(pool, order, start, samples, settings, log, stage, n, push)
    stress_ties(pool, finalists, start, samples, log, stage)
    best: dict[str, Candidate] = {}
    for f, full in finalists.items():
        if full:
            best[f] = full[0]
            log.append(_log_row(stage, "best", start, full[0]))
    return best


def children(parents: Sequence[Candidate], settings: SearchSettings,
             rng: np.random.Generator, seen: set[tuple[float, ...]]) -> list[Candidate]:
    """``settings.children`` perturbations of each parent (Gaussian, ``settings.sigma``
    on its used actuators, projected onto the stroke), skipping any that equal a
    candidate in ``seen`` or an earlier child -- at a stroke end, noise pointing
    outwards clips back onto the parent. The noise is drawn for every child either way
    (the random stream does not depend on which were skipped). ``seen`` grows."""
    out = []
    for par in parents:
        idx = [i for i, d in enumerate(par.delta) if d != 0.0]
        for ci in range(settings.children):
            child = np.array(par.delta)
            child[idx] += rng.normal(0.0, settings.sigma, len(idx))
            d = project(child)
            if d in seen:
                continue
            seen.add(d)
            out.append(Candidate(f"{par.key}c{ci}", d, par.target, f"child of {par.key}"))
    return out


def _race_all(pool, groups: Mapping[str, list[Candidate]], start, samples, settings, log,
              stage, rungs: Sequence[int]) -> dict[str, list[Candidate]]:
    """Successive halving of several targets at once over ``rungs`` (sample counts),
    one batch per rung: every candidate alive gets the rung's samples, the best
    ``settings.keep`` of each target (at least 2) go on to the next; returns each
    target's candidates alive at the last of ``rungs``, in rank order."""
    alive = {f: list(c) for f, c in groups.items()}
    for r, rung in enumerate(rungs):
        _run_to(pool, [c for cs in alive.values() for c in cs], rung, start, samples)
        for cs in alive.values():
            cs.sort(key=Candidate.rank_key)
            for c in cs:
                log.append(_log_row(stage, f"rung{r}", start, c))
        if r + 1 < len(rungs):
            alive = {f: cs[:max(2, math.ceil(len(cs) * settings.keep))]
                     for f, cs in alive.items()}
    return {f: cs for f, cs in alive.items() if cs}


def stress_ties(pool, finalists: Mapping[str, list[Candidate]], start, samples, log,
                stage) -> None:
    """The stress tie-breaker: per target, the :data:`STRESS_TOP` best (by margin) of the
    candidates tied at the best full-set rate (when two or more tie) are re-run on the
    same samples with the actuation x :data:`STRESS_SCALE`; each list is re-ranked."""
    tasks, owners = [], []
    for cs in finalists.values():
        cs.sort(key=Candidate.rank_key)
        tied = [c for c in cs if c.rate == cs[0].rate] if cs else []
        if len(tied) < 2:
            continue
        for c in tied[:STRESS_TOP]:
            scaled = tuple(d * STRESS_SCALE for d in c.delta)
            for s in samples[len(c.stress):]:
                tasks.append((scaled, start, c.target, s))
                owners.append(c)
    for c, p in zip(owners, pool.map(probe_trial, tasks), strict=True):
        c.stress.append(p)
    for cs in finalists.values():
        cs.sort(key=Candidate.rank_key)
        for c in cs:
            if c.stress:
                log.append(_log_row(stage, "stress", start, c))


def _feasible_samples(pool: Pool, start: str, seed: int, n: int) -> list[dict]:
    """The first ``n`` samples (of a draw of 2n) on which the robot stands on ``start``."""
    drawn = uncertainty_samples(seed, 2 * n)
    ok = pool.map(feasible_on, [(start, s) for s in drawn])
    kept = [s for s, k in zip(drawn, ok, strict=True) if k][:n]
    if len(kept) < n:
        raise SearchError(f"only {len(kept)} of {2 * n} samples stand on {start}")
    return kept


def run_search(settings: SearchSettings, progress: Callable[[str], None] = print,
               bar=None, log: list[dict] | None = None,
               on_cell: Callable[[Sequence[dict]], None] | None = None) -> SearchResult:
    """Search the directional library and pick the study set from it. ``log``: the list
    the search log goes into (the caller's, so that a stopped search's rows survive);
    ``on_cell``: called with the log so far after each (start face, n) set of cells and
    its winners' evaluation (``gaits search`` keeps it on disk: a search does not resume,
    but what it measured is not lost)."""
    settings = settings.validated()
    t0 = time.perf_counter()
    log = [] if log is None else log
    dirs: list[Gait] = []
    meta: list[dict] = []
    #: per start face and target: each actuator's quasi-static push across the edge
    push: dict[str, dict[str, list[float]]] = {}
    tick = (lambda k: bar.update(k)) if bar is not None else None
    with Pool(settings.workers, settings.pool_mode, settings.scheduler, settings.physics,
              settings.executor, tick) as pool:
        for start in settings.start_faces:
            # each start face its own stream from the seed: a face searched alone finds
            # what it finds in a search of both faces, so per-face searches compose
            # (``gaits merge``); no statistic compares candidates across faces
            rng = np.random.default_rng(settings.seed)
            samples = _feasible_samples(pool, start, settings.seed, settings.samples)
            evals = uncertainty_samples(settings.eval_seed, settings.eval_samples)
            response = quasi_static_response(pool, start)
            push[start] = {f: [round(float(x), 4) for x in v]
                           for f, v in edge_push(response).items()}
            progress(f"{start}: push per actuator (mm of COM across the edge per mm of dL, "
                     "A1..A6): " + "; ".join(f"{f} " + " ".join(f"{x:+.3f}" for x in v)
                                             for f, v in push[start].items()))
            winners: dict[int, dict[str, Candidate]] = {}
            for n in sorted(settings.counts):
                ts = time.perf_counter()
                best = search_direction_set(pool, start, n, samples, settings, log, rng,
                                            response, previous=winners.get(n - 1))
                winners[n] = best
                for target, c in sorted(best.items()):
                    gid = 101 + len(dirs)
                    g = Gait(gid, start, target, c.delta)
                    ev = evaluate(pool, g, evals)
                    dirs.append(g)
                    meta.append({"gait_id": gid, "start_face": start, "target_face": target,
                                 "n_actuators": n, "candidate": c.key, "origin": c.origin,
                                 "search_successes": sum(p.success for p in c.probes),
                                 "search_samples": len(c.probes),
                                 "search_margin": round(c.margin, 4),
                                 "search_stress_rate": (round(c.stress_rate, 4)
                                                        if c.stress else None),
                                 "necessity": c.why,
                                 "evaluation": ev})
                    progress(f"{start} -> {target} n={n}: search {meta[-1]['search_successes']}"
                             f"/{len(c.probes)}, independent {ev['successes']}/{ev['trials']} "
                             f"[{ev['ci_low']:.2f}, {ev['ci_high']:.2f}], {ev['direction']} "
                             f"({ev['angle_deg']} deg), dL {[round(d * 1e3, 1) for d in c.delta]} mm")
                progress(f"{start} n={n}: {len(best)} direction(s) in "
                         f"{time.perf_counter() - ts:.0f} s")
                if on_cell is not None:
                    on_cell(log)
        trials = pool.trials
    prov = {
        "method": "racing (successive halving) over the campaign's uncertainty; see "
                  "tensegrity_eval.search.racing",
        "settings": {k: (list(v) if isinstance(v, tuple) else
                         asdict(v) if isinstance(v, ExecutorSettings) else v)
                     for k, v in settings.__dict__.items()},
        "rule": {"name": settings.rule, "means": RULES[settings.rule]},
        "push_per_actuator": push,
        "min_actuation_m": MIN_ACTUATION, "margin_cap_m": MARGIN_CAP,
        "design_parameters": P.design_values(),
        "sim_config": SimConfig(physics=settings.physics).as_dict(),
        "code_version": code_version(), "trials": trials,
        "total_wall_s": round(time.perf_counter() - t0, 1),
    }
    return assemble(dirs, meta, prov, settings.start_faces, settings.counts, log)
