"""``tensegrity-eval report DIR``: every table and figure rebuilt from a campaign's MCAP
logs (:func:`..report.write_report`; bad logs moved to trials/corrupt/)."""
from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    rp = sub.add_parser("report", help="rebuild every table and figure from the MCAP logs")
    rp.add_argument("dir")
    rp.set_defaults(func=run)


def run(args) -> int:
    from tensegrity_eval.campaigns.campaign import load_outcomes
    from tensegrity_eval.logs.mcaplog import LogError
    from tensegrity_eval.analysis.study import BOTH

    trials = Path(args.dir) / "trials"
    if not trials.is_dir() and all((Path(args.dir) / e / "trials").is_dir() for e in BOTH):
        return _report_both(args)
    if not trials.is_dir():
        print(f"tensegrity-eval report: {trials} does not exist", file=sys.stderr)
        return 2
    bad: list = []
    stuck: list = []  # bad logs a read-only trials/ keeps in place
    try:
        outcomes = load_outcomes(trials, bad, stuck)
    except (LogError, ValueError, OSError) as e:
        print(f"tensegrity-eval report: {e}", file=sys.stderr)
        return 2
    from tensegrity_eval.analysis.report import write_report

    campaigns = sorted({o.record.campaign for o in outcomes})
    try:
        files = write_report(outcomes, args.dir, title=", ".join(campaigns))
    except OSError as e:
        print(f"tensegrity-eval report: cannot write to {args.dir}: {e.strerror}", file=sys.stderr)
        return 2
    for path, why in bad:
        print(f"tensegrity-eval report: left out a bad trial log, moved to {path}: {why}",
              file=sys.stderr)
    for _path, why in stuck:
        print(f"tensegrity-eval report: left out a bad trial log: {why}", file=sys.stderr)
    print(f"{len(outcomes)} trials; report: {files['report']}")
    if bad or stuck:
        print(f"{len(bad) + len(stuck)} bad trial log(s) left out"
              f"{f' ({len(stuck)} could not be moved to corrupt/)' if stuck else ''}; "
              f"{f'make {trials} writable and ' if stuck else ''}"
              "resume the campaign to run them again", file=sys.stderr)
        return 1
    return 0


def _report_both(args) -> int:
    """``report DIR`` of ``campaign --physics both``: each engine's report, then engines.md."""
    import argparse

    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.crossengine import CrossEngineError, holds_table, write
    from tensegrity_eval.analysis.study import BOTH

    codes = [run(argparse.Namespace(dir=str(Path(args.dir) / e))) for e in BOTH]
    try:
        md, _csv, rows = write(Path(args.dir) / BOTH[0], Path(args.dir) / BOTH[1], args.dir,
                               f"Rebuilt by `tensegrity-eval report {args.dir}` at commit "
                               f"{code_version()}.")
    except CrossEngineError as e:
        print(f"tensegrity-eval report: {e}", file=sys.stderr)
        return 2
    print(holds_table(rows, *BOTH))
    print(f"report: {md}")
    return max(codes)
