"""Simulation-based calibration of the calibration on the planted bank (docs/calibration.md,
Validation): ``python -m tests.sbc_planted [--robots 200] [--workers 2]`` prints each
hyperparameter's rank histogram, chi-square p and 90 % coverage, and the prediction of the
three gaits the experiments did not run. The twin's own check is ``tensegrity-eval
calibrate-check`` on a twin bank."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from tensegrity_eval import code_version
from tensegrity_eval.calibration.bank import Bank, Proposal
from tensegrity_eval.calibration.inference import CalibrationSettings, Model
from tensegrity_eval.calibration.model import HYPERPARAMETERS, Prior
from tensegrity_eval.calibration.validation import SbcSettings, run_sbc
from tests.planted import GAITS, MARGINALS, RUN, planted


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.sbc_planted", description=__doc__)
    ap.add_argument("--robots", type=int, default=200)
    ap.add_argument("--bank", type=int, default=1500, help="planted bank trials per gait")
    ap.add_argument("--draws", type=int, default=20000)
    ap.add_argument("--bins", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    bank = Bank.synthetic(Proposal.covering(MARGINALS), list(GAITS), args.bank, planted,
                          np.random.default_rng(20261224))
    model = Model(bank, Prior(MARGINALS), CalibrationSettings(draws=args.draws))
    r = run_sbc(model, SbcSettings(robots=args.robots, gaits=RUN, bins=args.bins),
                workers=args.workers)
    print(f"commit {code_version()}: {args.robots} planted robots, {len(RUN)} gaits x 10 repeats, "
          f"bank {args.bank} per gait, {args.draws} draws, {time.perf_counter() - t0:.0f} s")
    print("| hyperparameter | rank histogram | chi-square p | 90 % coverage | mean contraction |")
    print("|---|---|---|---|---|")
    for name, h, p, c, k in zip(HYPERPARAMETERS, r.histograms(), r.chi_square_p(), r.coverage(),
                                r.contraction(), strict=True):
        print(f"| {name} | {' '.join(map(str, h))} | {p:.3f} | {c:.3f} | {k:.2f} |")
    mae, prior, cov = r.prediction_errors()
    print(f"unseen gaits: error {mae:.3f} (prior's {prior:.3f}), interval coverage {cov:.3f}; "
          f"effective draws median {np.median([x.ess for x in r.robots]):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
