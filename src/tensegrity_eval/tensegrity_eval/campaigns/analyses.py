"""The campaign kinds (:data:`ANALYSES`: robustness, sensitivity), the one place a kind
is added -- its plan, the table a finished run prints, its part of the report and what
it supports (the CLI's choices, the eval node's parameter, config checks and the report
read it) -- and the report of a campaign's trials (:func:`write_report`), which gives
each kind its part after the sections every campaign has.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from tensegrity_msgs_py.interfaces import RobotKind, TrialOutcome
from tensegrity_eval.analysis.report import (diverged_section, infeasible_section, outcome_table,
                                             robustness_section, robustness_summary, sensitivity_section,
                                             sensitivity_summary)
from tensegrity_eval.campaigns.config import CampaignConfig
from tensegrity_eval.campaigns.plans import LoggedTrial, TrialSpec, plan_robustness, plan_sensitivity


def plan(config: CampaignConfig) -> list[TrialSpec]:
    """Every trial of the campaign, in a deterministic order (its analysis's plan)."""
    out: list[TrialSpec] = []
    if config.backend == RobotKind.HW:
        # the physical robot has its own parameters: "samples" are repeated trials
        for g in config.gaits:
            for k in range(config.samples):
                out.append(TrialSpec(f"g{g.gait_id:02d}-r{k:03d}", g, {}, k))
        return out
    return ANALYSES[config.analysis].plan(config)


@dataclass(frozen=True)
class Analysis:
    """A campaign kind: ``tensegrity-eval campaign NAME``, eval_node's ``analysis``.

    Registered in :data:`ANALYSES`, the one place a kind is added: the CLI's choices,
    eval_node's parameter, the campaign launch file and the docs table read it."""

    name: str
    description: str  #: one line for the docs table and the launch argument
    plan: Callable[[CampaignConfig], list[TrialSpec]]  #: its trials on the twin, in order
    summary: Callable[[Sequence["LoggedTrial"]], str]  #: the table a finished run prints
    #: its part of report.md: (outcomes, report dir, files) -> Markdown lines (writing its
    #: CSV and figures into the dir and naming them in files); [] when it has no trials
    report: Callable[[Sequence["LoggedTrial"], Path, dict[str, Path]], list[str]]
    on_robot: bool = False  #: runs on the hardware backend (samples = repeats per gait)
    per_actuator: bool = False  #: takes ``actuation: per_actuator``
    model_form: bool = False  #: draws the config's ``model_form`` factors
    across_engines: bool = False  #: ``--physics both`` compares it trial by trial


#: The campaign kinds, in the order the report shows them.
ANALYSES: dict[str, Analysis] = {a.name: a for a in (
    Analysis("robustness", "success rate of each gait over correlated samples of the "
             "uncertain parameters (the state library)", plan_robustness,
             robustness_summary, robustness_section, on_robot=True, per_actuator=True,
             across_engines=True, model_form=True),
    Analysis("sensitivity", "centroid travel with one parameter at a time at its "
             "percentiles (tornado)", plan_sensitivity, sensitivity_summary,
             sensitivity_section),
)}


def analyses_markdown() -> str:
    """The docs table of the campaign kinds (:data:`ANALYSES`)."""
    lines = ["| analysis | what it measures | on the robot |", "|---|---|---|"]
    lines += [f"| `{a.name}` | {a.description} | {'yes' if a.on_robot else 'no'} |"
              for a in ANALYSES.values()]
    return "\n".join(lines)


def write_report(outcomes, out_dir: str | Path, title: str = "") -> dict[str, Path]:
    """Write every table and figure for the outcomes into ``out_dir``; returns the files."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    md = [f"# Campaign report{': ' + title if title else ''}", ""]
    counted = [o for o in outcomes if o.record.counted]
    infeasible = [o for o in outcomes if o.record.outcome == TrialOutcome.INFEASIBLE]
    diverged = [o for o in outcomes if o.record.outcome == TrialOutcome.DIVERGED]
    md.append(f"{len(outcomes)} trials logged, {len(counted)} counted "
              f"({len(infeasible)} infeasible, "
              + (f"{len(diverged)} diverged, " if diverged else "")
              + f"{len(outcomes) - len(counted) - len(infeasible) - len(diverged)} "
              "rejected/aborted; not counted).")
    if infeasible:
        md += ["", infeasible_section(infeasible)]
    if diverged:
        md += ["", diverged_section(diverged)]
    if outcomes:
        md += ["", "### How the trials ended", "", outcome_table(outcomes)]
    for analysis in ANALYSES.values():  # each campaign kind's part, in the registry's order
        section = analysis.report(outcomes, out, files)
        if section:
            md += ["", *section]
    (out / "report.md").write_text("\n".join(md) + "\n")
    files["report"] = out / "report.md"
    return files
