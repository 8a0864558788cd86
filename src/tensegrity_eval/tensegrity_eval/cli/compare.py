"""``tensegrity-eval compare EXPERIMENT SIMULATION``: hardware vs twin success rates
(Fisher test, :func:`..report.write_comparison`)."""
from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    cm = sub.add_parser("compare", help="experiment vs simulation success rates (Fisher test)")
    cm.add_argument("experiment", help="campaign directory of the hardware runs")
    cm.add_argument("simulation", help="campaign directory of the twin runs")
    cm.add_argument("--out", help="where to write compare.md/csv (default: experiment dir)")
    cm.set_defaults(func=run)


def run(args) -> int:
    from tensegrity_eval.campaigns.campaign import load_outcomes
    from tensegrity_eval.analysis.report import compare_rows, compare_table, write_comparison

    dirs = [Path(args.experiment) / "trials", Path(args.simulation) / "trials"]
    for d in dirs:
        if not d.is_dir():
            print(f"tensegrity-eval compare: {d} does not exist", file=sys.stderr)
            return 2
    exp, sim = (load_outcomes(d) for d in dirs)
    path = write_comparison(exp, sim, args.out or args.experiment)
    print(compare_table(compare_rows(exp, sim)))
    print(f"\nwritten: {path}")
    return 0
