"""``tensegrity-eval convergence``: time-step convergence of trial outcomes
(:mod:`..convergence`, docs/simulation.md)."""
from __future__ import annotations

import sys
import time

from tensegrity_sim.registry import REGISTRY

from tensegrity_eval.cli.common import CliError, gait_list, physics_flag, physics_suffix


def add_parser(sub) -> None:
    cv = sub.add_parser("convergence",
                        help="time-step convergence: base gaits x samples at dt, dt/2, dt/4")
    cv.add_argument("--config", help="campaign YAML for the samples (default: the packaged one)")
    cv.add_argument("--samples", type=int, help="samples (default: the campaign's, 50)")
    cv.add_argument("--gaits", help="gait ids (default: all; only scale-1.0 base gaits run)")
    cv.add_argument("--dt", default="4,2,1", help="time steps in ms, coarsest first (default 4,2,1)")
    cv.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    physics_flag(cv, help="the engine whose own time step is studied: "
                 + "; ".join(f"{s.name}: {s.time_step_setting}" for s in REGISTRY.values()))
    cv.add_argument("--out", default="out/convergence", help="output directory")
    cv.add_argument("--no-progress", action="store_true", help="no progress bar")
    cv.add_argument("--report", metavar="DIR",
                    help="only summarise the trials of an earlier run in DIR again")
    cv.set_defaults(func=run)


def run(args) -> int:
    from tensegrity_eval import code_version
    from tensegrity_eval.analysis import convergence as cv
    from tensegrity_eval.campaigns.config import CampaignConfigError
    from tensegrity_eval.campaigns.loading import load_config

    if args.report:
        try:
            path, summary = cv.summarise_again(
                args.report, f"Summarised again by `tensegrity-eval convergence --report "
                f"{args.report}` at commit {code_version()}.")
        except cv.ConvergenceError as e:
            print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
            return 2
        print(cv.table(summary))
        print(f"report: {path}")
        return 0

    try:
        dts = [float(x) * 1e-3 for x in args.dt.split(",") if x.strip()]
    except ValueError:
        print(f"tensegrity-eval convergence: --dt {args.dt!r}: give steps in ms like 4,2,1",
              file=sys.stderr)
        return 2
    if len(dts) < 2 or any(not 1e-4 <= d <= 5e-3 for d in dts) or len(set(dts)) != len(dts):
        print("tensegrity-eval convergence: --dt needs two or more distinct steps in "
              "0.1..5 ms", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("tensegrity-eval convergence: --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        config = load_config("robustness", args.config,
                             {"samples": args.samples, "gaits": gait_list(args.gaits),
                              "physics": args.physics})
    except (CampaignConfigError, CliError) as e:
        print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
        return 2
    n = len(cv.base_specs(config)) * len(dts)
    from tqdm import tqdm

    t0 = time.perf_counter()
    with tqdm(total=n, unit="trial", desc="convergence", dynamic_ncols=True,
              disable=args.no_progress) as bar:
        try:
            points = cv.run(config, sorted(dts, reverse=True), args.workers,
                            on_result=lambda p: bar.update(1))
        except cv.ConvergenceError as e:
            print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
            return 1
    wall = time.perf_counter() - t0
    header = (f"Produced by `tensegrity-eval convergence --samples {config.samples} --dt {args.dt}"
              f"{physics_suffix(config.physics)}` "
              f"at commit {code_version()} ({n} trials, {wall:.0f} s wall, {args.workers} "
              f"processes; base gaits {sorted({s.gait.gait_id for s in cv.base_specs(config)})}, "
              f"samples of the robustness campaign, seed {config.seed}).")
    path = cv.write(points, args.out, header)
    summary = cv.summarise(points)
    print(cv.table(summary))
    dt = cv.chosen_step(summary)
    print(f"\nlargest converged step: {dt * 1e3:g} ms" if dt else "\nno coarser step converged")
    print(f"report: {path}")
    return 0
