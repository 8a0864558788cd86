"""What a study writes: its tables (markdown and CSV), its figures and summary pages, and
the copy of its summary files into the docs.
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Mapping, Sequence

from tensegrity_msgs_py.interfaces import TrialOutcome

from tensegrity_eval.analysis.findings import (discordance_markdown, f1_discordance,
                                               findings_markdown, trials_from_outcomes)
from tensegrity_eval.analysis.sensitivity import needed_n, samples_needed
from tensegrity_eval.analysis.study_config import PARAMETERS, StudyConfig


def plot_magnitude(rows: Sequence[Mapping], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4))
    for gid in sorted({r["gait_id"] for r in rows}):
        rs = [r for r in rows if r["gait_id"] == gid]
        x = [r["std_factor"] for r in rs]
        y = [r["rate"] for r in rs]
        err = [[r["rate"] - r["ci_low"] for r in rs], [r["ci_high"] - r["rate"] for r in rs]]
        ax.errorbar(x, y, yerr=err, capsize=3, marker="o" if rs[0]["type"] == "TC-TO" else "s",
                    label=f"gait {gid} ({rs[0]['type']}, n={rs[0]['n']})")
    ax.set_xlabel("parameter std / design value")
    ax.set_ylabel("success rate (95 % Wilson CI)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def group_markdown(r: Mapping[str, Any]) -> str:
    """A grouped Sobol' result (:func:`model_form_group_sobol`) as a table of S1 and ST of
    success and of travel per group."""
    md = [f"Groups (Sobol', N = {r['N']}, {r['trials']} trials, widest 95 % CI "
          f"{r['widest_ci']:.3f}; success rate over the design {r['success_rate']:.2f}, "
          f"{r['infeasible']} infeasible counted as failures):", "",
          "| group | S1 success | ST success | S1 travel | ST travel |", "|---|---|---|---|---|"]
    for k, g in enumerate(r["names"]):
        cells = []
        for out in ("success", "travel"):
            ind = r["indices"].get(out)
            cells += (["constant"] * 2 if ind is None else
                      [f"{ind[i][k]:.2f} +- {ind[i + '_conf'][k]:.2f}" for i in ("S1", "ST")])
        md.append(f"| {g} | {' | '.join(cells)} |")
    return "\n".join(md) + "\n"


def model_form_markdown(tornado: Mapping[str, Any], sobol: Mapping[str, Any] | None = None) -> str:
    """The model-form tornado (and the Sobol' total indices of success, when given) as a
    Markdown table, rows in decreasing swing."""
    st = {}
    if sobol is not None and sobol["indices"].get("success") is not None:
        s = sobol["indices"]["success"]
        st = {n: f"{a:.2f} +- {b:.2f}" for n, a, b in zip(sobol["names"], s["ST"], s["ST_conf"],
                                                          strict=True)}
    b = tornado["baseline"]
    md = [f"Gait {tornado['gait_id']} ({tornado['type']}), {tornado['samples']} campaign "
          f"sample(s), {tornado['trials']} trials; baseline (the twin's own model) success "
          f"rate {b['rate']:.2f}.", "",
          "| input | kind | low (SI) | high (SI) | success at low | success at high | swing | "
          "ST success |",
          "|---|---|---|---|---|---|---|---|"]
    for r in tornado["rows"]:
        def show(v):
            return v if isinstance(v, str) else f"{v:.4g}"
        md.append(f"| {r['name']} | {r['kind'].replace('_', '-')} | {show(r['low'])} | "
                  f"{show(r['high'])} | {r['rate_low']:.2f} | {r['rate_high']:.2f} | "
                  f"{r['swing']:.2f} | {st.get(r['name'], '-')} |")
    if sobol is not None:
        md += ["", f"Sobol': N = {sobol['N']} ({sobol['trials']} trials), widest 95 % CI "
               f"{sobol['widest_ci']:.3f}, success rate over the design "
               f"{sobol['success_rate']:.2f}, {sobol['infeasible']} infeasible."]
    return "\n".join(md) + "\n"


def _ranks(values: Sequence[float]) -> list[int]:
    order = sorted(range(len(values)), key=lambda i: -values[i])
    r = [0] * len(values)
    for k, i in enumerate(order):
        r[i] = k + 1
    return r


def sobol_markdown(results: Sequence[Mapping], tornados: Mapping[int, Mapping]) -> str:
    md = ["| gait | parameter | tornado travel swing [mm] | tornado rank | S1 success | "
          "ST success | ST rank (success) | S1 travel | ST travel | ST rank (travel) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for r in results:
        tor = tornados[r["gait_id"]]
        trk = _ranks([tor[p]["swing"] for p in PARAMETERS])
        ind = r["indices"]

        def cols(name, ind=ind):
            if ind.get(name) is None:
                return (["constant"] * len(PARAMETERS),) * 2 + (["-"] * len(PARAMETERS),)
            s = ind[name]
            s1 = [f"{a:.2f} +- {b:.2f}" for a, b in zip(s["S1"], s["S1_conf"], strict=True)]
            st = [f"{a:.2f} +- {b:.2f}" for a, b in zip(s["ST"], s["ST_conf"], strict=True)]
            return s1, st, _ranks(s["ST"])
        s1s, sts, rks = cols("success")
        s1t, stt, rkt = cols("travel")
        for k, p in enumerate(PARAMETERS):
            md.append(f"| {r['gait_id']} ({r['type']}) | {p} | {tor[p]['swing'] * 1e3:.1f} | "
                      f"{trk[k]} | {s1s[k]} | {sts[k]} | {rks[k]} | {s1t[k]} | {stt[k]} | "
                      f"{rkt[k]} |")
        need = needed_n(r["N"], r["widest_ci"], r.get("target_ci", 0.1))
        notes.append(f"gait {r['gait_id']}: N = {r['N']} ({r['trials']} trials), widest 95 % CI "
                     f"{r['widest_ci']:.3f} ({'within' if r['converged'] else 'NOT within'} the "
                     f"{r.get('target_ci', 0.1):g} target"
                     + ("" if r["converged"] else
                        f"; by the 1/sqrt(N) law N ~ {need} ({need * (len(PARAMETERS) + 2)} "
                        "trials) would reach it")
                     + f"), success rate over the design {r['success_rate']:.2f}, "
                     f"{r['infeasible']} infeasible samples counted as failures")
    return "\n".join(md) + "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"


def sobol_csv(results: Sequence[Mapping], tornados: Mapping[int, Mapping]) -> str:
    lines = ["gait_id,type,parameter,tornado_swing_m,output,S1,S1_conf,ST,ST_conf,N"]
    for r in results:
        for name in ("success", "travel"):
            s = r["indices"].get(name)
            for k, p in enumerate(PARAMETERS):
                vals = ("nan",) * 4 if s is None else (s["S1"][k], s["S1_conf"][k], s["ST"][k],
                                                       s["ST_conf"][k])
                lines.append(",".join(str(x) for x in (
                    r["gait_id"], r["type"], p, f"{tornados[r['gait_id']][p]['swing']:.6g}", name,
                    *(v if isinstance(v, str) else f"{v:.6g}" for v in vals), r["N"])))
    return "\n".join(lines) + "\n"


def csv_text(rows: Sequence[Mapping]) -> str:
    if not rows:
        return ""
    cols = list(rows[0])
    return "\n".join([",".join(cols)] + [",".join(str(r[c]) for c in cols) for r in rows]) + "\n"


def designs_markdown(cfg: StudyConfig, runs: Mapping, csv_rows: Sequence[Mapping]) -> str:
    """findings.md's section of every (actuation design, engine): the pooled verdicts
    (F3 also with feasibility as an outcome and on the samples every engine can start),
    F1's discordant samples between adjacent actuator counts, and which samples cannot
    stand on an open start face."""
    cols = [(cfg.design_label(d), e) for d in cfg.designs for e in cfg.physics]
    if len(cfg.physics) > 1:
        cols = [c for d in cfg.designs for c in
                [(cfg.design_label(d), e) for e in cfg.physics] + [(cfg.design_label(d), "both")]]
    per = {(r["actuation"], r["engine"], r["finding"], r["stratum"]): r for r in csv_rows}
    keys = []
    for r in csv_rows:
        k = (r["finding"], r["stratum"])
        if r["stratum"].startswith("pooled") and k not in keys:
            keys.append(k)
    md = ["", f"## Every actuation design and engine (library {cfg.library_name})", "",
          "Pooled verdicts (effect, p); *both*: reproduced only where both engines "
          "reproduce it. F3 is shown three ways: on the samples each engine counts (the "
          "robot stands on both start faces there), with feasibility as an outcome (a "
          "TO->TC trial that cannot start is a failure), and on the samples every engine "
          "can start.", "",
          "| finding | view | " + " | ".join(f"{d}, {e}" for d, e in cols) + " |",
          "|---|---|" + "---|" * len(cols)]
    for f, st in keys:
        cells = []
        for d, e in cols:
            row = per.get((d, e, f, st))
            if row is None:
                cells.append("-")
            elif e == "both":
                cells.append(f"**{row['verdict']}**")
            else:
                cells.append(f"{row['verdict']} ({row['effect']:+.3f}, p {row['p_value']:.3g}, "
                             f"{row['samples']})")
        md.append(f"| {f} | {st} | " + " | ".join(cells) + " |")
    for (design, physics), (outs, _sm) in runs.items():
        trials = trials_from_outcomes(outs)
        md += ["", f"### F1's discordant samples: {cfg.design_label(design)}, {physics}", "",
               discordance_markdown(f1_discordance(trials))]
        cannot = sorted({t.sample for t in trials if t.outcome == TrialOutcome.INFEASIBLE
                         and t.start_face.startswith("TO")})
        closed = {t.sample for t in trials if t.outcome == TrialOutcome.INFEASIBLE
                  and t.start_face.startswith("TC")}
        fails = sorted({t.sample for t in trials if t.gait_type == "TC-TO" and t.counted
                        and not t.success and t.sample in set(cannot)})
        md.append(f"Samples that cannot stand on the open start face: {len(cannot)} "
                  f"({', '.join(map(str, cannot)) or 'none'}), of which {len(closed & set(cannot))} "
                  f"cannot stand on the closed one either; of the others a TC->TO gait fails "
                  f"on {len(fails)}. The campaign's F3 leaves them all out.")
    return "\n".join(md) + "\n"


def study_markdown(rows, modes, header, examples, mag, cross, need, halfwidth, sob, tor, wall,
                   incomplete=None, both: str = "", f1: str = "") -> str:
    """findings.md: the findings (``f1``: F1 per rolling direction, right after them),
    failure modes, examples, magnitude, cross-check, sample counts, Sobol' indices and
    wall times."""
    md = findings_markdown(rows, modes, header, after_table=f1)
    md += both
    if examples:
        md += ("\n### One trial of each outcome, drawn from its log (`tensegrity-eval render`)\n\n"
               + "\n".join(f"- {k}: ![{k}]({p.name})" for k, p in examples.items()) + "\n")
    md += magnitude_markdown(mag) + cross + need_markdown(need, halfwidth)
    if sob:
        md += "\n## Sobol' indices (per gait type) vs the tornado ranking\n\n" + \
            sobol_markdown(sob, tor)
    md += "\n## Wall time\n\n" + "\n".join(f"- {k}: {v:.0f} s" for k, v in wall.items()) + "\n"
    if incomplete is not None:
        bad = [sm for sm in incomplete if sm is None or not sm.complete]
        md += "".join(f"\n**INCOMPLETE**: {sm.text() if sm else 'no campaign summary'}\n"
                      for sm in bad or [None])
    return md


def publish(files: Sequence[Path], docs: str | Path) -> None:
    """Copy the summary files (not the trial logs) to ``docs``."""
    d = Path(docs)
    d.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copy2(f, d / f.name)


def graph_vs_inprocess(trials, per_sample: Mapping, marginals, cfg: StudyConfig) -> str:
    """Where the sweep repeats the campaign (std factor 0.4, as many samples, same seed),
    the outcomes of the in-process twin against those through the ROS graph."""
    f = next((x for x in cfg.std_factors if abs(x - 0.4) < 1e-12), None)
    if f is None or cfg.magnitude_samples != cfg.samples:
        return ""
    if any(abs(m.std - 0.4 * abs(m.mean)) > 1e-12 for m in marginals.values()):
        return ""
    via_graph = cfg.executor == "graph"
    graph = {(t.gait_id, t.sample): t.outcome for t in trials}
    same = total = 0
    differ = []
    for (sf, gid), outs in per_sample.items():
        if sf != f:
            continue
        for j, o in enumerate(outs):
            if (gid, j) in graph:
                total += 1
                if graph[(gid, j)] == o:
                    same += 1
                else:
                    differ.append(f"gait {gid} sample {j}: {'graph' if via_graph else 'campaign'} "
                                  f"{graph[(gid, j)]}, in-process {o}")
    if not total:
        return ""
    if via_graph:
        title, where = "the ROS graph against the in-process twin", "through the ROS graph"
        why, caveat = "; through the graph a command's timing depends on DDS delivery", ""
    else:
        title = "the campaign against the in-process sweep"
        where = f"in the campaign's run on the {cfg.executor} executor"
        why = ""
        caveat = (" (both in-process: a check of determinism, not of the graph; "
                  "`--executor graph` runs the campaign through the ROS graph)")
    shown = "; ".join(differ[:10]) + (" ..." if len(differ) > 10 else "")
    return (f"\n## Cross-check: {title}\n\n"
            f"At std factor 0.4 the sweep runs the campaign's own samples in-process: {same} of "
            f"{total} base-gait trials end the same way {where}"
            + (f" (differences: {shown}{why})" if differ else "") + f"{caveat}.\n")


def magnitude_markdown(rows: Sequence[Mapping]) -> str:
    if not rows:
        return ""
    fs = sorted({r["std_factor"] for r in rows})
    md = ["", "## Robustness vs uncertainty magnitude (base gaits, std = f x design)", "",
          "| gait | type | n | " + " | ".join(f"f = {f:g}" for f in fs) + " |",
          "|---|---|---|" + "---|" * len(fs)]
    for gid in sorted({r["gait_id"] for r in rows}):
        rs = {r["std_factor"]: r for r in rows if r["gait_id"] == gid}
        r0 = next(iter(rs.values()))
        md.append(f"| {gid} | {r0['type']} | {r0['n']} | " + " | ".join(
            f"{rs[f]['rate']:.2f} [{rs[f]['ci_low']:.2f}, {rs[f]['ci_high']:.2f}]" for f in fs)
            + " |")
    md += ["", "![robustness vs uncertainty magnitude](magnitude.png)", ""]
    return "\n".join(md) + "\n"


def need_markdown(rows: Sequence[Mapping], halfwidth: float) -> str:
    md = ["", f"## Samples needed for a +-{halfwidth * 100:g} pp 95 % CI", "",
          "| gait | type | n | scale | rate | trials | CI half-width now | samples needed |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['gait_id']} | {r['type']} | {r['n']} | {r['scale']:g} | {r['rate']:.2f} | "
                  f"{r['trials']} | {r['ci_halfwidth']:.3f} | {r['samples_for_halfwidth']} |")
    worst = samples_needed(0.5, halfwidth)
    md += ["", f"A rate near 0.5 needs {worst} samples whatever the gait (the worst case).", ""]
    return "\n".join(md) + "\n"
