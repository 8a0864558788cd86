"""Verdicts across physics engines: the same campaign on PyBullet and on MuJoCo, trial by
trial (``tensegrity-eval engines A B``; docs/study/engines.md).

A gait's robustness, or a finding of the paper, is a result of the robot only if it
does not change with the engine. For two campaigns of the same plan (seed, samples,
gaits) run on two engines this reports, per gait: the success rate on each with its
Wilson 95 % interval, the trials both engines count and how many end alike (outcome and
face), the exact McNemar test on the discordant pairs, and feasibility apart (a sample
that cannot stand on the start face in one engine only is a disagreement of its own,
not an outcome); and F1-F3 on each engine, a finding counting as reproduced only where
it is reproduced on both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_sim.registry import UNRECORDED_ENGINE

from tensegrity_eval.analysis.findings import (counted_samples, f3_on_samples, findings,
                                               trials_from_outcomes)
from tensegrity_eval.analysis.stats import mcnemar_exact, wilson_interval
from tensegrity_eval.campaigns import seeds
from tensegrity_eval.campaigns.campaign import load_outcomes


class CrossEngineError(ValueError):
    """The two campaigns cannot be compared (other plans, or the same engine)."""


def _engine(outcomes) -> str:
    engines = {o.extra.get("physics", UNRECORDED_ENGINE) for o in outcomes}
    if len(engines) != 1:
        raise CrossEngineError(f"a campaign mixes engines {sorted(engines)}")
    return engines.pop()


@dataclass(frozen=True)
class GaitComparison:
    gait_id: int
    gait_type: str
    n_actuators: int
    scale: float
    rate: tuple[tuple[int, int], tuple[int, int]]  #: (successes, counted) per engine
    both_counted: int
    agree: int  #: of both_counted, same outcome and final face
    only_a: int  #: success on a only (of both_counted)
    only_b: int
    feasible_only: tuple[int, int]  #: samples counted on one engine, infeasible on the other
    p_mcnemar: float

    def holds_on_both(self, threshold: float) -> bool:
        """The gait's robustness (success rate) is >= ``threshold`` on both engines."""
        return all(n > 0 and s / n >= threshold for s, n in self.rate)


def holds_table(rows: Sequence[GaitComparison], ea: str, eb: str,
                threshold: float = 0.8) -> str:
    """Per gait: its success rate on each engine and where its robustness (>= ``threshold``)
    holds: on both, on one only, or on neither (a plain-text table)."""
    lines = [f"{'gait':>4} {'type':<6} {'n':>2} {'scale':>5} {ea + ' [95 % CI]':>26} "
             f"{eb + ' [95 % CI]':>26}  robust (>= {100 * threshold:.0f} %)"]
    for r in rows:
        ok = [n > 0 and s / n >= threshold for s, n in r.rate]
        where = ("on both" if all(ok) else f"on {ea} only" if ok[0] else
                 f"on {eb} only" if ok[1] else "on neither")
        lines.append(f"{r.gait_id:>4} {r.gait_type:<6} {r.n_actuators:>2} {r.scale:>5g} "
                     f"{_pct(*r.rate[0]):>26} {_pct(*r.rate[1]):>26}  {where}")
    return "\n".join(lines)


def discordant(a_outcomes, b_outcomes) -> list[tuple]:
    """The trials both engines count whose outcome or final face differ, and those one
    engine counts and the other finds infeasible: (trial id, record a, record b)."""
    A = {o.record.trial_id: o.record for o in a_outcomes}
    B = {o.record.trial_id: o.record for o in b_outcomes}
    out = []
    for t in sorted(set(A) & set(B)):
        a, b = A[t], B[t]
        if a.counted != b.counted or (a.counted and (a.outcome, a.final_face)
                                      != (b.outcome, b.final_face)):
            out.append((t, a, b))
    return out


def compare(a_outcomes, b_outcomes) -> tuple[str, str, list[GaitComparison]]:
    """(engine a, engine b, per-gait comparisons) of two campaigns of one plan."""
    ea, eb = _engine(a_outcomes), _engine(b_outcomes)
    if ea == eb:
        raise CrossEngineError(f"both campaigns ran on {ea}: nothing to compare")
    A = {o.record.trial_id: o for o in a_outcomes}
    B = {o.record.trial_id: o for o in b_outcomes}
    common = sorted(set(A) & set(B))
    for t in common:
        ra, rb = A[t].record, B[t].record
        if ra.seed != rb.seed or ra.parameters != rb.parameters or ra.gait_id != rb.gait_id:
            raise CrossEngineError(f"trial {t} differs between the campaigns (seed, gait or "
                                   "sample): run both from one config")
    gaits = sorted({A[t].record.gait_id for t in common})
    out = []
    for g in gaits:
        ids = [t for t in common if A[t].record.gait_id == g]
        ex = A[ids[0]].extra
        rate = []
        for side in (A, B):
            counted = [side[t].record for t in ids if side[t].record.counted]
            rate.append((sum(r.success for r in counted), len(counted)))
        both = [t for t in ids if A[t].record.counted and B[t].record.counted]
        agree = sum(A[t].record.outcome == B[t].record.outcome
                    and A[t].record.final_face == B[t].record.final_face for t in both)
        only_a = sum(A[t].record.success and not B[t].record.success for t in both)
        only_b = sum(B[t].record.success and not A[t].record.success for t in both)
        fa = sum(A[t].record.counted and B[t].record.outcome == TrialOutcome.INFEASIBLE for t in ids)
        fb = sum(B[t].record.counted and A[t].record.outcome == TrialOutcome.INFEASIBLE for t in ids)
        out.append(GaitComparison(g, ex["gait_type"], int(ex["n_actuators"]),
                                  float(ex["scale"]), (rate[0], rate[1]), len(both), agree,
                                  only_a, only_b, (fa, fb), mcnemar_exact(only_a, only_b)))
    return ea, eb, out


def _pct(s: int, n: int) -> str:
    if n == 0:
        return "-"
    lo, hi = wilson_interval(s, n)
    return f"{s}/{n} {100 * s / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def joint_verdict(va: str, vb: str, ea: str, eb: str) -> str:
    """Two engines' verdicts on a finding as one: the same verdict stands (reproduced,
    opposite or not reproduced on both), else it is engine-dependent."""
    return va if va == vb else f"engine-dependent ({ea}: {va}, {eb}: {vb})"


def findings_by_engine(a_outcomes, b_outcomes, ea: str, eb: str,
                       seed: int = seeds.CAMPAIGN) -> list[dict]:
    """findings.csv rows of each engine (with its name), then the joint verdict rows:
    a finding is reproduced only where both engines reproduce it. ``seed``: the
    permutation test's and bootstrap's (findings.findings)."""
    rows = []
    per = {}
    trials = {ea: trials_from_outcomes(a_outcomes), eb: trials_from_outcomes(b_outcomes)}
    # the robots both engines can start every gait on: F3 without the selection effect
    common = counted_samples(trials[ea]) & counted_samples(trials[eb])
    for name in (ea, eb):
        fr = findings(trials[name], seed=seed)
        at = next(i for i, r in enumerate(fr) if r["finding"] == "F3"
                  and r["stratum"] == "pooled, feasibility as outcome")
        fr.insert(at, f3_on_samples(trials[name], common, "samples feasible on both engines",
                                    seed=seed))
        per[name] = {(r["finding"], r["stratum"]): r for r in fr}
        rows += [{"engine": name, **r} for r in fr]
    for key, ra in per[ea].items():
        rb = per[eb].get(key)
        if rb is None:
            continue
        rows.append({"engine": "both", "finding": key[0], "stratum": key[1],
                     "statement": ra["statement"],
                     "verdict": joint_verdict(ra["verdict"], rb["verdict"], ea, eb),
                     "effect": math.nan, "ci_low": math.nan, "ci_high": math.nan,
                     "p_value": max(ra["p_value"], rb["p_value"]),
                     "samples": min(ra["samples"], rb["samples"]), "test": ra["test"]})
    return rows


def _sample_text(p: Mapping[str, float]) -> str:
    return (f"k {p['tendon_stiffness']:.0f} N/m, F0 {p['initial_prestress']:.2f} N, "
            f"m {p['equivalent_node_mass'] * 1e3:.1f} g, factor {p['actuation_factor']:.2f}, "
            f"slope {math.degrees(p['slope']):.1f} deg")


def discordant_markdown(ea: str, eb: str, pairs: Sequence[tuple]) -> str:
    lines = ["## Trials the engines disagree on", "",
             f"| trial | {ea}: outcome, face, travel | {eb}: outcome, face, travel | sample |",
             "|---|---|---|---|"]
    for t, a, b in pairs:
        def cell(r):
            trav = "-" if not math.isfinite(r.travel) else f"{r.travel * 1e3:.0f} mm"
            return f"{r.outcome}, {r.final_face}, {trav}"
        lines.append(f"| {t} | {cell(a)} | {cell(b)} | {_sample_text(a.parameters)} |")
    return "\n".join(lines) + "\n"


def markdown(ea: str, eb: str, rows: Sequence[GaitComparison], frows: Sequence[Mapping],
             header: str = "", threshold: float = 0.8, pairs: Sequence[tuple] = ()) -> str:
    lines = [f"# The study campaign on two engines: {ea} and {eb}", ""]
    if header:
        lines += [header, ""]
    tot_both = sum(r.both_counted for r in rows)
    tot_agree = sum(r.agree for r in rows)
    fa = sum(r.feasible_only[0] for r in rows)
    fb = sum(r.feasible_only[1] for r in rows)
    lines += [f"Trials both engines count: {tot_both}; the same outcome and final face: "
              f"{tot_agree} ({100 * tot_agree / max(1, tot_both):.1f} %). Feasibility apart: "
              f"{fa} trial(s) counted on {ea} and infeasible on {eb}, {fb} the other way.", "",
              f"| gait | type | actuators | scale | {ea} successes [95 % CI] | {eb} successes "
              f"[95 % CI] | both count | agree | success only {ea} / only {eb} | exact "
              f"McNemar p | feasible on one only ({ea} / {eb}) | robust (>= "
              f"{100 * threshold:.0f} %) on both |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        (sa, na), (sb, nb) = r.rate
        lines.append(f"| {r.gait_id} | {r.gait_type} | {r.n_actuators} | {r.scale:g} | "
                     f"{_pct(sa, na)} | {_pct(sb, nb)} | {r.both_counted} | {r.agree} | "
                     f"{r.only_a} / {r.only_b} | {r.p_mcnemar:.3g} | {r.feasible_only[0]} / "
                     f"{r.feasible_only[1]} | {'yes' if r.holds_on_both(threshold) else 'no'} |")
    lines += ["", "## F1-F3 per engine", "",
              "| finding | stratum | engine | verdict | effect | 95 % CI | p | samples |",
              "|---|---|---|---|---|---|---|---|"]
    for f in frows:
        eff = "-" if not math.isfinite(f["effect"]) else f"{f['effect']:+.3f}"
        ci = ("-" if not math.isfinite(f["ci_low"]) else
              f"[{f['ci_low']:+.3f}, {f['ci_high']:+.3f}]")
        lines.append(f"| {f['finding']} | {f['stratum']} | {f['engine']} | {f['verdict']} | "
                     f"{eff} | {ci} | {f['p_value']:.3g} | {f['samples']} |")
    text = "\n".join(lines) + "\n"
    return text + ("\n" + discordant_markdown(ea, eb, pairs) if pairs else "")


def csv_text(frows: Sequence[Mapping]) -> str:
    keys = ["engine", "finding", "stratum", "verdict", "effect", "ci_low", "ci_high",
            "p_value", "samples", "test"]
    out = [",".join(keys)]
    for f in frows:
        out.append(",".join(f'"{f[k]}"' if isinstance(f[k], str) else
                            ("" if isinstance(f[k], float) and not math.isfinite(f[k]) else
                             f"{f[k]:.6g}" if isinstance(f[k], float) else str(f[k]))
                            for k in keys))
    return "\n".join(out) + "\n"


def joint_markdown(frows: Sequence[Mapping], ea: str, eb: str) -> str:
    """findings.md's section of the joint verdicts: a finding counts as reproduced only
    where it holds on both engines."""
    lines = ["", f"### On both engines ({ea} and {eb})", "",
             "A finding counts as reproduced only where both engines reproduce it; the "
             "per-engine verdicts, the per-gait agreement and every discordant trial are in "
             "[engines.md](engines.md).", "",
             f"| finding | stratum | {ea} | {eb} | joint verdict |", "|---|---|---|---|---|"]
    per = {(f["engine"], f["finding"], f["stratum"]): f for f in frows}
    for f in frows:
        if f["engine"] != "both":
            continue
        cells = []
        for e in (ea, eb):
            r = per[(e, f["finding"], f["stratum"])]
            cells.append(f"{r['verdict']} ({r['effect']:+.3f}, p {r['p_value']:.3g})")
        lines.append(f"| {f['finding']} | {f['stratum']} | {cells[0]} | {cells[1]} | "
                     f"**{f['verdict']}** |")
    return "\n".join(lines) + "\n"


def write(a_dir: str | Path, b_dir: str | Path, out: str | Path, header: str = "",
          threshold: float = 0.8, seed: int = seeds.CAMPAIGN
          ) -> tuple[Path, Path, list[GaitComparison]]:
    """Compare the campaigns in ``a_dir`` and ``b_dir``; engines.md and engines.csv go in
    ``out``."""
    a = load_outcomes(Path(a_dir) / "trials")
    b = load_outcomes(Path(b_dir) / "trials")
    if not a or not b:
        raise CrossEngineError(f"no trials in {a_dir if not a else b_dir}")
    ea, eb, rows = compare(a, b)
    frows = findings_by_engine(a, b, ea, eb, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "engines.md"
    md.write_text(markdown(ea, eb, rows, frows, header, threshold, discordant(a, b)))
    csv = out / "engines.csv"
    csv.write_text(csv_text(frows))
    return md, csv, rows
