"""Tables and figures of a campaign, from its trial records alone.

The same functions make the live report at the end of a campaign and the one that
``tensegrity-eval report DIR`` rebuilds from the MCAP files, so the two are identical.

* robustness: ``results.csv`` (gait_id, type, n_actuators, scale, successes, trials,
  success_rate, ci_low, ci_high; 95 % Wilson interval), ``report.md`` with a
  Table-6-style table, ``success_rates.png`` and ``convergence.png`` (running success rate
  of each gait against the number of samples);
* sensitivity: ``sensitivity.csv`` (parameter, percentile, gait_type, mean_cm, std_cm:
  mean and standard deviation over the gaits of a type of the centroid travel) and a
  four-panel ``tornado.png`` (TC-TO mean, TC-TO std, TO-TC mean, TO-TC std).
"""
from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy import stats

from tensegrity_msgs_py.interfaces import RobotKind, TrialOutcome
from tensegrity_msgs_py.parameters import UNCERTAIN

from tensegrity_eval.analysis.stats import fisher_exact, wilson_interval
from tensegrity_eval.campaigns.sampling import (MIN_TENDON_REST_LENGTH, PARAMETER_NAMES, Sample,
                                                rank_correlation)
from tensegrity_eval.trial.gait import GAIT_TYPES


def _fmt(x: float, nd: int = 4) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def robustness_rows(outcomes) -> list[dict]:
    by_gait: dict[int, list] = defaultdict(list)
    for o in outcomes:
        if o.extra.get("analysis") == "robustness":
            by_gait[o.record.gait_id].append(o)
    rows = []
    for gid in sorted(by_gait):
        os_ = by_gait[gid]
        counted = [o for o in os_ if o.record.counted]
        succ = sum(o.record.success for o in counted)
        lo, hi = wilson_interval(succ, len(counted))
        e = os_[0].extra
        rows.append({"gait_id": gid, "type": e["gait_type"], "n_actuators": int(e["n_actuators"]),
                     "scale": float(e["scale"]), "successes": succ, "trials": len(counted),
                     "success_rate": succ / len(counted) if counted else math.nan,
                     "ci_low": lo, "ci_high": hi,
                     "start_face": os_[0].record.start_face,
                     "expected_face": os_[0].record.expected_face,
                     "not_counted": len(os_) - len(counted)})
    return rows


RESULT_FIELDS = ("gait_id", "type", "n_actuators", "scale", "successes", "trials",
                 "success_rate", "ci_low", "ci_high")


def results_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESULT_FIELDS)
    for r in rows:
        w.writerow([r["gait_id"], r["type"], r["n_actuators"], f"{r['scale']:.2f}", r["successes"],
                    r["trials"], _fmt(r["success_rate"]), _fmt(r["ci_low"]), _fmt(r["ci_high"])])
    return buf.getvalue()


def robustness_table(rows) -> str:
    lines = ["| gait | type | start -> final | actuators | scale | successes / trials | "
             "success rate | 95 % CI (Wilson) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['gait_id']} | {r['type']} | {r['start_face']} -> {r['expected_face']} | "
                     f"{r['n_actuators']} | {r['scale']:.1f} | {r['successes']} / {r['trials']} | "
                     f"{100 * r['success_rate']:.0f} % | {100 * r['ci_low']:.0f}-"
                     f"{100 * r['ci_high']:.0f} % |")
    return "\n".join(lines)


def sensitivity_rows(outcomes, percentiles: Sequence[float] | None = None) -> list[dict]:
    sens = [o for o in outcomes if o.extra.get("analysis") == "sensitivity"]
    if percentiles is None:
        percentiles = sorted({float(o.extra["percentile"]) for o in sens} | {50.0})
    travel: dict[tuple, dict[int, float]] = defaultdict(dict)
    types = {}
    for o in sens:
        gid = o.record.gait_id
        types[gid] = o.extra["gait_type"]
        t = o.record.travel * 100.0 if o.record.counted else math.nan
        if o.extra["parameter"] == "":
            for pname in UNCERTAIN:
                travel[(pname, 50.0)][gid] = t
        else:
            travel[(o.extra["parameter"], float(o.extra["percentile"]))][gid] = t
    rows = []
    for pname in UNCERTAIN:
        for pct in percentiles:
            for gtype in GAIT_TYPES:
                vals = np.array([v for gid, v in travel.get((pname, pct), {}).items()
                                 if types[gid] == gtype], dtype=float)
                vals = vals[np.isfinite(vals)]
                rows.append({"parameter": pname, "percentile": pct, "gait_type": gtype,
                             "mean_cm": float(vals.mean()) if len(vals) else math.nan,
                             "std_cm": float(vals.std(ddof=1)) if len(vals) > 1 else math.nan,
                             "n": int(len(vals))})
    return rows


def sensitivity_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("parameter", "percentile", "gait_type", "mean_cm", "std_cm"))
    for r in rows:
        w.writerow([r["parameter"], f"{r['percentile']:g}", r["gait_type"], _fmt(r["mean_cm"], 3),
                    _fmt(r["std_cm"], 3)])
    return buf.getvalue()


def sensitivity_table(rows) -> str:
    lines = ["| parameter | percentile | TC-TO mean [cm] | TC-TO std [cm] | TO-TC mean [cm] | "
             "TO-TC std [cm] |", "|---|---|---|---|---|---|"]
    key = {(r["parameter"], r["percentile"], r["gait_type"]): r for r in rows}
    for pname in UNCERTAIN:
        for pct in sorted({r["percentile"] for r in rows}):
            a, b = key[(pname, pct, "TC-TO")], key[(pname, pct, "TO-TC")]
            lines.append(f"| {pname} | {pct:g} | {_fmt(a['mean_cm'], 2)} | {_fmt(a['std_cm'], 2)} | "
                         f"{_fmt(b['mean_cm'], 2)} | {_fmt(b['std_cm'], 2)} |")
    return "\n".join(lines)


def tornado_ranking(rows, gait_type: str, stat: str) -> list[tuple[str, float, float, float]]:
    """(parameter, value at p_low, at p50, at p_high) sorted by swing, largest first."""
    pcts = sorted({r["percentile"] for r in rows})
    lo_p, hi_p = pcts[0], pcts[-1]
    key = {(r["parameter"], r["percentile"], r["gait_type"]): r[stat] for r in rows}
    out = [(p, key[(p, lo_p, gait_type)], key[(p, 50.0, gait_type)], key[(p, hi_p, gait_type)])
           for p in UNCERTAIN]
    return sorted(out, key=lambda t: -abs(np.nan_to_num(t[3]) - np.nan_to_num(t[1])))


def plot_tornado(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pcts = sorted({r["percentile"] for r in rows})
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    panels = [("TC-TO", "mean_cm", "(a) TC-TO mean"), ("TC-TO", "std_cm", "(b) TC-TO std"),
              ("TO-TC", "mean_cm", "(c) TO-TC mean"), ("TO-TC", "std_cm", "(d) TO-TC std")]
    for ax, (gtype, stat, title) in zip(axes.ravel(), panels, strict=True):
        ranking = tornado_ranking(rows, gtype, stat)
        names = [r[0] for r in ranking][::-1]
        for i, (_p, lo, mid, hi) in enumerate(ranking[::-1]):
            for v, color, label in ((hi, "#f2b701", f"p{pcts[-1]:g}"), (lo, "#3a78c2", f"p{pcts[0]:g}")):
                if np.isfinite(v) and np.isfinite(mid):
                    ax.barh(i, v - mid, left=mid, color=color, alpha=0.85,
                            label=label if i == 0 else None)
        mids = [r[2] for r in ranking]
        if mids and np.isfinite(mids[0]):
            ax.axvline(mids[0], color="k", lw=0.8)
        ax.set_yticks(range(len(names)), names)
        ax.set_title(title)
        ax.set_xlabel("centroid travel [cm]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    fig.suptitle("Tornado diagram: each parameter alone at its percentiles, others at design")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_success_rates(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4.5))
    x = np.arange(len(rows))
    rate = np.array([r["success_rate"] for r in rows])
    err = np.maximum(0.0, np.array([[r["success_rate"] - r["ci_low"], r["ci_high"] - r["success_rate"]]
                                    for r in rows]).T)
    colors = ["#3a78c2" if r["type"] == "TC-TO" else "#e07b39" for r in rows]
    ax.bar(x, 100 * rate, color=colors, yerr=100 * err, capsize=3)
    ax.set_xticks(x, [f"{r['gait_id']}\n{r['n_actuators']}A x{r['scale']:.1f}" for r in rows],
                  fontsize=7)
    ax.set_ylabel("success rate [%] (95 % Wilson CI)")
    ax.set_ylim(0, 105)
    ax.set_title("Robustness of the rolling gaits (blue TC->TO, orange TO->TC)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(outcomes) -> dict[int, np.ndarray]:
    """Running success rate of each gait over samples in sample order."""
    by_gait: dict[int, list] = defaultdict(list)
    for o in outcomes:
        if o.extra.get("analysis") == "robustness" and o.record.counted:
            by_gait[o.record.gait_id].append((int(o.extra["sample"]), o.record.success))
    out = {}
    for gid, pairs in by_gait.items():
        s = np.array([ok for _, ok in sorted(pairs)], dtype=float)
        out[gid] = np.cumsum(s) / np.arange(1, len(s) + 1)
    return out


def plot_convergence(outcomes, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for gid, curve in sorted(convergence(outcomes).items()):
        ax.plot(np.arange(1, len(curve) + 1), 100 * curve, lw=1, label=str(gid))
    ax.set_xlabel("samples")
    ax.set_ylabel("running success rate [%]")
    ax.set_title("Convergence of the success rates")
    ax.legend(ncol=6, fontsize=7, title="gait")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def outcome_table(outcomes) -> str:
    """How the trials ended: outcome and final face (or why the start face was lost)."""
    counts: dict[tuple[str, str], int] = defaultdict(int)
    for o in outcomes:
        r = o.record
        if r.outcome == TrialOutcome.INFEASIBLE:
            how = "robot could not hold the start face"
        elif r.outcome == TrialOutcome.DIVERGED:
            how = "the twin diverged (twice)"
        elif r.outcome == TrialOutcome.SUCCESS:
            how = "rolled onto the expected face"
        else:
            how = f"ended on {r.final_face}"
        counts[(r.outcome, how)] += 1
    lines = ["| outcome | how | trials |", "|---|---|---|"]
    for (outcome, how), n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        lines.append(f"| {outcome} | {how} | {n} |")
    return "\n".join(lines)


def diverged_section(diverged) -> str:
    """The trials on which the twin diverged twice, per gait (left out of every rate)."""
    by_gait: dict[int, list] = defaultdict(list)
    for o in diverged:
        by_gait[o.record.gait_id].append(o)
    lines = ["### Diverged trials", "",
             f"{len(diverged)} trial(s) made the twin diverge numerically, again on a fresh "
             "retry (a deterministic twin diverges again); they are left out of every success "
             "rate -- a limit of the model at these parameters, not a result of the gait.", "",
             "| gait | trials | trial ids | first reason |", "|---|---|---|---|"]
    for gid, os_ in sorted(by_gait.items()):
        ids = ", ".join(sorted(o.record.trial_id for o in os_))
        lines.append(f"| {gid} | {len(os_)} | {ids} | {os_[0].record.reason} |")
    return "\n".join(lines)


def infeasible_section(infeasible) -> str:
    """The samples on which the robot could not stand on its start face."""
    by_sample: dict[str, list] = defaultdict(list)
    for o in infeasible:
        key = o.extra.get("sample", "-")
        if key in ("", "-1"):  # sensitivity: the parameter set is (parameter, percentile)
            par = o.extra.get("parameter", "")
            key = f"{par} p{float(o.extra.get('percentile', '50')):g}" if par else "design"
        by_sample[key].append(o)
    lines = ["### Infeasible samples", "",
             f"{len(infeasible)} trial(s) on {len(by_sample)} parameter set(s) could not stand "
             "on the start face; they are listed here and left out of every success rate "
             "(a property of the sample, not of a gait).", "",
             "| sample | trials | start faces | " + " | ".join(
                 f"{UNCERTAIN[n].name} [{UNCERTAIN[n].display_unit}]" for n in UNCERTAIN) + " |",
             "|---|---|---|" + "---|" * len(UNCERTAIN)]
    for key, os_ in sorted(by_sample.items()):
        p = os_[0].record.parameters
        faces = ", ".join(sorted({o.record.start_face for o in os_}))
        vals = " | ".join(f"{UNCERTAIN[n].display(p[n]):.4g}" if n in p else "-" for n in UNCERTAIN)
        lines.append(f"| {key} | {len(os_)} | {faces} | {vals} |")
    return "\n".join(lines)


def sampling_section(outcomes) -> str:
    """Which correlation and marginals the samples came from, what was realised, and
    whether anything was limited."""
    rob = [o for o in outcomes if o.extra.get("analysis") == "robustness"]
    lines = ["### Sampling"]
    hw = [o for o in rob if o.record.backend == RobotKind.HW]
    if hw:  # the robot has its own parameters: nothing was sampled, each trial a repeat
        per_gait: dict[int, int] = {}
        for o in hw:
            per_gait[o.record.gait_id] = per_gait.get(o.record.gait_id, 0) + 1
        lines += ["", f"Hardware campaign ({len(hw)} trial(s) on the robot): no parameter "
                  "was sampled -- the robot has its own stiffness, prestress, masses, "
                  "actuation and ground, so each trial of a gait is a repeat of it. Repeats "
                  "per gait: " + ", ".join(f"gait {g}: {n}" for g, n in sorted(per_gait.items()))
                  + "."]
        rob = [o for o in rob if o.record.backend != RobotKind.HW]
    targets = sorted({o.extra.get("correlation", "") for o in rob} - {""})
    if targets:
        lines += ["", "Target rank-correlation matrix (stiffness, prestress, node mass, "
                  "actuation factor, slope): " + "; ".join(f"`{t}`" for t in targets) + "."]
    dists = sorted({o.extra.get("marginals", "") for o in rob} - {""})
    if dists:
        lines += ["", "Marginals: " + "; ".join(dists) + "."]
    forms = sorted({o.extra.get("model_form", "") for o in rob} - {""})
    if forms:  # the twin's modelling choices drawn like parameters (docs/parameters.md)
        lines += ["", "Model-form factors drawn per sample: " + "; ".join(forms) + "."]
    samples = {}
    for o in rob:
        if o.extra.get("sample", "-1") != "-1":
            samples[o.extra["sample"]] = o.record.parameters
    if len(samples) >= 3:
        names = list(PARAMETER_NAMES)
        keys = sorted(samples)
        x = np.array([[samples[k][n] for n in names] for k in keys])
        rho = np.atleast_2d(rank_correlation([Sample(i, samples[k]) for i, k in enumerate(keys)]))
        off = np.abs(rho - np.eye(len(names)))
        i, j = np.unravel_index(np.argmax(off), off.shape)
        note = (" -- the prestress is drawn below what the stiffness can carry with a "
                "buildable rest length, which couples the two"
                if {names[i], names[j]} == {"tendon_stiffness", "initial_prestress"} else "")
        lines += ["", f"Achieved rank correlation over {len(samples)} samples: largest "
                  f"|off-diagonal| {off[i, j]:.3f}, {names[i]} - {names[j]} "
                  f"({rho[i, j]:+.3f}){note}.", "",
                  "| parameter | unit | mean | std | min | max |", "|---|---|---|---|---|---|"]
        for col_idx, n in enumerate(names):
            p = UNCERTAIN[n]
            col = x[:, col_idx] * p.display_factor
            lines.append(f"| {n} | {p.display_unit} | {col.mean():.4g} | {col.std(ddof=1):.4g} | "
                         f"{col.min():.4g} | {col.max():.4g} |")
    lines += actuation_lines(rob, samples)
    clipped = sum(o.extra.get("clipped") == "true" for o in outcomes)
    lines += ["", "Trials whose prestress was limited to a buildable rest length (>= "
              f"{MIN_TENDON_REST_LENGTH * 1e3:g} mm): "
              f"{clipped}" + (" (one-at-a-time sensitivity runs only: a soft tendon cannot "
                              "carry the design prestress)" if clipped else "") + "."]
    return "\n".join(lines)


def actuation_lines(rob, samples) -> list[str]:
    """How the actuation error was modelled (docs/parameters.md), when not today's
    shared, clipped design: the design and the per-actuator factors realised."""
    designs = sorted({(o.extra.get("actuation", "shared"),
                       o.extra.get("actuation_correlation", "1.0"),
                       o.extra.get("stroke_end", "clipped")) for o in rob})
    if not designs or designs == [("shared", "1.0", "clipped")]:
        return []
    text = "; ".join(f"{a}" + (f" (correlation {float(c):g})" if a == "per_actuator" else "")
                     + f", stroke ends {e}" for a, c, e in designs)
    lines = ["", f"Actuation error: {text} (docs/parameters.md)."]
    names = [f"actuation_factor_a{i}" for i in range(1, 7)]
    rows = [samples[k] for k in sorted(samples) if all(n in samples[k] for n in names)]
    if len(rows) >= 3:

        f = np.array([[r[n] for n in names] for r in rows])
        rank = np.atleast_2d(stats.spearmanr(f).statistic)
        off = rank[~np.eye(6, dtype=bool)]
        lines.append(f"Per-actuator factors over {len(rows)} samples: mean {f.mean():.3f}, "
                     f"std {f.std(ddof=1):.3f}, min {f.min():.3f}, max {f.max():.3f}; rank "
                     f"correlation between actuators {off.mean():+.3f} on average "
                     f"({off.min():+.3f} .. {off.max():+.3f}).")
    return lines


def robustness_summary(outcomes) -> str:
    """The robustness table a finished campaign prints."""
    return robustness_table(robustness_rows(outcomes))


def sensitivity_summary(outcomes) -> str:
    """The sensitivity table a finished campaign prints."""
    return sensitivity_table(sensitivity_rows(outcomes))


def robustness_section(outcomes, out: Path, files: dict[str, Path]) -> list[str]:
    """The robustness part of report.md (results.csv and its figures written into
    ``out`` and named in ``files``); [] without robustness trials."""
    rob = robustness_rows(outcomes)
    if not rob:
        return []
    (out / "results.csv").write_text(results_csv(rob))
    files["results"] = out / "results.csv"
    plot_success_rates(rob, out / "success_rates.png")
    plot_convergence(outcomes, out / "convergence.png")
    files["success_rates"] = out / "success_rates.png"
    files["convergence"] = out / "convergence.png"
    return ["## Robustness (success rate over the state library)", "",
            robustness_table(rob), "", sampling_section(outcomes), "",
            "![success rates](success_rates.png)", "", "![convergence](convergence.png)"]


def sensitivity_section(outcomes, out: Path, files: dict[str, Path]) -> list[str]:
    """The sensitivity part of report.md (sensitivity.csv and the tornado figure written
    into ``out`` and named in ``files``); [] without sensitivity trials."""
    sens = sensitivity_rows(outcomes)
    if not any(r["n"] for r in sens):
        return []
    (out / "sensitivity.csv").write_text(sensitivity_csv(sens))
    files["sensitivity"] = out / "sensitivity.csv"
    plot_tornado(sens, out / "tornado.png")
    files["tornado"] = out / "tornado.png"
    limited = sum(o.extra.get("clipped") == "true" for o in outcomes
                  if o.extra.get("analysis") == "sensitivity")
    return ["## Sensitivity (centroid travel, Table-5 style)", "", sensitivity_table(sens),
            "", "Means and standard deviations are over the feasible trials of each type "
            "(`nan`: none was feasible). Trials whose prestress was limited to what the "
            "stiffness carries with a buildable rest length (>= "
            f"{MIN_TENDON_REST_LENGTH * 1e3:g} mm): {limited}.",
            "", "![tornado](tornado.png)"]


def compare_rows(experiment, simulation) -> list[dict]:
    """Table-7 rows: per gait, experimental vs simulated success with Fisher's exact test."""
    exp = {r["gait_id"]: r for r in robustness_rows(experiment)}
    sim = {r["gait_id"]: r for r in robustness_rows(simulation)}
    rows = []
    for gid in sorted(set(exp) & set(sim)):
        e, s = exp[gid], sim[gid]
        rows.append({"gait_id": gid, "type": e["type"], "n_actuators": e["n_actuators"],
                     "scale": e["scale"], "exp_successes": e["successes"],
                     "exp_trials": e["trials"], "exp_rate": e["success_rate"],
                     "sim_successes": s["successes"], "sim_trials": s["trials"],
                     "sim_rate": s["success_rate"],
                     "fisher_p": fisher_exact(e["successes"], e["trials"], s["successes"],
                                              s["trials"])})
    return rows


def compare_table(rows) -> str:
    lines = ["| gait | type | actuators | scale | experiment | simulation | Fisher p |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['gait_id']} | {r['type']} | {r['n_actuators']} | {r['scale']:.1f} | "
                     f"{r['exp_successes']}/{r['exp_trials']} ({100 * r['exp_rate']:.0f} %) | "
                     f"{r['sim_successes']}/{r['sim_trials']} ({100 * r['sim_rate']:.0f} %) | "
                     f"{r['fisher_p']:.3g} |")
    return "\n".join(lines)


def write_comparison(experiment, simulation, out_dir: str | Path) -> Path:
    """``compare.md`` and ``compare.csv``: experimental vs simulated success rates."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = compare_rows(experiment, simulation)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("gait_id", "exp_successes", "exp_trials", "sim_successes", "sim_trials", "fisher_p"))
    for r in rows:
        w.writerow([r["gait_id"], r["exp_successes"], r["exp_trials"], r["sim_successes"],
                    r["sim_trials"], f"{r['fisher_p']:.6g}"])
    (out / "compare.csv").write_text(buf.getvalue())
    md = ["# Experiment vs simulation (Table-7 style)", "",
          "Two-sided Fisher exact test of equal success probability per gait.", "",
          compare_table(rows)]
    (out / "compare.md").write_text("\n".join(md) + "\n")
    return out / "compare.md"
