"""``tensegrity-eval report DIR``: every table and figure rebuilt from a campaign's MCAP
logs (:func:`..report.write_report`; bad logs moved to trials/corrupt/)."""
from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    rp = sub.add_parser("report", help="rebuild every table and figure from the MCAP logs")
    rp.add_argument("dir")
    rp.add_argument("--findings", action="store_true",
                    help="also test the paper's findings F1-F3 on the campaign's trials (the "
                         "study's paired tests; findings.csv and findings.md in DIR, naming "
                         "the design the trials record)")
    rp.set_defaults(func=run, findings=False)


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
    tested = _findings(outcomes, Path(args.dir)) if args.findings else 0
    if bad or stuck:
        print(f"{len(bad) + len(stuck)} bad trial log(s) left out"
              f"{f' ({len(stuck)} could not be moved to corrupt/)' if stuck else ''}; "
              f"{f'make {trials} writable and ' if stuck else ''}"
              "resume the campaign to run them again", file=sys.stderr)
        return max(1, tested)
    return tested


def _findings(outcomes, out: Path) -> int:
    """F1-F3 of the campaign's trials -> findings.csv, findings.md; the pooled rows printed."""
    from tensegrity_eval import code_version
    from tensegrity_eval.analysis import findings as F

    try:
        design = F.campaign_design(outcomes)
    except F.FindingsError as e:
        print(f"tensegrity-eval report --findings: {e}", file=sys.stderr)
        return 2
    trials = F.trials_from_outcomes(outcomes)
    rows = F.findings(trials)
    header = (f"Tested by `tensegrity-eval report {out} --findings` at commit {code_version()} "
              f"on {len(trials)} robustness trials ({len({t.sample for t in trials})} "
              f"samples) of the campaign(s) {', '.join(sorted({o.record.campaign for o in outcomes}))}"
              f"; design: {design.text()}.")
    try:
        (out / "findings.csv").write_text(F.findings_csv(rows, design.engine, design.library,
                                                         design.actuation))
        (out / "findings.md").write_text(F.campaign_findings_markdown(
            rows, F.failure_modes(trials), F.f1_discordance(trials), header))
    except OSError as e:
        print(f"tensegrity-eval report --findings: cannot write to {out}: {e.strerror}",
              file=sys.stderr)
        return 2
    print(header)
    for r in rows:
        if r["stratum"].startswith("pooled"):
            where = "" if r["stratum"] == "pooled" else f" ({r['stratum'][8:]})"
            print(f"{r['finding']}{where}: {r['verdict']}, effect {r['effect']:+.3f}, "
                  f"p {r['p_value']:.3g}, {r['samples']} samples")
    print(f"findings: {out / 'findings.md'}, {out / 'findings.csv'}")
    return 0


def _report_both(args) -> int:
    """``report DIR`` of ``campaign --physics both``: each engine's report, then engines.md."""
    import argparse

    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.crossengine import CrossEngineError, holds_table, write
    from tensegrity_eval.analysis.study import BOTH

    codes = [run(argparse.Namespace(dir=str(Path(args.dir) / e), findings=args.findings))
             for e in BOTH]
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
