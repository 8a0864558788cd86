"""``tensegrity-eval calibrate-check --bank BANK... --out DIR``: simulation-based
calibration of the calibration -- robots drawn from the prior, their experiments
simulated from the bank, each calibrated, its hidden truth ranked in its posterior
(:func:`tensegrity_eval.calibration.check_run.run_check`, docs/calibration.md)."""
from __future__ import annotations

import os
import sys

from tensegrity_eval.cli.calibrate import bank_arguments


def add_parser(sub) -> None:
    cc = sub.add_parser("calibrate-check", help="does the calibration recover robots drawn from "
                        "its prior? rank histograms and coverage (docs/calibration.md)")
    bank_arguments(cc)
    cc.add_argument("--robots", type=int, default=200, help="synthetic robots (default 200)")
    cc.add_argument("--repeats", type=int, default=10,
                    help="trials of each experiment gait per robot (default 10)")
    cc.add_argument("--gaits", type=int, nargs="+", metavar="ID",
                    help="the experiment's gaits (default: the 3 whose robustness varies "
                         "most over the prior's robots)")
    cc.add_argument("--draws", type=int, default=20000, help="draws of theta per robot (default 20000)")
    cc.add_argument("--bins", type=int, default=10, help="rank-histogram bins (default 10)")
    cc.add_argument("--seed", type=int, default=0, help="of the robots and their trials")
    cc.add_argument("--workers", type=int, default=0,
                    help="processes (0 = one per core of this machine; the numbers do not "
                         "depend on it)")
    cc.add_argument("--out", default="out/calibration-check", help="output directory")
    cc.set_defaults(func=run)


def run(args) -> int:
    from tqdm import tqdm

    from tensegrity_eval.calibration.check_run import run_check
    from tensegrity_eval.calibration.inference import CalibrationSettings
    from tensegrity_eval.calibration.model import CalibrationError
    from tensegrity_eval.calibration.validation import SbcSettings
    from tensegrity_eval.campaigns.config import CampaignConfigError
    from tensegrity_eval.trial.gait import GaitError, GaitLibrary, library_path

    if args.draws < 100 or args.workers < 0:
        print("tensegrity-eval calibrate-check: --draws must be >= 100 and --workers >= 0",
              file=sys.stderr)
        return 2
    workers = args.workers or len(os.sched_getaffinity(0))
    try:
        sbc = SbcSettings(robots=args.robots, repeats=args.repeats, gaits=tuple(args.gaits or ()),
                          bins=args.bins, seed=args.seed)
        library = GaitLibrary.load(library_path(args.library))
        with tqdm(total=args.robots, unit="robot", desc="calibrate-check", dynamic_ncols=True,
                  file=sys.stderr) as bar:
            result = run_check(args.bank, args.out, library, args.prior,
                               CalibrationSettings(draws=args.draws), sbc, workers,
                               progress=lambda done, total: bar.update(done - bar.n))
    except (CalibrationError, CampaignConfigError, GaitError) as e:
        print(f"tensegrity-eval calibrate-check: {e}", file=sys.stderr)
        return 2
    print(result.files["summary"].read_text(), end="")
    print(f"written: {', '.join(str(p) for p in result.files.values())}")
    if result.failed:
        print(f"tensegrity-eval calibrate-check: {len(result.failed)} criterion/criteria fail "
              "(summary.md, Verdict)", file=sys.stderr)
        return 1
    return 0
