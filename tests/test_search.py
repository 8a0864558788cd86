"""The gait search: encoding, margin, reproducibility, direction labels, study set."""
from __future__ import annotations

import math
from pathlib import Path
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import qmc

from tensegrity_eval.search import encoding
from tensegrity_eval.search import library
from tensegrity_eval.search import racing
from tensegrity_eval.search import seeding
from tensegrity_eval.search import settings as search_settings
from tensegrity_eval.trial import probe
from tensegrity_eval.trial.gait import (LIBRARIES, SCALES, Gait, GaitLibrary, default_library_path,
                                        library_path)
from tensegrity_msgs_py import parameters as P
from tensegrity_msgs_py.parameters import (ACTUATOR_MAX_LENGTH, ACTUATOR_MIN_LENGTH,
                                           ACTUATOR_REST_LENGTH)
from tensegrity_msgs_py.robot import robot_description

LIB = GaitLibrary.load(default_library_path())
ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("n", [3, 4, 5])
def test_every_decoded_actuator_moves_at_least_10_mm_even_at_the_smallest_scale(n):
    u = qmc.Sobol(d=7, scramble=True, seed=3).random(256)
    subsets = set()
    for row in u:
        d = encoding.decode(row, n)
        used = [x for x in d if x != 0.0]
        assert len(used) == n
        for x in used:
            assert abs(x) * min(SCALES) >= 0.010 - 1e-9
            assert ACTUATOR_MIN_LENGTH - 1e-12 <= ACTUATOR_REST_LENGTH + x <= ACTUATOR_MAX_LENGTH + 1e-12
        subsets.add(tuple(i for i, x in enumerate(d) if x != 0.0))
    assert len(subsets) == math.comb(6, n)  # every actuator set is reachable


def test_project_keeps_the_used_set_and_pushes_small_actuations_out_to_the_minimum():
    d = encoding.project([0.001, 0.0, -0.002, 0.09, -0.09, 0.03])
    s = search_settings
    assert d == pytest.approx((s.MIN_ACTUATION, 0.0, -s.MIN_ACTUATION, s.DL_MAX, s.DL_MIN, 0.03),
                              abs=1e-6)
    assert abs(d[0]) >= search_settings.MIN_ACTUATION and abs(d[2]) >= search_settings.MIN_ACTUATION


def test_seeded_candidates_push_the_com_across_the_chosen_edge():
    J = np.zeros((2, 6))
    J[0, 2] = 0.5   # A3 moves the COM +x
    J[1, 4] = -0.4  # A5 moves it -y
    J[0, 0] = 0.1
    cands = seeding.seeded_candidates(J, np.array([1.0, 0.0]), 1, 2, (1.0, 0.5))
    ap = lambda *v: pytest.approx(v, abs=1e-6)  # noqa: E731
    assert cands[0] == ap(0.0, 0.0, search_settings.DL_MAX, 0.0, 0.0, 0.0)
    assert cands[1] == ap(0.0, 0.0, search_settings.DL_MAX * 0.5, 0.0, 0.0, 0.0)
    assert cands[2] == ap(search_settings.DL_MAX, 0.0, 0.0, 0.0, 0.0, 0.0)  # second-best set: A1
    down = seeding.seeded_candidates(J, np.array([0.0, 1.0]), 1, 1, (1.0,))
    assert down == [ap(0.0, 0.0, 0.0, 0.0, search_settings.DL_MIN, 0.0)]  # shortening A5 moves it +y


@pytest.mark.parametrize("dx,dy,label", [(1, 0, "downhill"), (1, 0.9, "downhill"),
                                         (-1, 0.2, "uphill"), (0.1, 1, "across"),
                                         (0.1, -1, "across")])
def test_direction_is_labelled_relative_to_downhill(dx, dy, label):
    got, ang = probe.direction_label(dx, dy)
    assert got == label
    assert ang == pytest.approx(math.degrees(math.atan2(dy, dx)))


def test_tipping_edge_is_the_shared_edge():
    edge, third = probe.tipping_edge("TC-6", "TO-11")
    d = robot_description()
    assert set(edge) == set(d.face("TC-6").nodes) & set(d.face("TO-11").nodes)
    assert third in d.face("TC-6").nodes and third not in edge
    with pytest.raises(probe.ProbeError, match="share no edge"):
        probe.tipping_edge("TC-6", "TO-5")


def test_a_robot_at_rest_has_its_com_inside_every_edge_and_a_roll_caps_the_margin():
    from tensegrity_eval.trial.backend import TwinBackend

    from tensegrity_eval.runtime.pool import twin

    ph = twin()
    b = TwinBackend(ph)
    b.configure({**P.design_values(), "start_face": "TC-6"})
    b.reset()
    for f in robot_description().neighbours("TC-6"):
        edge, third = probe.tipping_edge("TC-6", f)
        assert probe.edge_margin(ph, edge, third) < -0.01  # > 1 cm inside the support
    g = LIB.get(1)
    p = probe.probe_trial((g.delta, g.start_face, g.expected_face, P.design_values()))
    assert p.outcome == "success" and p.face == g.expected_face
    assert 0.0 < p.margin < 1.0  # it tipped part-way through its stroke


@pytest.mark.slow
def test_a_probe_on_a_reused_worker_twin_equals_one_on_a_fresh_twin():
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.physics import TensegrityPhysics

    g = LIB.get(10)
    sample = {"tendon_stiffness": 90.0, "equivalent_node_mass": 0.03, "slope": 0.1}
    probe.probe_trial((LIB.get(1).delta, "TC-6", LIB.get(1).expected_face, {"slope": 0.02}))
    probe.feasible_on(("TO-5", {"slope_direction": 1.5}))  # a field the design point leaves out
    reused = probe.probe_trial((g.delta, g.start_face, g.expected_face, sample))
    from tensegrity_eval.runtime import pool as runtime

    with runtime.TWINS.replaced("pybullet", TensegrityPhysics(SimConfig())):
        fresh = probe.probe_trial((g.delta, g.start_face, g.expected_face, sample))
    assert reused == fresh  # bit-identical: face, outcome, margin, displacement


@pytest.mark.slow
def test_search_samples_come_from_the_campaign_distribution_with_their_own_seed():
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.analyses import plan

    a = probe.uncertainty_samples(20261212, 5)
    cfg = load_config("robustness", None, {"samples": 5, "gaits": [1]})
    assert a == [s.parameters for s in plan(cfg)]  # same sampler and marginals
    assert probe.uncertainty_samples(search_settings.SearchSettings().seed, 5) != a
    wide = probe.uncertainty_samples(20261212, 200, std_factor=0.5)
    narrow = probe.uncertainty_samples(20261212, 200, std_factor=0.1)
    k = [s["tendon_stiffness"] for s in wide], [s["tendon_stiffness"] for s in narrow]
    assert np.std(k[0]) > 3 * np.std(k[1])


def test_settings_refuse_an_evaluation_on_the_search_samples():
    with pytest.raises(search_settings.SearchError, match="eval_seed"):
        search_settings.SearchSettings(seed=5, eval_seed=5).validated()
    with pytest.raises(search_settings.SearchError, match="rungs"):
        search_settings.SearchSettings(samples=24, rungs=(3, 8, 12)).validated()


def _meta(start, target, n, succ, gid):
    return {"gait_id": gid, "start_face": start, "target_face": target, "n_actuators": n,
            "search_successes": succ, "search_samples": 24, "search_margin": 0.0}


def test_study_set_rolls_each_type_one_way_and_keeps_the_papers_ids():
    gaits, meta = [], []
    gid = 101
    for start, targets in (("TC-6", ("TO-11", "TO-4")), ("TO-5", ("TC-1", "TC-2"))):
        for t in targets:
            for n in (3, 4, 5):
                d = [0.0] * 6
                for i in range(n):
                    d[i] = 0.02
                gaits.append(Gait(gid, start, t, tuple(d)))
                # TO-4 and TC-2 score better on average, but TO-4 lacks n = 5
                good = t in ("TO-4", "TC-2")
                if not (t == "TO-4" and n == 5):
                    meta.append(_meta(start, t, n, 20 if good else 10, gid))
                gid += 1
    lib = library.study_set(GaitLibrary(gaits), meta, {})
    assert [g.gait_id for g in lib.gaits] == list(range(1, 19))
    assert {g.expected_face for g in lib.gaits[:9]} == {"TO-11"}  # TO-4 incomplete
    assert {g.expected_face for g in lib.gaits[9:]} == {"TC-2"}
    assert [g.n_actuators for g in lib.gaits[::3]] == [3, 4, 5, 3, 4, 5]
    assert [g.scale for g in lib.gaits[:3]] == [1.0, 0.8, 0.6]


@pytest.mark.slow
def test_search_is_reproducible_from_its_seed_on_any_number_of_workers():
    tiny = search_settings.SearchSettings(start_faces=("TC-6",), counts=(3,), screen=4, samples=2,
                            rungs=(1, 2), eval_samples=2, seed_sets=1, seed_fractions=(1.0,),
                            parents=1, children=1, race_cap=3)
    log: list[dict] = []
    seen: list[list[dict]] = []
    a = racing.run_search(tiny, progress=lambda m: None, log=log,
                          on_cell=lambda rows: seen.append(list(rows)))
    b = racing.run_search(replace(tiny, workers=2), progress=lambda m: None)
    assert a.log == b.log
    # the log is the caller's list (a stopped search's rows survive), handed to on_cell
    # after the one set of cells (start face, n) and its winners' evaluation
    assert a.log is log and seen == [log]
    assert [g.delta for g in a.directional.gaits] == [g.delta for g in b.directional.gaits]
    assert a.directional.gaits  # it found at least one direction from TC-6
    # every winner passed the necessity rule, and the log says what each actuator did
    for m in a.directional.provenance["gaits"]:
        assert m["necessity"] and "inert" not in m["necessity"]
    assert any(r["rung"] == "necessity" for r in a.log)
    c = racing.run_search(replace(tiny, seed=7, eval_seed=8), progress=lambda m: None)
    assert c.log != a.log


def test_shipped_libraries_were_searched_for_robustness_with_an_independent_check():
    dirs = GaitLibrary.load(default_library_path("directional_gaits.json"))
    meta = {m["gait_id"]: m for m in dirs.provenance["gaits"]}
    settings = dirs.provenance["settings"]
    assert settings["samples"] >= 24 and settings["seed"] != settings["eval_seed"]
    for g in dirs.gaits:
        m = meta[g.gait_id]
        assert m["search_samples"] >= 24
        assert m["evaluation"]["trials"] >= 40
        assert all(abs(d) >= search_settings.MIN_ACTUATION - 1e-9 for d in g.delta if d != 0.0)
        assert m["evaluation"]["direction"] in ("downhill", "uphill", "across")
    study = {m["gait_id"]: m for m in LIB.provenance["base_gaits"]}
    for g in LIB.gaits:
        assert all(abs(d) >= 0.010 - 1e-9 for d in g.delta if d != 0.0)
        base = LIB.get(g.base_id)
        assert dirs.get(study[base.gait_id]["directional_id"]).delta == base.delta
    # the study set is drawn from the directional library, one direction per type
    assert len({g.expected_face for g in LIB.gaits[:9]}) == 1
    assert len({g.expected_face for g in LIB.gaits[9:]}) == 1


RULE_LIBRARIES = sorted(n for n in LIBRARIES if n.startswith("rule-"))


@pytest.mark.parametrize("name", RULE_LIBRARIES)
def test_each_rule_library_is_its_rules_search_of_both_start_faces(name):
    rule = name.removeprefix("rule-")
    dirs = GaitLibrary.load(library_path(name, directional=True))
    study = GaitLibrary.load(library_path(name))
    prov = dirs.provenance
    assert prov["rule"]["name"] == rule and prov["settings"]["rule"] == rule
    assert [p["start_faces"] for p in prov["parts"]] == [["TC-6"], ["TO-5"]]
    assert prov["trials"] == sum(p["trials"] for p in prov["parts"])
    # the study set's base gaits are the directional gaits it names
    base = {m["gait_id"]: m["directional_id"] for m in study.provenance["base_gaits"]}
    for g in study.gaits:
        assert dirs.get(base[g.base_id]).delta == study.get(g.base_id).delta
    # and every direction the F1 study measured from those searches is in the library
    for part in prov["parts"]:
        for path in sorted((ROOT / part["search"] / "directions").glob("*.json")):
            measured = GaitLibrary.load(path)
            start, target = measured.provenance["direction"]
            mine = {g.n_actuators: g.delta for g in dirs.gaits
                    if (g.start_face, g.expected_face) == (start, target)}
            assert {g.n_actuators: g.delta for g in measured.gaits if g.scale == 1.0} == mine


def test_the_design_rule_library_has_no_gait_from_to5_and_says_so():
    study = GaitLibrary.load(library_path("rule-design"))
    assert {m["start_face"] for m in study.provenance["missing"]} == {"TO-5"}
    assert [g.gait_id for g in study.gaits] == list(range(1, 10))


@pytest.mark.slow
def test_an_actuator_that_changes_nothing_is_refused_and_one_that_matters_is_kept():
    """The previous library's gait 7 (gait 4 plus A2) and gait 1, at the design point."""
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool

    old = GaitLibrary.load("v1-nested")
    g1, g7 = old.get(1), old.get(7)
    c1 = racing.Candidate("g1", g1.delta, g1.expected_face, "v1-nested")
    c7 = racing.Candidate("g7", g7.delta, g7.expected_face, "v1-nested")
    with Pool(1, executor=gait_executor_settings()) as pool:
        racing.necessity(pool, [c1, c7], "TC-6")
    assert c1.necessary is True
    assert "A6: needed" in c1.why  # without A6 gait 1 does not roll at all
    assert c7.necessary is False
    assert "A2: inert" in c7.why  # leaving A2 out moves the tip by less than 2.8 mm


class Judge:
    """A pool of planted truths (the search's logic, not its physics): a gait rolls onto
    its target iff it uses A1, and -- on a sample whose planted ``tilt`` is above 0.5 --
    also A2; the margin is 0.5 on a roll, -0.5 otherwise (no actuator moves the tip)."""

    def __init__(self):
        self.tasks: list[tuple] = []

    def map(self, fn, tasks):
        out = []
        for delta, _start, target, params in tasks:
            self.tasks.append((delta, params))
            ok = delta[0] != 0.0 and (params.get("tilt", 0.0) <= 0.5 or delta[1] != 0.0)
            out.append(probe.Probe(target if ok else "TC-6", "success" if ok else "failure",
                               0.5 if ok else -0.5, 0.0, 0.0))
        return out


def _cand(key, *used):
    return racing.Candidate(key, tuple(0.02 if i in used else 0.0 for i in range(6)), "TO-11", "x")


#: 8 planted samples; A2 matters on the 3 with tilt > 0.5
TILTS = [{"tilt": t} for t in (0.1, 0.9, 0.2, 0.8, 0.3, 0.7, 0.0, 0.4)]


def test_the_design_rule_fills_the_budget_in_order_from_candidates_that_pass_it():
    """The design point has no tilt: A2 is inert there, A1 needed. With a budget of 2,
    the first two candidates that pass (in the given order) are evaluated on every
    sample; the one after them is never checked."""
    a, b, c, d, e = (_cand("a", 0), _cand("b", 0, 1), _cand("c", 0, 2), _cand("d", 0),
                     _cand("e", 0))
    settings = replace(search_settings.SearchSettings(), samples=8, rungs=(8,), rule="design", finalists=2)
    log: list[dict] = []
    kept = racing.select_finalists(Judge(), {"TO-11": [b, a, c, d, e]}, "TC-6", TILTS, settings,
                              log, "TC-6 n=1", 1)
    assert kept["TO-11"] == [a, d]  # tied on rate and margin: by key
    assert {len(x.probes) for x in kept["TO-11"]} == {8}
    assert b.necessary is False and "A2: inert" in b.why
    assert c.necessary is False and "A3: inert" in c.why
    assert e.necessary is None and not e.probes
    budget = [r for r in log if r["rung"] == "budget"]
    assert len(budget) == 1 and budget[0]["note"].startswith("2 of 2 finalist(s) on all 8")


def test_the_outcome_rule_keeps_an_actuator_that_changes_k_outcomes_and_refuses_fewer():
    """A2 changes the outcome of 3 of the 8 planted samples (they need it): kept at
    k = 3, refused at k = 4, whatever the design point says (A2 is inert there)."""
    for k, kept_it in ((3, True), (4, False)):
        b = _cand("b", 0, 1)
        pool = Judge()
        b.probes = pool.map(probe.probe_trial, [(b.delta, "TC-6", "TO-11", s) for s in TILTS])
        racing.outcome_necessity(pool, [b], "TC-6", TILTS, k)
        assert b.necessary is kept_it, b.why
        assert "A2: " + ("changes 3 (3 lost, 0 gained" if kept_it
                         else "inert under uncertainty (3 lost, 0 gained") in b.why


def test_the_outcome_rule_checks_the_weakest_push_first_and_stops_at_an_inert_actuator():
    """A3 changes nothing: with A3's push the weakest it is left out first, and A1 (which
    would change every outcome) is never left out -- the check stops there."""
    c = _cand("c", 0, 2)
    pool = Judge()
    c.probes = pool.map(probe.probe_trial, [(c.delta, "TC-6", "TO-11", s) for s in TILTS])
    pool.tasks.clear()
    racing.outcome_necessity(pool, [c], "TC-6", TILTS, 1,
                        push={"TO-11": [0.5, 0.1, 0.01, 0.1, 0.1, 0.4]})
    assert c.necessary is False
    assert c.why == "A3: inert under uncertainty (0 lost, 0 gained of 8 without it); " \
                    "not checked: A1"
    assert {delta for delta, _ in pool.tasks} == {racing._without(c.delta, 2)}


class OverPush(Judge):
    """Judge's planted truths, and A6 over-pushes: a gait with it does not roll onto its
    target on the samples whose tilt is below 0.25 (3 of TILTS)."""

    def map(self, fn, tasks):
        out = super().map(fn, tasks)
        for i, (delta, _start, _target, params) in enumerate(tasks):
            if delta[5] != 0.0 and params.get("tilt", 0.0) < 0.25:
                out[i] = probe.Probe("TC-6", "failure", -0.5, 0.0, 0.0)
        return out


@pytest.mark.parametrize("rule, kept_it", [("outcome", True), ("loss", False)])
def test_an_actuator_whose_removal_gains_samples_passes_the_outcome_rule_not_the_loss_rule(
        rule, kept_it):
    """A1 + A6: leaving A6 out gains 3 of the 8 planted samples and loses none. The
    outcome rule counts that change (3 >= k = 2) and keeps A6; the loss rule counts the
    net cost (-3) and refuses it."""
    c = _cand("c", 0, 5)
    pool = OverPush()
    c.probes = pool.map(probe.probe_trial, [(c.delta, "TC-6", "TO-11", s) for s in TILTS])
    racing.outcome_necessity(pool, [c], "TC-6", TILTS, 2, net=rule == "loss",
                             push={"TO-11": [0.5, 0.1, 0.1, 0.1, 0.1, 0.01]})
    assert c.necessary is kept_it, c.why
    assert c.why.startswith("A6: " + ("changes 3" if kept_it else "not needed under "
                                      "uncertainty") + " (0 lost, 3 gained of 8 without it)")


def test_without_a_rule_every_candidate_competes_on_the_full_set():
    a, b = _cand("a", 0, 1), _cand("b", 2)
    settings = replace(search_settings.SearchSettings(), samples=8, rungs=(8,), rule="none", finalists=3)
    log: list[dict] = []
    kept = racing.select_finalists(Judge(), {"TO-11": [b, a]}, "TC-6", TILTS, settings, log,
                              "TC-6 n=2", 2)
    # a rolls on all 8, b (no A1) on none: ranked by the full-set rate
    assert kept["TO-11"] == [a, b] and a.why == b.why == "no rule"
    assert not any(r["rung"] == "necessity" for r in log)
    assert "2 of 3 finalist(s)" in [r for r in log if r["rung"] == "budget"][0]["note"]


def test_the_n_cell_is_seeded_with_the_n_minus_1_winner_plus_each_unused_actuator():
    prev = (0.056, 0.0, 0.0, -0.044, 0.0, -0.044)
    gain = np.array([0.565, -0.011, 0.014, -0.111, 0.003, -0.423])
    seeds = seeding.nested_candidates(prev, gain, (1.0, 0.5))
    assert len(seeds) == 3 * 2
    for d in seeds:
        assert all(d[i] == prev[i] for i in (0, 3, 5))  # the winner, unchanged
        (added,) = [i for i in (1, 2, 4) if d[i] != 0.0]
        assert math.copysign(1, d[added]) == math.copysign(1, gain[added])  # pushes
    assert {d[1] for d in seeds if d[1]} == {-0.044, -0.022}  # stroke end, half of it


def test_a_study_set_per_direction_is_written_for_every_direction_with_every_count():
    gaits, meta = [], []
    gid = 101
    for start, target, counts in (("TC-6", "TO-11", (3, 4, 5)), ("TC-6", "TO-6", (3, 4, 5)),
                                  ("TC-6", "TO-4", (3, 4)), ("TO-5", "TC-2", (3, 4, 5))):
        for n in counts:
            d = [0.0] * 6
            for i in range(n):
                d[i] = 0.02
            gaits.append(Gait(gid, start, target, tuple(d)))
            meta.append(_meta(start, target, n, 10, gid))
            gid += 1
    sets = library.direction_sets(GaitLibrary(gaits), meta, {})
    assert sorted(sets) == ["TC-6_TO-11", "TC-6_TO-6", "TO-5_TC-2"]
    assert [g.gait_id for g in sets["TC-6_TO-6"].gaits] == list(range(1, 10))
    assert {g.expected_face for g in sets["TC-6_TO-6"].gaits} == {"TO-6"}
    assert [g.gait_id for g in sets["TO-5_TC-2"].gaits] == list(range(10, 19))
    assert sets["TO-5_TC-2"].provenance["direction"] == ["TO-5", "TC-2"]


def test_settings_refuse_an_unknown_rule_and_a_k_beyond_the_samples():
    with pytest.raises(search_settings.SearchError, match="rule"):
        search_settings.SearchSettings(rule="strict").validated()
    with pytest.raises(search_settings.SearchError, match="outcome_k"):
        search_settings.SearchSettings(rule="outcome", outcome_k=25).validated()
    # k means nothing to the other rules: a one-sample search is fine there
    search_settings.SearchSettings(rule="design", samples=1, rungs=(1,)).validated()


def test_a_child_clipped_back_onto_its_parent_is_not_a_second_candidate():
    """At the stroke ends most of a child's noise is clipped away: a child equal to its
    parent (or to an earlier child) would take a second finalist's place."""
    lo, hi = search_settings.DL_MIN, search_settings.DL_MAX
    par = racing.Candidate("p", encoding.project((hi, 0.0, 0.0, lo, 0.0, lo)), "TO-11", "x")
    settings = replace(search_settings.SearchSettings(), children=8, sigma=0.006)
    a = racing.children([par], settings, np.random.default_rng(2), {par.delta})
    deltas = [c.delta for c in a]
    assert par.delta not in deltas and len(set(deltas)) == len(deltas)
    assert len(a) == 7  # one clipped back onto the parent (seed 2; each child: 1 in 8)
    # the noise is drawn for every child: the stream after it is the same either way
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    racing.children([par], settings, r1, {par.delta})
    racing.children([par], settings, r2, set())
    assert r1.normal() == r2.normal()


def test_a_study_set_without_a_gait_for_some_n_keeps_the_ids_and_says_which_are_missing():
    gaits, meta = [], []
    gid = 101
    for start, target, counts in (("TC-6", "TO-11", (3, 4, 5)), ("TO-5", "TC-2", (3, 4)),
                                  ("TO-5", "TC-1", (3,))):
        for n in counts:
            d = [0.0] * 6
            for i in range(n):
                d[i] = 0.02
            gaits.append(Gait(gid, start, target, tuple(d)))
            meta.append(_meta(start, target, n, 20 if target == "TC-1" else 10, gid))
            gid += 1
    lib = library.study_set(GaitLibrary(gaits), meta, {})
    # TC-1 scores best but has one n; TC-2 has the most counts, so it is the TO->TC direction
    assert [g.gait_id for g in lib.gaits] == list(range(1, 16))
    assert {g.expected_face for g in lib.gaits[9:]} == {"TC-2"}
    assert lib.provenance["missing"] == [{"start_face": "TO-5", "target_face": "TC-2",
                                          "n_actuators": 5, "gait_ids": [16, 17, 18]}]


def test_nesting_finds_the_added_actuator_of_the_old_library_and_none_in_the_current_base_set():
    old = {(r["gait"], r["gait_plus_one"]): r
           for r in library.nesting(GaitLibrary.load("v1-nested"))}
    # v1-nested's study gaits: gait 4 = gait 1 + A3 (lengths unchanged), 13 = 10 + A6
    assert old[(1, 4)]["extends"] and old[(1, 4)]["added"] == "A3"
    assert old[(10, 13)]["extends"] and old[(10, 13)]["added"] == "A6"
    current = {(r["gait"], r["gait_plus_one"]): r
               for r in library.nesting(GaitLibrary.load("current"))}
    assert not current[(1, 4)]["extends"]
    assert not current[(10, 13)]["extends"]


@pytest.mark.slow
def test_a_stopped_search_keeps_its_log_and_says_it_does_not_resume(tmp_path):
    import csv
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "s"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tensegrity_eval.cli", "gaits", "search", "--start", "TC-6",
         "--counts", "3,4,5", "--screen", "4", "--samples", "2", "--rungs", "1,2",
         "--eval-samples", "2", "--rule", "none", "--finalists", "1", "--workers", "1",
         "--out-dir", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env=env)
    partial = out / library.PARTIAL_LOG
    try:
        while not partial.exists() and proc.poll() is None:  # the n = 3 cells are done
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "a search does not resume" in err and "it does not resume" in err
    assert "run the same command again to resume" not in err
    with partial.open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["n_actuators"] for r in rows if r["rung"] == "budget"} >= {"3"}
    assert not (out / "search_log.csv").exists()  # nothing claims to be the whole log


def test_a_study_set_of_a_face_the_rule_left_without_gaits_leaves_out_its_nine_ids():
    gaits, meta = [], []
    for k, n in enumerate((3, 4, 5)):
        d = [0.0] * 6
        for i in range(n):
            d[i] = 0.02
        gaits.append(Gait(101 + k, "TC-6", "TO-4", tuple(d)))
        meta.append(_meta("TC-6", "TO-4", n, 10, 101 + k))
    lib = library.study_set(GaitLibrary(gaits), meta, {})  # no TO-5 gait at all
    assert [g.gait_id for g in lib.gaits] == list(range(1, 10))
    assert lib.provenance["missing"] == [
        {"start_face": "TO-5", "target_face": None, "n_actuators": n, "gait_ids": ids}
        for n, ids in ((3, [10, 11, 12]), (4, [13, 14, 15]), (5, [16, 17, 18]))]


def _fake_search(out, start, target, rule="none", seed=1):
    """A finished search's files (no physics): one 3-actuator gait from ``start``."""
    s = search_settings.SearchSettings(start_faces=(start,), counts=(3,), rule=rule, seed=seed)
    prov = {"settings": {k: list(v) if isinstance(v, tuple) else v
                         for k, v in s.__dict__.items() if k != "executor"},
            "rule": {"name": rule}, "code_version": "abc", "trials": 7, "total_wall_s": 1.5}
    g = Gait(101, start, target, (0.02, 0.02, 0.02, 0.0, 0.0, 0.0))
    res = library.SearchResult(None, GaitLibrary([g], {**prov, "gaits": [
        _meta(start, target, 3, 10, 101)]}), [{"stage": start, "rung": "budget"}])
    res.save(out)
    return out


def test_a_merge_refuses_searches_under_different_rules_or_of_the_same_face(tmp_path):
    tc = _fake_search(tmp_path / "tc", "TC-6", "TO-11")
    with pytest.raises(search_settings.SearchError, match="rule: 'outcome' vs 'none'"):
        library.merge_searches([tc, _fake_search(tmp_path / "to", "TO-5", "TC-2", "outcome")])
    with pytest.raises(search_settings.SearchError, match="TC-6 again"):
        library.merge_searches([tc, _fake_search(tmp_path / "tc2", "TC-6", "TO-4")])
    with pytest.raises(search_settings.SearchError, match="not a finished search"):
        library.merge_searches([tc, tmp_path / "nothing"])
    m = library.merge_searches([_fake_search(tmp_path / "to", "TO-5", "TC-2"), tc])
    # canonical face order whatever the order given; ids renumbered; parts kept
    assert [(g.gait_id, g.start_face) for g in m.directional.gaits] == [(101, "TC-6"),
                                                                        (102, "TO-5")]
    assert [p["start_faces"] for p in m.directional.provenance["parts"]] == [["TC-6"],
                                                                             ["TO-5"]]
    assert m.directional.provenance["trials"] == 14


@pytest.mark.slow
def test_per_face_searches_merge_into_what_one_search_of_both_faces_finds(tmp_path):
    tiny = search_settings.SearchSettings(counts=(3,), screen=4, samples=2, rungs=(1, 2),
                                          eval_samples=2, seed_sets=1, seed_fractions=(1.0,),
                                          parents=1, children=1, race_cap=3, rule="none",
                                          finalists=1)
    both = racing.run_search(tiny, progress=lambda m: None)
    for f in ("TC-6", "TO-5"):
        racing.run_search(replace(tiny, start_faces=(f,)),
                          progress=lambda m: None).save(tmp_path / f)
    merged = library.merge_searches([tmp_path / "TO-5", tmp_path / "TC-6"])
    assert {g.start_face for g in both.directional.gaits} == {"TC-6", "TO-5"}
    assert merged.directional.gaits == both.directional.gaits
    assert library.log_csv(merged.log) == library.log_csv(both.log)
    assert sorted(merged.directions) == sorted(both.directions)
