"""``tensegrity-eval plan-model``: the transition model of the directional gaits,
measured on the twin (:func:`..planning.measure.measure_model`, docs/navigation.md)."""
from __future__ import annotations

import os
import sys
import time

from tensegrity_sim.registry import DEFAULT_ENGINE

from tensegrity_eval.campaigns import seeds
from tensegrity_eval.cli.common import physics_flag


def add_parser(sub) -> None:
    pm = sub.add_parser("plan-model", help="measure the transition model of the directional "
                        "gaits (success, displacement, heading) at several slope directions")
    pm.add_argument("--library", help="directional library JSON, or a named library shipped "
                                      "with the package: current (default), v1-nested, "
                                      "rule-none, rule-outcome, rule-design")
    pm.add_argument("--directions", default="0,90,180,270",
                    help="slope directions in the robot's frame [deg] (default 0,90,180,270)")
    pm.add_argument("--samples", type=int, default=24, help="samples per direction (default 24)")
    pm.add_argument("--seed", type=int, default=seeds.TRANSITION_MODEL,
                    help=f"sample seed (default {seeds.TRANSITION_MODEL})")
    pm.add_argument("--slope", type=float, default=5.0, help="slope of the ground [deg] (5)")
    pm.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    physics_flag(pm)
    pm.add_argument("--out", default="transition_model.json")
    pm.set_defaults(func=run)


def run(args) -> int:
    import math

    from tqdm import tqdm

    from tensegrity_eval import code_version
    from tensegrity_eval.trial.gait import (GaitError, GaitLibrary, default_library_path,
                                            library_path)
    from tensegrity_eval.planning.measure import measure_model, model_samples
    from tensegrity_eval.campaigns.loading import gait_executor_settings
    from tensegrity_eval.runtime.pool import Pool

    try:
        lib = GaitLibrary.load(library_path(args.library, directional=True) if args.library
                               else default_library_path("directional_gaits.json"))
        dirs = [math.radians(float(x)) for x in args.directions.split(",")]
    except (GaitError, ValueError) as e:
        print(f"tensegrity-eval plan-model: {e}", file=sys.stderr)
        return 2
    if args.samples < 1 or len(dirs) < 2:
        print("tensegrity-eval plan-model: --samples >= 1 and two or more --directions",
              file=sys.stderr)
        return 2
    slope = math.radians(args.slope)
    samples = model_samples(args.seed, args.samples, slope)
    n = len(lib.gaits) * len(dirs) * len(samples)
    t0 = time.perf_counter()
    with tqdm(total=n, desc="transition model", unit="trial") as bar, \
            Pool(args.workers, physics=args.physics, executor=gait_executor_settings(),
                 progress=bar.update) as pool:
        model = measure_model(lib, dirs, samples, pool, slope, {
            "command": "tensegrity-eval plan-model", "code_version": code_version(),
            **({"physics": args.physics} if args.physics != DEFAULT_ENGINE else {}),
            "samples": args.samples, "seed": args.seed, "slope_deg": args.slope,
            "directions_deg": args.directions, "trials": n})
    model.provenance["wall_s"] = round(time.perf_counter() - t0, 1)
    model.save(args.out)
    print(f"wrote {args.out}: {len(model.responses)} gaits x {len(dirs)} slope directions x "
          f"{len(samples)} samples ({n} trials, {time.perf_counter() - t0:.0f} s)")
    return 0
