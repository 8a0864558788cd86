"""``tensegrity-eval campaign ANALYSIS``: a campaign (a kind of :data:`..campaign.
ANALYSES`) on an executor of :data:`..runtime.executors.EXECUTORS`, its table and report; with
``--physics both``, on each twin engine and compared trial by trial (:mod:`..crossengine`)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE

from tensegrity_eval.cli.common import CliError, executor_flag, gait_list, physics_flag

#: The campaign config fields offered as ``tensegrity-eval campaign`` flags.
CAMPAIGN_FLAGS = ("samples", "seed", "std_factor", "sampler", "workers", "backend",
                  "settle_timeout", "poll", "physics", "actuation", "actuation_correlation",
                  "stroke_end", "face_sensor")


def add_parser(sub) -> None:
    from tensegrity_eval.campaigns.analyses import ANALYSES
    from tensegrity_eval.campaigns.config import CAMPAIGN_SETTINGS

    cp = sub.add_parser("campaign", help="run a sensitivity or robustness campaign")
    cp.add_argument("analysis", choices=tuple(ANALYSES))
    cp.add_argument("--config", help="campaign YAML (see tensegrity_eval.campaigns.campaign)")
    cp.add_argument("--gaits", help="gait ids, e.g. 1,2,10 (default: all)")
    for name in CAMPAIGN_FLAGS:  # the config's fields, from its settings table
        if name != "physics":
            CAMPAIGN_SETTINGS[name].add_argument(cp)
    physics_flag(cp, both=True, default=None,
                 help=f"default: the config's, {DEFAULT_ENGINE}; both: the campaign on "
                 f"{' and on '.join(COMPARED_ENGINES)} into OUT/<engine>, then compared trial by "
                 "trial (OUT/engines.md: whether each gait's robustness holds on both)")
    cp.add_argument("--out", help="output directory (default out/<campaign>)")
    cp.add_argument("--namespace", action="append",
                    help="use the running robot node in this namespace (repeatable) "
                         "instead of starting sim nodes")
    executor_flag(cp)
    cp.add_argument("--scheduler", help="dask: address of a running scheduler, e.g. "
                    "tcp://10.0.0.5:8786 (dask-jobqueue, Kubernetes, dask-scheduler)")
    cp.add_argument("--operator", choices=("console", "topic"), default="console",
                    help="hw backend: who answers the robot's operator prompts -- this terminal "
                         "(console, default), or a program on the operator topics (topic: "
                         "`ros2 run tensegrity_hw sim_operator` for an emulated robot, a GUI)")
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=run, resumes=True)  # its finished trials are kept


def run(args) -> int:
    from tensegrity_eval.campaigns.analyses import ANALYSES
    from tensegrity_eval.campaigns.config import CampaignConfigError
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.runtime.executors import EXECUTORS
    from tensegrity_eval.analysis.study_config import BOTH

    engines = BOTH if args.physics == "both" else (args.physics,)
    try:
        configs = [load_config(args.analysis, args.config,
                               {"gaits": gait_list(args.gaits),
                                **{k: getattr(args, k) for k in CAMPAIGN_FLAGS},
                                "physics": e}) for e in engines]
    except (CampaignConfigError, CliError) as e:
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 2
    if args.scheduler and args.executor != "dask":
        print("tensegrity-eval campaign: --scheduler needs --executor dask", file=sys.stderr)
        return 2
    if args.namespace and EXECUTORS[args.executor].in_process:
        print("tensegrity-eval campaign: --namespace needs --executor graph", file=sys.stderr)
        return 2
    if len(engines) > 1 and (args.namespace or configs[0].backend != RobotKind.SIM):
        print("tensegrity-eval campaign: --physics both runs the twin on each engine: not "
              "with --namespace or the hw backend", file=sys.stderr)
        return 2
    out = args.out or f"out/{configs[0].campaign}"
    if len(engines) == 1:
        return _campaign(args, configs[0], out)

    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.crossengine import CrossEngineError, holds_table, write

    codes = [_campaign(args, c, str(Path(out) / c.physics)) for c in configs]
    if any(codes):
        print("tensegrity-eval campaign: not compared across engines: a campaign did not "
              "finish (run the same command again to resume)", file=sys.stderr)
        return max(codes)
    if not ANALYSES[configs[0].analysis].across_engines:
        return 0
    try:
        md, _csv, rows = write(Path(out) / engines[0], Path(out) / engines[1], out,
                               f"Produced by `tensegrity-eval campaign {args.analysis} "
                               f"--physics both --out {out}` at commit {code_version()}.")
    except CrossEngineError as e:
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 1
    print(f"\nwhether each gait's robustness holds on both engines ({' and '.join(engines)}):")
    print(holds_table(rows, *engines))
    print(f"report: {md}")
    return 0


def _campaign(args, config, out: str) -> int:
    """Run one campaign of ``config`` into ``out`` and print its table (exit status)."""
    from tensegrity_eval.campaigns.analyses import ANALYSES
    from tensegrity_eval.campaigns.config import CampaignError
    from tensegrity_eval.runtime.executors import EXECUTORS, ExecutorError, run_executor
    from tensegrity_eval.logs.errors import LogError
    from tensegrity_eval.runtime.runner import EvalError

    from tensegrity_eval.campaigns.campaign import warn_unstable

    # said before it runs: these parameters make the step unstable
    warn_unstable(config, lambda text: print(text, file=sys.stderr))
    t0 = time.perf_counter()
    summary: list = []
    try:
        outcomes, files = run_executor(config, out, args.executor, args.scheduler,
                                     progress=not args.no_progress, summary=summary,
                                     namespaces=args.namespace or None,
                                     **({"operator_console": config.backend == RobotKind.HW
                                         and args.operator == "console"}
                                        if not EXECUTORS[args.executor].in_process else {}))
    except (EvalError, ExecutorError, CampaignError, LogError) as e:
        if summary:
            print(summary[0].text(), file=sys.stderr)
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    print(f"\n{len(outcomes)} trials in {out} ({wall:.0f} s wall, {config.workers} worker(s)"
          f"{', ' + config.physics if config.backend == RobotKind.SIM else ''})")
    print(ANALYSES[config.analysis].summary(outcomes))
    print(f"\n{summary[0].text()}")
    print(f"report: {files['report']}")
    return 0 if summary[0].complete else 3
