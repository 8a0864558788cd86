"""``tensegrity-eval gaits list`` / ``gaits search``: the gait library, and its search
in the twin (:mod:`..search`)."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.cli.common import executor_flag, physics_flag
from tensegrity_eval.search.settings import RULES


def add_parser(sub) -> None:

    gaits = sub.add_parser("gaits", help="the gait library").add_subparsers(dest="gaits_cmd",
                                                                            required=True)
    gl = gaits.add_parser("list", help="print the gait library as a table")
    gl.add_argument("--library", help="library JSON, or a named library shipped with the "
                                      "package: current (default), v1-nested, rule-none, "
                                      "rule-outcome, rule-design (docs/gaits.md)")
    gl.add_argument("--directional", action="store_true",
                    help="the directional library (config/directional_gaits.json): the most "
                         "robust gait to each adjacent face, with its direction on the slope")
    gl.set_defaults(func=run_list)
    gs = gaits.add_parser("search", help="search the directional library and the study set "
                          "for robustness (racing over the campaign's uncertainty)")
    gs.add_argument("--seed", type=int, default=seeds.SEARCH,
                    help=f"seed of the search samples (default {seeds.SEARCH}; the campaign "
                         f"uses {seeds.CAMPAIGN}, the independent evaluation seed + 1)")
    gs.add_argument("--samples", type=int, default=24, help="search samples (default 24)")
    gs.add_argument("--eval-samples", type=int, default=50,
                    help="independent evaluation samples per gait (default 50)")
    gs.add_argument("--screen", type=int, default=128,
                    help="Sobol candidates screened per start face and actuator count (default 128)")
    gs.add_argument("--rungs", help="comma-separated sample counts of the racing rungs "
                                    "(default samples/8, samples/3, samples)")
    gs.add_argument("--start", default="TC-6,TO-5", help="start faces (default TC-6,TO-5)")
    gs.add_argument("--counts", default="3,4,5", help="actuator counts (default 3,4,5)")
    gs.add_argument("--rule", choices=tuple(RULES), default="design",
                    help="what every used actuator of a finalist must satisfy (docs/gaits.md): "
                         "none; outcome (leaving it out changes >= --outcome-k of the search "
                         "samples' outcomes, either way); loss (leaving it out costs >= "
                         "--outcome-k of their successes, net); design (at the design point, "
                         "leaving it out stops the roll or costs margin; default)")
    gs.add_argument("--outcome-k", type=int, default=2,
                    help="the outcome and loss rules' k, in search samples (default 2)")
    gs.add_argument("--finalists", type=int, default=4,
                    help="each cell's budget: candidates passing the rule evaluated on "
                         "every search sample (default 4)")
    gs.add_argument("--rule-checks", type=int, default=16,
                    help="the most candidates per cell the rule is checked on before the "
                         "cell is left short of its finalists (default 16)")
    gs.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes (default: the number of cores)")
    executor_flag(gs, in_process_only=True, what="the probe trials")
    gs.add_argument("--scheduler", help="dask: address of a running scheduler")
    physics_flag(gs)
    gs.add_argument("--out-dir", default="out/search",
                    help="writes gaits.json, directional_gaits.json, search_log.csv and "
                         "directions/<start>_<target>.json (a study set per direction "
                         "whose every actuator count has a gait; default out/search)")
    gs.set_defaults(func=run_search)  # a search starts again (its log kept)
    gm = gaits.add_parser("merge", help="one library from searches of different start faces "
                          "under the same rule, seeds and budget (what one search of all "
                          "their faces gives: each face draws its own stream)")
    gm.add_argument("searches", nargs="+", metavar="DIR",
                    help="--out-dir folders of finished `gaits search` runs, one per start "
                         "face (e.g. --start TC-6 and --start TO-5)")
    gm.add_argument("--out-dir", required=True,
                    help="writes what `gaits search` writes: gaits.json (when the faces "
                         "cover TC-6 and TO-5), directional_gaits.json, search_log.csv, "
                         "directions/")
    gm.set_defaults(func=run_merge)


def run_list(args) -> int:
    from tensegrity_eval.trial.gait import (GaitError, GaitLibrary, default_library_path,
                                            directional_table, library_path, library_table)

    try:
        path = (library_path(args.library, args.directional) if args.library else
                default_library_path("directional_gaits.json" if args.directional
                                     else "gaits.json"))
        lib = GaitLibrary.load(path)
    except GaitError as e:
        print(f"tensegrity-eval gaits list: {e}", file=sys.stderr)
        return 2
    print(directional_table(lib) if args.directional else library_table(lib))
    prov = lib.provenance
    if prov:
        print(f"\nsearched with seed {prov.get('settings', {}).get('seed', prov.get('seed'))}, "
              f"code {prov.get('code_version')}, {prov.get('total_wall_s')} s wall, "
              f"{prov.get('trials', '?')} trials")
    return 0


def run_search(args) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from tensegrity_eval.runtime.executors import ExecutorError
    from tensegrity_eval.search.settings import SearchError, SearchSettings
    from tensegrity_eval.search.library import PARTIAL_LOG, keep_partial_log
    from tensegrity_eval.search.racing import run_search

    s = SearchSettings()
    try:
        s = replace(s, seed=args.seed, eval_seed=args.seed + 1, workers=args.workers,
                    pool_mode=args.executor, scheduler=args.scheduler, screen=args.screen,
                    physics=args.physics, rule=args.rule, outcome_k=args.outcome_k,
                    finalists=args.finalists, rule_checks=args.rule_checks,
                    samples=args.samples, eval_samples=args.eval_samples,
                    rungs=tuple(int(x) for x in args.rungs.split(",")) if args.rungs
                    else tuple(sorted({max(1, args.samples // 8), max(1, args.samples // 3),
                                       args.samples})),
                    start_faces=tuple(args.start.split(",")),
                    counts=tuple(int(x) for x in args.counts.split(","))).validated()
    except (SearchError, ValueError) as e:
        print(f"tensegrity-eval gaits search: {e}", file=sys.stderr)
        return 2
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tqdm(desc="gait search", unit="trial", dynamic_ncols=True, mininterval=1.0) as bar:
        def say(msg):
            bar.write(msg)
        log: list[dict] = []
        partial = out / PARTIAL_LOG
        try:
            res = run_search(s, progress=say, bar=bar, log=log,
                             on_cell=lambda rows: keep_partial_log(rows, partial))
        except (SearchError, ExecutorError) as e:
            keep_partial_log(log, partial)
            print(f"tensegrity-eval gaits search: {e}; the log of what it measured: "
                  f"{partial} ({len(log)} rows)", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            keep_partial_log(log, partial)
            print(f"tensegrity-eval gaits search: stopped; the log of what it measured: "
                  f"{partial} ({len(log)} rows, the cell in progress included); a search "
                  "does not resume: the same command starts it again", file=sys.stderr)
            raise
    _write(res, out, s.rule)
    partial.unlink(missing_ok=True)  # search_log.csv has every row now
    print(f"({res.directional.provenance['trials']} trials on {s.workers} workers, "
          f"{time.perf_counter() - t0:.0f} s)")
    return 0


def _write(res, out: Path, rule: str) -> None:
    """Save a search's (or a merge's) libraries and log into ``out`` and print what they
    hold: the study set's gaps, the rung, necessity and budget summaries, the nesting."""
    from tensegrity_eval.search.library import (budget_summary, necessity_summary,
                                                nesting_markdown, rung_summary)
    from tensegrity_eval.trial.gait import default_library_path

    if res.study is None:
        print("no study set: the search did not cover TC-6 and TO-5 with 3, 4 and 5 actuators",
              file=sys.stderr)
    else:
        for m in res.study.provenance.get("missing", []):
            towards = ("in any direction" if m["target_face"] is None
                       else f"-> {m['target_face']}")
            print(f"the study set has no {m['start_face']} gait {towards} with "
                  f"{m['n_actuators']} actuators (ids {m['gait_ids']} left out): no "
                  f"candidate that passes the rule '{rule}'", file=sys.stderr)
    res.save(out)
    print(rung_summary(res.log))
    print(necessity_summary(res.log))
    print(budget_summary(res.log))
    print(nesting_markdown(res.directional))
    print(f"wrote {len(res.directional.gaits)} directional gaits"
          f"{'' if res.study is None else f' and the {len(res.study.gaits)}-gait study set'} "
          f"and the search log to {out}; install with: cp {out}/*gaits.json "
          f"{default_library_path().parent}/")


def run_merge(args) -> int:
    from tensegrity_eval.search.library import merge_searches
    from tensegrity_eval.search.settings import SearchError

    try:
        res = merge_searches(args.searches)
    except SearchError as e:
        print(f"tensegrity-eval gaits merge: {e}", file=sys.stderr)
        return 2
    prov = res.directional.provenance
    for part in prov["parts"]:
        print(f"{part['search']}: {', '.join(part['start_faces'])}, code "
              f"{part['code_version']}, {part['trials']} trials in {part['total_wall_s']} s")
    _write(res, Path(args.out_dir), prov["rule"]["name"])
    return 0
