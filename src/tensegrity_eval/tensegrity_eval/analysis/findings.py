"""The paper's three findings, tested with statistics on a robustness campaign.

Data: y[g, j] in {0, 1}, the success of study gait g on parameter sample j. Every gait
ran on the *same* samples, so comparisons are paired by sample: for each sample j a
contrast of the gaits it compares is formed, and the test asks whether its mean is 0.

* **F1** robustness rises with the number of actuators: per (type, scale) the linear
  trend contrast over n = 3, 4, 5, i.e. (y_5 - y_3) / 2 = change of the success rate
  per added actuator (between the fewest and the most actuators the type has, when a
  study set lacks an n); pooled: the mean of the per-sample contrasts.
* **F2** scaling the actuation down lowers robustness: per (type, n) the trend over
  scale 0.6, 0.8, 1.0, (y_1.0 - y_0.6) / 2 = change per 0.2 of scale; pooled likewise.
* **F3** TC->TO gaits are less robust than TO->TC: per (n, scale) y_TO-TC - y_TC-TO on
  the same sample; pooled: the mean over the nine (n, scale) pairs.

Two views of F3 that make its selection effect visible (a TO->TC trial counts only if
the robot can stand on the open start face; a TC->TO trial must stop on an open face
dynamically):

* ``pooled, feasibility as outcome`` -- every sample, a trial that could not start
  (infeasible) counted as a failure of its gait;
* ``pooled, samples feasible on both engines`` (:func:`f3_on_samples`, from the
  cross-engine comparison) -- only the samples on which every gait counted on *every*
  engine, so the engines are compared on one set of robots.

F1's mechanism (:func:`f1_discordance`): per (type, scale) and adjacent actuator counts
n, n+1, the samples on which exactly one of the two gaits succeeds, with the exact
McNemar test. 0 discordant samples means the added actuator changes no outcome
(inert): no test of F1 can then show anything.

Test: exact-as-resampled sign-flip permutation test of the mean per-sample contrast
(``scipy.stats.permutation_test``, two-sided; a sample whose contrast is 0 carries no
information, as in a sign test), CI: percentile bootstrap over samples
(``scipy.stats.bootstrap``). Verdict at alpha = 0.05: ``reproduced`` (significant, in
the paper's direction), ``opposite`` (significant, against it), else ``not
reproduced``. Samples a gait did not count (infeasible: the robot cannot stand on the
start face) are left out of every contrast involving that gait. The pooled row decides
the finding; the per-stratum rows show where it holds (they are not corrected for
multiple comparisons -- read them as description).
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy import stats

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_sim.registry import DEFAULT_ENGINE

from tensegrity_eval.analysis.stats import mcnemar_exact, wilson_interval
from tensegrity_eval.campaigns import seeds
from tensegrity_eval.trial.gait import LIBRARIES, GaitLibrary, library_path


ALPHA = 0.05
#: The verdict of a finding the campaign's gaits cannot test (no sample has the contrast:
#: e.g. F1 without two actuator counts of one type at one scale).
NOT_TESTABLE = "not testable"
RESAMPLES = 9999
FIELDS = ("engine", "library", "actuation", "finding", "stratum", "statement", "verdict", "effect", "ci_low", "ci_high",
          "p_value", "samples", "test")
STATEMENTS = {
    "F1": "robustness rises with the number of actuators",
    "F2": "scaling the actuation down lowers robustness",
    "F3": "TC->TO gaits are less robust than TO->TC gaits",
}
UNITS = {"F1": "success-rate change per added actuator",
         "F2": "success-rate change per +0.2 of scale",
         "F3": "success rate TO->TC minus TC->TO"}
TEST = ("sign-flip permutation test of the mean per-sample paired contrast "
        f"(scipy.stats.permutation_test, {RESAMPLES} resamples, two-sided); "
        "95 % percentile bootstrap CI over samples")


@dataclass(frozen=True)
class Trial:
    """One counted or uncounted study trial, as the findings need it."""

    gait_id: int
    gait_type: str
    n: int
    scale: float
    sample: int
    outcome: str
    start_face: str
    expected_face: str
    final_face: str

    @property
    def counted(self) -> bool:
        return self.outcome in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE, TrialOutcome.TIMEOUT)

    @property
    def success(self) -> bool:
        return self.outcome == TrialOutcome.SUCCESS


def trials_from_outcomes(outcomes) -> list[Trial]:
    """Campaign outcomes (:class:`tensegrity_eval.campaigns.plans.LoggedTrial`) -> trials."""
    out = []
    for o in outcomes:
        e, r = o.extra, o.record
        if e.get("analysis") != "robustness":
            continue
        out.append(Trial(r.gait_id, e["gait_type"], int(e["n_actuators"]),
                         round(float(e["scale"]), 6), int(e["sample"]), r.outcome,
                         r.start_face, r.expected_face, r.final_face))
    return out


def _table(trials: Iterable[Trial], only: Iterable[int] | None = None,
           infeasible_fails: bool = False) -> dict[tuple[str, int, float], dict[int, int]]:
    """(type, n, scale) -> sample -> success (counted trials only; with
    ``infeasible_fails`` an infeasible trial too, as a failure; ``only``: these samples)."""
    keep = None if only is None else set(only)
    t: dict[tuple[str, int, float], dict[int, int]] = defaultdict(dict)
    for x in trials:
        if keep is not None and x.sample not in keep:
            continue
        if x.counted or (infeasible_fails and x.outcome == TrialOutcome.INFEASIBLE):
            t[(x.gait_type, x.n, x.scale)][x.sample] = int(x.success)
    return t


def counted_samples(trials: Iterable[Trial]) -> set[int]:
    """The samples on which every trial counted (none was infeasible or aborted)."""
    trials = list(trials)
    bad = {x.sample for x in trials if not x.counted}
    return {x.sample for x in trials} - bad


def _contrast(table, cells: Sequence[tuple], weights: Sequence[float]) -> dict[int, float]:
    """Per-sample contrast sum_k w_k y[cell_k, j] over samples counted in every cell."""
    if any(c not in table for c in cells):
        return {}
    common = set.intersection(*(set(table[c]) for c in cells))
    return {j: float(sum(w * table[c][j] for c, w in zip(cells, weights, strict=True))) for j in sorted(common)}


def _pool(contrasts: Sequence[Mapping[int, float]]) -> dict[int, float]:
    """Per sample, the mean of the strata contrasts it has."""
    acc: dict[int, list[float]] = defaultdict(list)
    for c in contrasts:
        for j, v in c.items():
            acc[j].append(v)
    return {j: float(np.mean(v)) for j, v in sorted(acc.items())}


def paired_test(values: Sequence[float], seed: int = 0) -> tuple[float, float, float, float]:
    """(effect, ci_low, ci_high, p) of the mean of paired contrasts."""
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return math.nan, math.nan, math.nan, math.nan
    effect = float(x.mean())
    if np.all(x == x[0]):
        # no spread: the bootstrap is degenerate; all-zero contrasts are no evidence
        p = 1.0 if x[0] == 0 else 2.0 ** (1 - len(x))
        return effect, effect, effect, min(1.0, p)
    rng = np.random.default_rng(seed)
    p = stats.permutation_test((x,), np.mean, permutation_type="samples",
                               n_resamples=RESAMPLES, alternative="two-sided",
                               random_state=rng).pvalue
    ci = stats.bootstrap((x,), np.mean, n_resamples=RESAMPLES, method="percentile",
                         random_state=rng).confidence_interval
    return effect, float(ci.low), float(ci.high), float(p)


def verdict(effect: float, p: float, expected_sign: int = 1) -> str:
    if not math.isfinite(p) or p >= ALPHA or effect == 0:
        return "not reproduced"
    return "reproduced" if math.copysign(1, effect) == expected_sign else "opposite"


def _row(finding: str, stratum: str, values: Mapping[int, float], seed: int) -> dict:
    e, lo, hi, p = paired_test(list(values.values()), seed)
    return {"finding": finding, "stratum": stratum, "statement": STATEMENTS[finding],
            "verdict": verdict(e, p) if values else NOT_TESTABLE, "effect": e,
            "ci_low": lo, "ci_high": hi,
            "p_value": p, "samples": len(values), "test": TEST}


def findings(trials: Sequence[Trial], types: Sequence[str] = ("TC-TO", "TO-TC"),
             counts: Sequence[int] = (3, 4, 5), scales: Sequence[float] = (1.0, 0.8, 0.6),
             seed: int = seeds.CAMPAIGN) -> list[dict]:
    """Rows of findings.csv: for each finding the pooled row first, then its strata."""
    table = _table(trials)
    lo_s, hi_s = min(scales), max(scales)
    steps_s = (hi_s - lo_s) / 0.2
    rows = []
    f1 = {}
    for t in types:  # the trend between the fewest and most actuators the type has
        for s in scales:
            ns = [n for n in counts if (t, n, s) in table]
            if len(ns) >= 2:
                c = _contrast(table, [(t, max(ns), s), (t, min(ns), s)], [1.0, -1.0])
                f1[(t, s)] = {j: v / (max(ns) - min(ns)) for j, v in c.items()}
    rows.append(_row("F1", "pooled", _pool(list(f1.values())), seed))
    rows += [_row("F1", f"{t} scale {s:g}", c, seed) for (t, s), c in f1.items()]
    f2 = {(t, n): _contrast(table, [(t, n, hi_s), (t, n, lo_s)], [1 / steps_s, -1 / steps_s])
          for t in types for n in counts if (t, n, hi_s) in table}
    rows.append(_row("F2", "pooled", _pool(list(f2.values())), seed))
    rows += [_row("F2", f"{t} n={n}", c, seed) for (t, n), c in f2.items()]
    f3 = _f3(table, types, counts, scales)
    rows.append(_row("F3", "pooled", _pool(list(f3.values())), seed))
    rows += [_row("F3", f"n={n} scale {s:g}", c, seed) for (n, s), c in f3.items()]
    f3f = _f3(_table(trials, infeasible_fails=True), types, counts, scales)
    rows.append(_row("F3", "pooled, feasibility as outcome", _pool(list(f3f.values())), seed))
    return rows


def _f3(table, types, counts, scales) -> dict[tuple[int, float], dict[int, float]]:
    """Per (n, scale) both types have: TO->TC minus TC->TO on the same sample."""
    return {(n, s): _contrast(table, [(types[1], n, s), (types[0], n, s)], [1.0, -1.0])
            for n in counts for s in scales
            if (types[0], n, s) in table and (types[1], n, s) in table}


def f3_on_samples(trials: Sequence[Trial], samples: Iterable[int], label: str,
                  types: Sequence[str] = ("TC-TO", "TO-TC"), counts: Sequence[int] = (3, 4, 5),
                  scales: Sequence[float] = (1.0, 0.8, 0.6),
                  seed: int = seeds.CAMPAIGN) -> dict:
    """The pooled F3 row on the given samples only (stratum ``pooled, <label>``)."""
    f3 = _f3(_table(trials, only=samples), types, counts, scales)
    return _row("F3", f"pooled, {label}", _pool(list(f3.values())), seed)


def f1_discordance(trials: Sequence[Trial], types: Sequence[str] = ("TC-TO", "TO-TC"),
                   counts: Sequence[int] = (3, 4, 5),
                   scales: Sequence[float] = (1.0, 0.8, 0.6)) -> list[dict]:
    """Per (type, scale, n vs n+1): samples counted for both gaits, successes of each,
    discordant samples (success with n+1 only / with n only) and the exact McNemar p."""
    table = _table(trials)
    out = []
    for t in types:
        for s in scales:
            for a, b in zip(counts, counts[1:], strict=False):
                if (t, a, s) not in table or (t, b, s) not in table:
                    continue  # a count the study set lacks
                ca, cb = table[(t, a, s)], table[(t, b, s)]
                common = sorted(set(ca) & set(cb))
                more = sum(cb[j] and not ca[j] for j in common)
                fewer = sum(ca[j] and not cb[j] for j in common)
                out.append({"type": t, "scale": s, "n": a, "n_plus": b, "samples": len(common),
                            "successes_n": sum(ca[j] for j in common),
                            "successes_n_plus": sum(cb[j] for j in common),
                            "only_more": more, "only_fewer": fewer,
                            "p_mcnemar": mcnemar_exact(more, fewer)})
    return out


def discordance_markdown(rows: Sequence[Mapping]) -> str:
    lines = ["| type | scale | n vs n+1 | samples | successes n / n+1 | success with n+1 only / "
             "with n only | exact McNemar p |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['type']} | {r['scale']:g} | {r['n']} vs {r['n_plus']} | "
                     f"{r['samples']} | {r['successes_n']} / {r['successes_n_plus']} | "
                     f"{r['only_more']} / {r['only_fewer']} | {r['p_mcnemar']:.3g} |")
    tm = sum(r["only_more"] for r in rows)
    tf = sum(r["only_fewer"] for r in rows)
    lines.append(f"| all | | | | | {tm} / {tf} | |")
    return "\n".join(lines) + "\n"


def findings_csv(rows: Sequence[Mapping], engine: str = DEFAULT_ENGINE, library: str = "current",
                 actuation: str = "shared") -> str:
    """findings.csv: a row per finding and stratum; ``engine``, ``library`` and
    ``actuation`` (the design: ``shared``, ``per_actuator rho 0``, ...) are those of rows
    that do not name theirs (engine ``both``: the joint verdict of two engines)."""
    rows = [{"engine": engine, "library": library, "actuation": actuation, **r} for r in rows]

    def fmt(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.6g}"
        s = str(v)
        return f'"{s}"' if "," in s else s
    return "\n".join([",".join(FIELDS)] + [",".join(fmt(r[f]) for f in FIELDS)
                                            for r in rows]) + "\n"


def failure_modes(trials: Sequence[Trial]) -> list[dict]:
    """Per gait: how its trials ended (success, stayed on the start face, rolled onto
    another face, timed out, infeasible)."""
    by: dict[int, Counter] = defaultdict(Counter)
    info: dict[int, Trial] = {}
    for t in trials:
        info.setdefault(t.gait_id, t)
        if t.success:
            by[t.gait_id]["success"] += 1
        elif t.outcome == TrialOutcome.INFEASIBLE:
            by[t.gait_id]["infeasible"] += 1
        elif t.outcome == TrialOutcome.TIMEOUT:
            by[t.gait_id]["timeout"] += 1
        elif t.final_face == t.start_face:
            by[t.gait_id]["stayed"] += 1
        elif t.counted:
            by[t.gait_id]["other face"] += 1
        else:
            by[t.gait_id]["not counted"] += 1
    rows = []
    for gid in sorted(by):
        t = info[gid]
        rows.append({"gait_id": gid, "type": t.gait_type, "n": t.n, "scale": t.scale,
                     **{k: by[gid][k] for k in ("success", "stayed", "other face", "timeout",
                                                "infeasible", "not counted")}})
    return rows


def findings_markdown(rows: Sequence[Mapping], modes: Sequence[Mapping], header: str = "",
                      after_table: str = "") -> str:
    """The findings, per stratum, and the failure modes; ``after_table`` (Markdown) goes
    right after the pooled verdicts and their test."""
    md = ["# The paper's findings in the twin", ""]
    if header:
        md += [header, ""]
    md += ["| finding | statement | verdict | effect | 95 % CI | p | samples |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["stratum"] == "pooled":
            md.append(f"| {r['finding']} | {r['statement']} | **{r['verdict']}** | "
                      f"{r['effect']:+.3f} | [{r['ci_low']:+.3f}, {r['ci_high']:+.3f}] | "
                      f"{r['p_value']:.3g} | {r['samples']} |")
    md += ["", "Effects: " + "; ".join(f"{k}: {v}" for k, v in UNITS.items()) + ".",
           f"Test: {TEST}. Verdict at alpha = {ALPHA}.", ""]
    if after_table:
        md += [after_table.rstrip("\n"), ""]
    md += ["## Per stratum", "",
           "| finding | stratum | verdict | effect | 95 % CI | p | samples |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["stratum"] != "pooled":
            md.append(f"| {r['finding']} | {r['stratum']} | {r['verdict']} | "
                      f"{r['effect']:+.3f} | [{r['ci_low']:+.3f}, {r['ci_high']:+.3f}] | "
                      f"{r['p_value']:.3g} | {r['samples']} |")
    md += ["", "## How the trials ended (failure modes)", "",
           "| gait | type | n | scale | success | stayed on start | other face | timeout | "
           "infeasible |", "|---|---|---|---|---|---|---|---|---|"]
    for m in modes:
        md.append(f"| {m['gait_id']} | {m['type']} | {m['n']} | {m['scale']:g} | {m['success']} | "
                  f"{m['stayed']} | {m['other face']} | {m['timeout']} | {m['infeasible']} |")
    return "\n".join(md) + "\n"


def plot_findings(trials: Sequence[Trial], path: Path) -> None:
    """Success rate vs number of actuators, one line per (type, scale), Wilson CIs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    table = _table(trials)
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for k, t in enumerate(("TC-TO", "TO-TC")):
        for s, style in zip((1.0, 0.8, 0.6), ("-o", "--s", ":^"), strict=True):
            ns = [n for n in (3, 4, 5) if (t, n, s) in table]
            if not ns:
                continue
            rates, lo, hi = [], [], []
            for n in ns:
                v = list(table[(t, n, s)].values())
                r = sum(v) / len(v)
                a, b = wilson_interval(sum(v), len(v))
                rates.append(r)
                lo.append(r - a)
                hi.append(b - r)
            ax[k].errorbar(np.array(ns) + (s - 0.8) * 0.3, rates, yerr=[lo, hi], fmt=style,
                           capsize=3, label=f"scale {s:g}")
        ax[k].set_title(t)
        ax[k].set_xlabel("actuators used")
        ax[k].set_xticks([3, 4, 5])
        ax[k].set_ylim(-0.02, 1.02)
        ax[k].grid(alpha=0.3)
    ax[0].set_ylabel("success rate (95 % Wilson CI)")
    ax[1].legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the findings of any robustness campaign (``report DIR --findings``) -------------------
class FindingsError(ValueError):
    """The campaign's trials cannot be read as one design of the study."""


@dataclass(frozen=True)
class CampaignDesign:
    """Which design a campaign's trials come from, as their logs record it.

    Attributes:
        engine: the twin's physics engine (``pybullet``, ``mujoco``), or ``robot`` for
            the hardware.
        library: the named library (``current``, ``v1-nested``) whose study set holds
            every gait the campaign ran with the same actuation, else ``custom``.
        actuation: ``shared`` or ``per_actuator rho R`` (findings.csv's label), with the
            stroke end when it is not clipped.
        model_form: the model-form factors drawn per sample ("" when none).
    """

    engine: str
    library: str
    actuation: str
    model_form: str

    def text(self) -> str:
        forms = self.model_form or "none (the twin's own model)"
        return (f"engine {self.engine}, library {self.library}, actuation {self.actuation}, "
                f"model-form factors {forms}")


def campaign_design(outcomes) -> CampaignDesign:
    """The design of a robustness campaign's trials (:class:`FindingsError` when it has no
    robustness trials, or its trials record more than one design)."""
    rob = [o for o in outcomes if o.extra.get("analysis") == "robustness"]
    if not rob:
        raise FindingsError("no robustness trials: the findings are tested on a robustness "
                            "campaign of the study set (`tensegrity-eval campaign robustness`)")
    designs = {_design_fields(o.extra) for o in rob}
    if len(designs) > 1:
        raise FindingsError(f"the trials record {len(designs)} designs "
                            f"({'; '.join(' / '.join(d) for d in sorted(designs))}): "
                            "give each design's campaign its own folder")
    engine, actuation, model_form = designs.pop()
    ran = {(o.record.gait_id, tuple(float(x) for x in o.extra["delta_mm"].split()))
           for o in rob}
    return CampaignDesign(engine, _library_of(ran), actuation, model_form)


def _design_fields(extra: Mapping[str, str]) -> tuple[str, str, str]:
    if "physics" not in extra:  # the hardware backend records no twin settings
        return "robot", "shared", ""
    act = extra.get("actuation", "shared")
    if act != "shared":
        act = f"{act} rho {float(extra.get('actuation_correlation', '0')):g}"
    if extra.get("stroke_end", "clipped") != "clipped":
        act += f", stroke end {extra['stroke_end']}"
    return extra["physics"], act, extra.get("model_form", "")


def _library_of(ran: Iterable[tuple[int, tuple[float, ...]]]) -> str:
    """The named library whose study set has every (gait id, actuation [mm]) that ran."""
    for name in LIBRARIES:
        known = {g.gait_id: tuple(d * 1e3 for d in g.delta)
                 for g in GaitLibrary.load(library_path(name)).gaits}
        if all(gid in known and np.allclose(d, known[gid], rtol=0, atol=1e-9)
               for gid, d in ran):
            return name
    return "custom"


def campaign_findings_markdown(rows: Sequence[Mapping], modes: Sequence[Mapping],
                               discordance: Sequence[Mapping], header: str) -> str:
    """findings.md of ``report DIR --findings``: the study's tables and F1's discordance."""
    md = findings_markdown(rows, modes, header).replace(
        "# The paper's findings in the twin", "# The paper's findings in this campaign", 1)
    return (md + "\n## F1's mechanism: discordant samples of adjacent actuator counts\n\n"
            + (discordance_markdown(discordance) if discordance else
               "The campaign has no two adjacent actuator counts of one type and scale.\n"))
