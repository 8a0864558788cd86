"""``tensegrity-eval calibrate EXPERIMENT... --bank BANK... --out DIR``: the robot's own
uncertainty from its repeated trials, and the calibrated robustness of every gait
(:func:`tensegrity_eval.calibration.run.run_calibration`, docs/calibration.md)."""
from __future__ import annotations

import sys


def add_parser(sub) -> None:
    cb = sub.add_parser("calibrate", help="the robot's uncertainty from its repeated trials "
                        "(docs/calibration.md)")
    cb.add_argument("experiments", nargs="+", metavar="EXPERIMENT",
                    help="campaign folders of the robot's trials (hardware, or a sim "
                         "campaign standing in for a robot: its sampled parameters are not read)")
    bank_arguments(cb)
    cb.add_argument("--draws", type=int, default=20000, help="draws of theta (default 20000)")
    cb.add_argument("--suggest", type=int, default=0, metavar="N",
                    help="also say which gait to run N more times to shrink the uncertainty "
                         "of every gait's calibrated robustness most (suggest.csv)")
    cb.add_argument("--out", default="out/calibration", help="output directory")
    cb.set_defaults(func=run)


def bank_arguments(parser) -> None:
    """--bank, --prior and --library: what a calibration and its check share."""
    parser.add_argument("--bank", nargs="+", required=True, metavar="BANK",
                        help="twin campaign folders whose trials cover the prior (every gait "
                             "to calibrate on and to predict)")
    parser.add_argument("--prior", metavar="CONFIG",
                        help="campaign config whose uncertainty is the prior (default: the "
                             "shipped robustness config, 0.4 x design)")
    parser.add_argument("--library", default="current",
                        help="gait library JSON or a named one (default current)")


def run(args) -> int:
    from tensegrity_eval.calibration.inference import CalibrationSettings
    from tensegrity_eval.calibration.model import CalibrationError
    from tensegrity_eval.calibration.run import run_calibration
    from tensegrity_eval.campaigns.config import CampaignConfigError
    from tensegrity_eval.trial.gait import GaitError, GaitLibrary, library_path

    if args.draws < 100 or args.suggest < 0:
        print("tensegrity-eval calibrate: --draws must be >= 100 and --suggest >= 0",
              file=sys.stderr)
        return 2
    try:
        library = GaitLibrary.load(library_path(args.library))
        result = run_calibration(args.experiments, args.bank, args.out, library, args.library,
                                 args.prior, CalibrationSettings(draws=args.draws),
                                 suggest_repeats=args.suggest)
    except (CalibrationError, CampaignConfigError, GaitError) as e:
        print(f"tensegrity-eval calibrate: {e}", file=sys.stderr)
        return 2
    print(result.files["summary"].read_text(), end="")
    print(f"written: {', '.join(str(p) for p in result.files.values())}")
    if result.outside:
        print("tensegrity-eval calibrate: the bank does not cover the calibrated robot on gait(s) "
              f"{', '.join(str(o.gait_id) for o in result.outside)}: extend it "
              f"({result.files['extend']}) and calibrate again", file=sys.stderr)
        return 3
    return 0
