"""``tensegrity-eval navigate-study``: the planners compared over sampled robots
(:func:`..planning.study.navigation_study`, docs/navigation.md)."""
from __future__ import annotations

import os
import sys
import time

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.cli.common import model, physics_flag, physics_suffix


def add_parser(sub) -> None:
    from tensegrity_eval.planning.planner import OBJECTIVES
    from tensegrity_eval.planning.policy import navigation_objectives

    ns = sub.add_parser("navigate-study", help="goals 1 m downhill, uphill and across under "
                        "sampled parameters: robust vs fewest gaits, with/without re-planning")
    ns.add_argument("--samples", type=int, default=20)
    ns.add_argument("--seed", type=int, default=seeds.NAVIGATION,
                    help=f"sample seed (default {seeds.NAVIGATION})")
    ns.add_argument("--step-limit", type=int, default=40)
    every = ",".join(navigation_objectives())
    replanning = [o.name for o in OBJECTIVES.values() if o.needs_failures] + ["policy"]
    ns.add_argument("--planners", default=every,
                    help=f"objectives to compare (default {every}"
                         + (f"; {', '.join(replanning)} runs with re-planning only"
                            if replanning else "") + ")")
    ns.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    physics_flag(ns)
    ns.add_argument("--model", help="transition model JSON, or the one of a named library: "
                    "current (default), v1-nested")
    ns.add_argument("--out", default="out/navigation")
    ns.add_argument("--join", nargs="+", metavar="STUDY",
                    help="run nothing: join these navigate-study folders (the same sampled "
                         "robots and step limit, other planners; a planner two of them ran "
                         "must have navigated the same) into one study page in --out")
    ns.set_defaults(func=run)


def join(args) -> int:
    """``--join``: the parts' runs as one study page, each part's provenance in its header."""
    from tensegrity_eval.planning.study import (StudyMismatchError, join_studies,
                                                study_markdown, study_provenance, study_runs,
                                                write_study)

    try:
        parts = [(study_runs(d), study_provenance(d)) for d in args.join]
        settings = sorted({how.setting() for _, how in parts})
        if len(settings) > 1:
            raise StudyMismatchError(
                "the studies ran (step limit, engine, model) "
                + ", ".join(f"({k}, {e}, {m})" for k, e, m in settings)
                + ": a join compares planners under one step limit, engine and model")
        rows = join_studies([runs for runs, _ in parts])
    except ValueError as e:  # StudyMismatchError is one
        print(f"tensegrity-eval navigate-study: --join: {e}", file=sys.stderr)
        return 2
    header = (f"Joined by `tensegrity-eval navigate-study --join {' '.join(args.join)}` from "
              f"{len(parts)} studies of the same sampled robots (a planner two of them ran "
              "navigated the same in both):\n\n"
              + "\n\n".join(f"{k}. {how.paragraph}" for k, (_, how) in enumerate(parts, 1)))
    md, table = write_study(rows, args.out, header)
    print(study_markdown(table))
    print(f"wrote {md}")
    return 0


def run(args) -> int:
    from pathlib import Path

    if args.join:
        return join(args)

    from tqdm import tqdm

    from tensegrity_eval import code_version
    from tensegrity_eval.planning.study import (STUDY_GOALS, STUDY_VARIANTS, navigation_study,
                                                study_markdown, write_study)
    from tensegrity_eval.nodes.navigator_node import default_model_path
    from tensegrity_eval.planning.model import PlannerError
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool
    from tensegrity_eval.trial.probe import uncertainty_samples

    path = args.model or str(default_model_path())
    try:
        model(path)
    except PlannerError as e:
        print(f"tensegrity-eval navigate-study: {e}", file=sys.stderr)
        return 2
    planners = tuple(args.planners.split(","))
    if not set(planners) <= {o for o, _ in STUDY_VARIANTS}:
        print(f"tensegrity-eval navigate-study: --planners: use some of "
              f"{', '.join(dict.fromkeys(o for o, _ in STUDY_VARIANTS))}", file=sys.stderr)
        return 2
    samples = uncertainty_samples(args.seed, args.samples)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = len(samples) * len(STUDY_GOALS) * sum(o in planners for o, _ in STUDY_VARIANTS)
    t0 = time.perf_counter()
    with tqdm(total=n, desc="navigations", unit="run") as bar, \
            Pool(args.workers, physics=args.physics, executor=gait_executor_settings(),
                 progress=bar.update) as pool:
        rows = navigation_study(path, samples, pool, args.step_limit, planners=planners)
    wall = time.perf_counter() - t0
    header = study_header(args, n, wall, path, code_version())
    md, table = write_study(rows, out, header)
    print(study_markdown(table))
    print(f"wrote {md} ({wall:.0f} s)")
    return 0


def study_command(args) -> str:
    """The ``navigate-study`` command line that reruns this study (what navigation.md says
    produced it): every option that changes a navigation, none that only places files."""
    return (f"tensegrity-eval navigate-study --samples {args.samples} --seed {args.seed} "
            f"--step-limit {args.step_limit} --planners {args.planners}"
            f"{physics_suffix(args.physics)}"
            f"{' --model ' + args.model if args.model else ''}")


def study_header(args, n: int, wall: float, path: str, commit: str) -> str:
    """navigation.md's first paragraph: the command, the commit, what ran (``n``
    navigations, ``wall`` seconds) and the model file at ``path``."""
    from pathlib import Path

    return (f"Produced by `{study_command(args)}` at commit {commit} ({n} navigations on the "
            f"in-process {args.physics} twin, {wall:.0f} s on {args.workers} processes; model "
            f"{Path(path).name}). Goals 1 m from the start (x falls downhill); tolerance "
            f"0.1 m; at most {args.step_limit} gaits.")
