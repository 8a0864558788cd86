"""``tensegrity-eval report DIR``: every table and figure rebuilt from a campaign's MCAP
logs (:func:`tensegrity_eval.campaigns.analyses.write_report`; bad logs moved to trials/corrupt/)."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def add_parser(sub) -> None:
    rp = sub.add_parser("report", help="rebuild every table and figure from the MCAP logs")
    rp.add_argument("dir")
    rp.add_argument("--findings", action="store_true",
                    help="also test the paper's findings F1-F3 on the campaign's trials (the "
                         "study's paired tests; findings.csv and findings.md in DIR, naming "
                         "the design the trials record)")
    rp.set_defaults(func=run, findings=False)


class ReportError(RuntimeError):
    """The report is not made and nothing is written; the text says why (exit 2)."""

    def __init__(self, text: str, command: str = "report"):
        super().__init__(text)
        self.command = command  #: how the message is prefixed (``report --findings``)


@dataclass
class _Logs:
    """A campaign folder's trial logs, read and checked; nothing written yet."""

    dir: Path
    outcomes: list  #: of the valid logs
    damaged: list[tuple[Path, str]]  #: (bad log, why), still in place
    design: Any = None  #: the findings' :class:`~.findings.CampaignDesign` (``--findings``)
    #: the folder's validation index (:class:`~tensegrity_eval.logs.index.ValidatedLogs`),
    #: written once the report is
    index: Any = None


def run(args) -> int:
    from tensegrity_eval.analysis.study_config import BOTH

    trials = Path(args.dir) / "trials"
    if not trials.is_dir() and all((Path(args.dir) / e / "trials").is_dir() for e in BOTH):
        return _report_both(args)
    try:
        logs = _read(Path(args.dir), args.findings)
    except ReportError as e:
        print(f"tensegrity-eval {e.command}: {e}", file=sys.stderr)
        return 2
    return _write(logs)


def _read(directory: Path, findings: bool) -> _Logs:
    """Every trial log in ``directory/trials`` validated
    (:func:`~tensegrity_eval.logs.mcaplog.validate_trial_file`), and with ``findings``
    the design checked, before anything is moved or written: a refused run (ReportError)
    leaves the folder as it was."""
    from tensegrity_eval.analysis import findings as finding_tests
    from tensegrity_eval.campaigns.plans import LoggedTrial
    from tensegrity_eval.logs.errors import LogError
    from tensegrity_eval.logs.index import ValidatedLogs
    from tensegrity_eval.logs.mcaplog import trial_files

    trials = directory / "trials"
    if not trials.is_dir():
        raise ReportError(f"{trials} does not exist")
    # the index is read, not written: a refused run leaves the folder as it was
    logs = _Logs(directory, [], [], index=ValidatedLogs(trials, save=False))
    try:
        with logs.index:
            for p in trial_files(trials):
                try:
                    record, extra = logs.index.validate(p)
                except LogError as e:
                    logs.damaged.append((p, str(e)))
                    continue
                logs.outcomes.append(LoggedTrial(record, extra, p))
    except OSError as e:
        raise ReportError(f"cannot read {trials}: {e.strerror or e}") from None
    if findings:
        try:
            logs.design = finding_tests.campaign_design(logs.outcomes)
        except finding_tests.FindingsError as e:
            raise ReportError(str(e), "report --findings") from None
    return logs


def _write(logs: _Logs) -> int:
    """The report (and with a design, the findings) of what :func:`_read` found, the bad
    logs moved to ``trials/corrupt/``; the exit status."""
    from tensegrity_eval.campaigns.analyses import write_report

    bad, stuck = _set_aside(logs.damaged)
    outcomes, directory, trials = logs.outcomes, logs.dir, logs.dir / "trials"
    campaigns = sorted({o.record.campaign for o in outcomes})
    try:
        files = write_report(outcomes, directory, title=", ".join(campaigns))
    except OSError as e:
        print(f"tensegrity-eval report: cannot write to {directory}: {e.strerror}",
              file=sys.stderr)
        return 2
    for path, why in bad:
        print(f"tensegrity-eval report: left out a bad trial log, moved to {path}: {why}",
              file=sys.stderr)
    for _path, why in stuck:
        print(f"tensegrity-eval report: left out a bad trial log: {why}", file=sys.stderr)
    if logs.index is not None:  # the logs the report read: not validated again next time
        logs.index.write()
    print(f"{len(outcomes)} trials; report: {files['report']}")
    tested = _findings(outcomes, logs.design, directory) if logs.design is not None else 0
    if bad or stuck:
        print(f"{len(bad) + len(stuck)} bad trial log(s) left out"
              f"{f' ({len(stuck)} could not be moved to corrupt/)' if stuck else ''}; "
              f"{f'make {trials} writable and ' if stuck else ''}"
              "resume the campaign to run them again", file=sys.stderr)
        return max(1, tested)
    return tested


def _set_aside(damaged: list[tuple[Path, str]]
               ) -> tuple[list[tuple[Path, str]], list[tuple[Path, str]]]:
    """The bad logs moved to ``trials/corrupt/``, as :func:`.campaign.load_outcomes` does
    for ``report``: ([(new path, why)], [(log left in place, why)] where it cannot be moved,
    a read-only ``trials/``)."""
    from tensegrity_eval.logs.mcaplog import quarantine

    bad, stuck = [], []
    for p, why in damaged:
        try:
            bad.append((quarantine(p), why))
        except OSError as q:
            stuck.append((p, f"{why}; it cannot be moved to {p.parent / 'corrupt'}: "
                             f"{q.strerror or q}"))
    return bad, stuck


def _findings(outcomes, design, out: Path) -> int:
    """F1-F3 of the campaign's trials (of ``design``, checked before the report was
    written) -> findings.csv, findings.md; the pooled rows printed."""
    from tensegrity_eval import code_version
    from tensegrity_eval.analysis import findings as finding_tests

    trials = finding_tests.trials_from_outcomes(outcomes)
    rows = finding_tests.findings(trials)
    header = (f"Tested by `tensegrity-eval report {out} --findings` at commit {code_version()} "
              f"on {len(trials)} robustness trials ({len({t.sample for t in trials})} "
              f"samples) of the campaign(s) {', '.join(sorted({o.record.campaign for o in outcomes}))}"
              f"; design: {design.text()}.")
    try:
        (out / "findings.csv").write_text(finding_tests.findings_csv(rows, design.engine, design.library,
                                                         design.actuation))
        (out / "findings.md").write_text(finding_tests.campaign_findings_markdown(
            rows, finding_tests.failure_modes(trials), finding_tests.f1_discordance(trials), header))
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
    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.crossengine import CrossEngineError, holds_table, write
    from tensegrity_eval.analysis.study_config import BOTH

    try:  # both engines' logs checked before either's report is written
        logs = [_read(Path(args.dir) / e, args.findings) for e in BOTH]
    except ReportError as e:
        print(f"tensegrity-eval {e.command}: {e}", file=sys.stderr)
        return 2
    codes = [_write(one) for one in logs]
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
