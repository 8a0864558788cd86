"""The robustness study as one command: the paper's campaign and findings, and what the
paper left open.

``tensegrity-eval study`` (``make study``):

1. the robustness campaign of the study set (18 gaits x ``samples``) **through the ROS
   graph** (sim nodes, MCAP logs: the same code path as ``tensegrity-eval campaign``);
2. F1-F3 tested with statistics (:mod:`tensegrity_eval.analysis.findings`) -> ``findings.csv``,
   ``findings.md``, ``findings.png``, with the failure modes of every gait;
3. robustness vs uncertainty magnitude: every base gait at std = f x design for each
   ``magnitude.std_factors`` (in-process twin, the campaign's sampler and seed) ->
   ``magnitude.csv``, ``magnitude.png``;
4. first-order and total Sobol indices of success and of travel per gait type (SALib,
   Saltelli/Sobol' design in the unit cube mapped through the campaign's marginals, N
   doubled from ``sobol.n_start`` until every 95 % bootstrap CI is at most
   ``sobol.max_ci_width`` wide or N reaches ``sobol.n``), next to the one-at-a-time
   tornado ranking -> ``sobol.csv``, ``sobol.md``;
5. how many samples a user needs: per gait, the sample count at which the Wilson 95 %
   CI of its observed rate is +-``ci_halfwidth``.

Everything is written to ``--out``; the summary files (not the trial logs) are copied to
``--docs`` when given (``make study`` uses ``docs/study``).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tensegrity_sim.registry import DEFAULT_ENGINE

from tensegrity_eval import code_version
from tensegrity_eval.analysis import crossengine
from tensegrity_eval.analysis.f1_directions import F1DirectionsError, study_section
from tensegrity_eval.analysis.findings import (failure_modes, findings, findings_csv, plot_findings,
                                               trials_from_outcomes)
from tensegrity_eval.analysis.report import robustness_rows
from tensegrity_eval.analysis.sensitivity import magnitude_sweep, samples_needed, sobol_indices, tornado
from tensegrity_eval.analysis.study_config import (StudyConfig, StudyConfigError, campaign_dir,
                                                   physics_arg)
from tensegrity_eval.analysis.study_report import (csv_text, designs_markdown, graph_vs_inprocess,
                                                   plot_magnitude, publish, sobol_csv, sobol_markdown,
                                                   study_markdown)
from tensegrity_eval.campaigns.campaign import warn_unstable
from tensegrity_eval.campaigns.loading import gait_executor_settings, load_config
from tensegrity_eval.logs.render import render_examples
from tensegrity_eval.runtime.executors import run_executor
from tensegrity_eval.runtime.pool import Pool


# ---- the whole study ----------------------------------------------------------------------
def run_study(cfg: StudyConfig, out: str | Path, docs: str | Path | None = None,
              say=print, progress: bool = True, campaign_only: bool = False) -> dict[str, Any]:
    """Run every part (``campaign_only``: the campaign and what is computed from its
    trials, not the in-process magnitude sweep and Sobol' indices, whose files in
    ``docs`` stay as they are); returns {'complete': bool, 'files': [...], 'wall_s': {...}}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    f1 = f1_section(cfg)  # before any trial: a folder that cannot be read fails here
    runs, marginals = run_campaigns(cfg, out, wall, say, progress)
    primary, first = cfg.physics[0], cfg.designs[0]
    outcomes = runs[(first, primary)][0]
    summaries = [sm for _, sm in runs.values()]
    complete = all(sm is not None and sm.complete for sm in summaries)
    trials = trials_from_outcomes(outcomes)
    header, engines_header = study_header(cfg, len(runs), campaign_only)
    rows = findings(trials, seed=cfg.seed)
    both_text, csv_rows = findings_of_every_run(cfg, runs, rows, out, engines_header)
    both_text += designs_markdown(cfg, runs, csv_rows)
    (out / "findings.csv").write_text(findings_csv(csv_rows))
    plot_findings(trials, out / "findings.png")
    need = samples_needed_rows(outcomes, cfg.ci_halfwidth)
    (out / "samples_needed.csv").write_text(csv_text(need))
    examples = render_examples(outcomes, out)
    if campaign_only:
        mag, sob, tor = [], [], {}
        cross = ("\n## Uncertainty magnitude and Sobol' indices\n\nNot run by this command "
                 "(`--campaign-only`): magnitude.csv/png and sobol.csv/md are those of the "
                 "last full run (their provenance: README.md of this folder).\n")
    else:
        mag, cross, sob, tor = in_process_parts(cfg, trials, marginals, out, wall, progress)
    wall["total"] = time.perf_counter() - t0
    md = study_markdown(rows, failure_modes(trials), header, examples, mag, cross, need,
                        cfg.ci_halfwidth, sob, tor, wall, None if complete else summaries,
                        both_text, f1)
    (out / "findings.md").write_text(md)
    names = ["findings.md", "findings.csv", "findings.png", "magnitude.csv", "magnitude.png",
             "samples_needed.csv", "sobol.csv", "sobol.md"]
    if len(cfg.physics) > 1:
        names += ["engines.md", "engines.csv"]
    files = [out / n for n in names if (out / n).exists()] + list(examples.values())
    if (out / "robustness" / "results.csv").exists():
        files.append(out / "robustness" / "results.csv")
    if docs:
        publish(files, docs)
    incomplete = next((sm for sm in summaries if sm is None or not sm.complete), None)
    return {"complete": complete, "files": files, "wall_s": wall, "rows": csv_rows,
            "summary": incomplete if not complete else summaries[0]}


def f1_section(cfg: StudyConfig) -> str:
    """findings.md's "F1 per rolling direction" from ``cfg.f1_directions`` ("" if none)."""
    if not cfg.f1_directions:
        return ""
    rolls = [(g.start_face, g.expected_face) for g in cfg.library.select(cfg.gait_ids)
             if g.gait_type == "TC-TO"]
    try:
        return study_section(cfg.library_name, rolls, cfg.f1_directions)
    except F1DirectionsError as e:
        raise StudyConfigError(f"study config field 'f1_directions': {e}") from None


def run_campaigns(cfg: StudyConfig, out: Path, wall: dict[str, float], say=print,
                  progress: bool = True) -> tuple[dict[tuple[str, str], tuple], Any]:
    """The study's robustness campaign under each actuation design on each engine, on the
    study's executor: ({(design, engine): (outcomes, summary or None)}, the campaign's
    marginals); each campaign's wall time [s] goes into ``wall``."""
    runs = {}
    camp = None
    for design in cfg.designs:
        for physics in cfg.physics:
            t1 = time.perf_counter()
            name = "study" if physics == cfg.physics[0] else f"study-{physics}"
            over = {"library": cfg.library_path, "gaits": cfg.gait_ids, "samples": cfg.samples,
                    "seed": cfg.seed, "workers": cfg.workers, "physics": physics,
                    "campaign": name if design == cfg.designs[0] else f"{name}-{design}"}
            if design != "shared":
                over.update(actuation=design,
                            actuation_correlation=cfg.actuation_correlation)
            camp = load_config("robustness", None, over)
            warn_unstable(camp, say)
            summary: list = []
            outs, _files = run_executor(camp, out / campaign_dir(cfg, physics, design),
                                        cfg.executor, progress=progress, summary=summary)
            runs[(design, physics)] = (outs, summary[0] if summary else None)
            what = ", ".join(([physics] if len(cfg.physics) > 1 else [])
                             + ([cfg.design_label(design)] if len(cfg.designs) > 1 else []))
            where = "ROS graph" if cfg.executor == "graph" else f"{cfg.executor} executor"
            wall[f"campaign ({where}{', ' + what if what else ''})"] = \
                time.perf_counter() - t1
    assert camp is not None  # a study has at least one design and one engine
    return runs, camp.marginals


def study_header(cfg: StudyConfig, campaigns: int, campaign_only: bool) -> tuple[str, str]:
    """(findings.md's first paragraph: the command that reproduces the study, the commit,
    what ran where; the same for engines.md), ``campaigns`` the number of campaigns."""
    primary, first = cfg.physics[0], cfg.designs[0]
    engines = (f" on the {primary} twin" if len(cfg.physics) == 1 and primary != DEFAULT_ENGINE
               else f" on each of {' and '.join(cfg.physics)}" if len(cfg.physics) > 1 else "")
    designs = (f", under the actuation designs {' and '.join(cfg.design_label(x) for x in cfg.designs)}"
               if len(cfg.designs) > 1 else "" if first == "shared" else
               f", actuation {cfg.design_label(first)}")
    args = "".join([
        f" --config {cfg.source}" if cfg.source else "",
        f" --physics {physics_arg(cfg.physics)}" if cfg.physics != (DEFAULT_ENGINE,) else "",
        f" --actuation {','.join(cfg.designs)}" if cfg.designs != ("shared",) else "",
        f" --actuation-correlation {cfg.actuation_correlation:g}"
        if cfg.actuation_correlation else "",
        f" --library {cfg.library_name}" if cfg.library_name != "current" else "",
        f" --executor {cfg.executor}" if cfg.executor != "graph" else "",
        f" --f1-directions {','.join(cfg.f1_directions)}" if cfg.f1_directions else "",
        " --campaign-only" if campaign_only else ""])
    header = (f"Produced by `tensegrity-eval study{args}` at commit {code_version()}: "
              f"{len(cfg.gait_ids)} gaits x {cfg.samples} samples (seed {cfg.seed}) "
              + ("through the ROS graph on " if cfg.executor == "graph" else
                 f"in-process ({cfg.executor} executor) on ")
              + f"{cfg.workers} sim workers{engines}{designs}; library "
              f"{cfg.library_name}.")
    engines_header = header
    if campaigns > 1:
        header += (f" The tables are the {primary} campaign's"
                   f"{' under ' + cfg.design_label(first) if len(cfg.designs) > 1 else ''}; "
                   f"the verdicts on every engine and design follow them.")
    return header, engines_header


def findings_of_every_run(cfg: StudyConfig, runs: dict, rows: list, out: Path,
                          engines_header: str) -> tuple[str, list[dict]]:
    """(the joint verdicts of two engines as markdown, or ""; findings.csv's rows of every
    actuation design and engine); ``rows``: the primary campaign's findings. With two
    engines, the first design's campaigns are also compared trial by trial into
    engines.md/.csv."""
    primary, first = cfg.physics[0], cfg.designs[0]
    both_text, csv_rows = "", []
    for design in cfg.designs:
        label = cfg.design_label(design)
        if len(cfg.physics) > 1:
            second = cfg.physics[1]
            rows_d = crossengine.findings_by_engine(runs[(design, primary)][0],
                                                    runs[(design, second)][0], primary, second,
                                                    seed=cfg.seed)
            if design == first:
                crossengine.write(out / campaign_dir(cfg, primary), out / campaign_dir(cfg, second),
                                  out, header=engines_header + " Both campaigns compared by the "
                                  "same command; each disagreement class is explained in "
                                  "docs/simulation.md, \"Cross-engine verdicts\".", seed=cfg.seed)
                both_text = crossengine.joint_markdown(rows_d, primary, second)
        else:
            rows_d = [{"engine": primary, **r} for r in (
                rows if design == first else
                findings(trials_from_outcomes(runs[(design, primary)][0]), seed=cfg.seed))]
        csv_rows += [{"library": cfg.library_name, "actuation": label, **r} for r in rows_d]
    return both_text, csv_rows


def samples_needed_rows(outcomes, halfwidth: float) -> list[dict]:
    """samples_needed.csv's rows: per gait its rate, its interval's half-width and the
    samples at which the Wilson 95 % interval of that rate is +-``halfwidth``."""
    return [{"gait_id": r["gait_id"], "type": r["type"], "n": r["n_actuators"],
             "scale": r["scale"], "rate": round(r["success_rate"], 4), "trials": r["trials"],
             "ci_halfwidth": round((r["ci_high"] - r["ci_low"]) / 2, 4),
             "samples_for_halfwidth": samples_needed(r["success_rate"], halfwidth)}
            for r in robustness_rows(outcomes)]


def in_process_parts(cfg: StudyConfig, trials, marginals, out: Path, wall: dict[str, float],
                     progress: bool = True):
    """The in-process twin's parts: the magnitude sweep (with its cross-check against
    the graph's trials) and the Sobol' indices with the tornado runs of their gaits;
    writes their files; returns (magnitude rows, cross-check text, Sobol results,
    tornados)."""
    with tqdm(desc="study (in-process)", unit="trial", dynamic_ncols=True, mininterval=1.0,
              disable=not progress) as bar, \
            Pool(cfg.workers, physics=cfg.physics[0], executor=gait_executor_settings(),
                 progress=bar.update) as pool:
        t1 = time.perf_counter()
        per_sample: dict = {}
        mag = magnitude_sweep(cfg, pool, per_sample)
        wall["uncertainty magnitude"] = time.perf_counter() - t1
        cross = graph_vs_inprocess(trials, per_sample, marginals, cfg)
        (out / "magnitude.csv").write_text(csv_text(mag))
        plot_magnitude(mag, out / "magnitude.png")
        t1 = time.perf_counter()
        sob, tor = [], {}
        for gid in cfg.sobol_gaits:
            g = cfg.library.get(gid)
            tor[gid] = tornado(pool, g)
            sob.append(sobol_indices(cfg, pool, g, say=bar.write))
        wall["Sobol + tornado"] = time.perf_counter() - t1
    if sob:
        (out / "sobol.csv").write_text(sobol_csv(sob, tor))
        (out / "sobol.md").write_text("# Sobol' indices vs the tornado ranking\n\n"
                                      + sobol_markdown(sob, tor))
    return mag, cross, sob, tor
