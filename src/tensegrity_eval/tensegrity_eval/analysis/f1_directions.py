"""F1 per rolling direction and necessity rule (issue 39): the studies that
``python -m tests.f1_directions`` ran -- one ``tensegrity-eval study --campaign-only`` per
direction set of a rule's search library (docs/study/f1_directions.md) -- read back into
that page's table and into one verdict per direction (findings.md's "F1 per rolling
direction").

A study folder holds ``f1_run.json`` (what ran: the library, engines, actuation designs,
scales), ``findings.csv`` (F1 per engine, design and stratum), ``findings.md`` (the
primary campaign's failure modes) and each campaign's ``results.csv``.

An *arm* of a direction is one (necessity rule, actuation design, scale); its verdict is
the joint one of the engines (reproduced only where both reproduce it,
:mod:`tensegrity_eval.analysis.crossengine`). A direction's verdict is the one every arm
measured agrees on -- "reproduced" or "opposite" only then; arms that disagree give
"depends on the arm", with the count of each. The mechanism beside it: the actuators'
quasi-static push across the direction's edge (the search's COM response) and how the
3-actuator gait fails (stayed on the start face: it lacks push; rolled onto another face:
it over-rolls).
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from tensegrity_sim.registry import COMPARED_ENGINES

from tensegrity_eval.analysis.study_config import campaign_folder
from tensegrity_eval.trial.gait import ACTUATOR_COUNTS


class F1DirectionsError(ValueError):
    """A study folder that cannot be read as an F1-per-direction run; names the file."""


@dataclass(frozen=True)
class F1Row:
    """One F1 test of one direction's study: an engine (or ``both``: the joint verdict),
    an actuation design, a scale (None: pooled over several)."""

    rule: str
    start: str
    target: str
    #: the centre of mass's shift across the edge per mm of each actuator, A1..A6 [mm/mm]
    push: tuple[float, ...] | None
    engine: str
    actuation: str
    scale: float | None
    pooled_scales: bool
    #: per actuator count (3, 4, 5): (successes, trials) of its gait, None if not run
    successes: tuple[tuple[int, int] | None, ...]
    effect: float
    ci_low: float
    ci_high: float
    p_value: str
    verdict: str
    #: the primary campaign's 3-actuator gait at this scale: (stayed, other face, trials)
    #: -- only on the rows of the campaign findings.md tabulates (None elsewhere)
    fails_n3: tuple[int, int, int] | None = None

    @property
    def direction(self) -> str:
        return f"{self.start} -> {self.target}"

    @property
    def arm(self) -> tuple[str, str, float | None]:
        return (self.rule, self.actuation, self.scale)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise F1DirectionsError(f"cannot read {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise F1DirectionsError(f"{path} is not JSON: {e}") from None


def _library(study: Path, run_info: dict) -> dict:
    """The direction set's library, its path as ``f1_run.json`` names it (absolute, or
    relative to the working directory or to the repository the study folder sits in)."""
    named = Path(run_info["library"])
    for cand in [named] + [p / named for p in study.resolve().parents]:
        if cand.is_file():
            return _read_json(cand)
    raise F1DirectionsError(f"{study / 'f1_run.json'}: its library {named} is not there")


def _engines(run_info: dict) -> tuple[str, ...]:
    """The engines a study ran on, the first its primary (``both``: the compared pair,
    as ``study --physics both`` runs them)."""
    physics = run_info["physics"]
    return tuple(COMPARED_ENGINES) if physics == "both" else (physics,)


def _campaign(study: Path, engine: str, actuation: str, run_info: dict
              ) -> dict[int, tuple[int, int]] | None:
    """The campaign of ``engine`` and ``actuation`` (a findings label such as
    ``per_actuator rho 0``) in a study folder: gait id -> (successes, trials); None for
    the joint rows."""
    engines = _engines(run_info)
    designs = run_info["actuation"].split(",")
    if engine not in engines:
        return None
    design = next((d for d in designs if actuation.startswith(d)), designs[0])
    path = study / campaign_folder(engines, designs, engine, design) / "results.csv"
    try:
        with path.open() as fh:
            return {int(r["gait_id"]): (int(r["successes"]), int(r["trials"]))
                    for r in csv.DictReader(fh)}
    except OSError as e:
        raise F1DirectionsError(f"cannot read {path}: {e.strerror}") from None


def failure_modes(findings_md: Path) -> dict[int, tuple[int, int, int]]:
    """gait id -> (stayed on start, other face, trials that could start), from the
    "How the trials ended" table of a study's findings.md (its primary campaign)."""
    try:
        lines = findings_md.read_text().splitlines()
    except OSError:
        return {}
    out: dict[int, tuple[int, int, int]] = {}
    try:
        at = lines.index("## How the trials ended (failure modes)")
    except ValueError:
        return {}
    for line in lines[at + 1:]:
        if line.startswith("#"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 9 and cells[0].isdigit():
            success, stayed, other, timeout = (int(c) for c in cells[4:8])
            out[int(cells[0])] = (stayed, other, success + stayed + other + timeout)
    return out


def read_study(study: Path) -> list[F1Row]:
    """The F1 rows of one direction's study folder: per engine and jointly, pooled, and
    per scale where the run had several."""
    run_info = _read_json(study / "f1_run.json")
    lib = _library(study, run_info)
    prov = lib.get("provenance", {})
    rule = prov.get("rule", {}).get("name", "design")
    start, target = prov["direction"]
    push = prov.get("push_per_actuator", {}).get(start, {}).get(target)
    scales = [float(x) for x in run_info.get("scales", [1.0])]
    strata: dict[str, tuple[float | None, bool]] = {
        "pooled": (scales[0] if len(scales) == 1 else None, len(scales) > 1)}
    if len(scales) > 1:
        kind = f"{start[:2]}-{target[:2]}"  # the gait type: findings.csv's strata
        strata.update({f"{kind} scale {x:g}": (x, False) for x in scales})
    modes = failure_modes(study / "findings.md")
    primary = (_engines(run_info)[0], run_info["actuation"].split(",")[0])
    path = study / "findings.csv"
    try:
        with path.open() as fh:
            found = [r for r in csv.DictReader(fh)
                     if r["finding"] == "F1" and r["stratum"] in strata]
    except OSError as e:
        raise F1DirectionsError(f"cannot read {path}: {e.strerror}") from None
    rows = []
    for r in found:
        scale, pooled = strata[r["stratum"]]
        by_n = {sum(d != 0 for d in g["delta_m"]): g["gait_id"] for g in lib["gaits"]
                if scale is not None and round(g.get("scale", 1.0), 6) == scale}
        camp = _campaign(study, r["engine"], r["actuation"], run_info)
        cells = tuple(camp.get(by_n[n]) if camp and n in by_n else None
                      for n in ACTUATOR_COUNTS)
        tabulated = (r["engine"], r["actuation"].split(" ")[0]) == primary
        n3 = by_n.get(ACTUATOR_COUNTS[0])
        rows.append(F1Row(rule, start, target, tuple(push) if push else None, r["engine"],
                          r["actuation"], scale, pooled, cells, float(r["effect"]),
                          float(r["ci_low"]), float(r["ci_high"]), r["p_value"], r["verdict"],
                          modes.get(n3) if tabulated and n3 is not None else None))
    return rows


def read_runs(roots: Iterable[str | Path]) -> list[F1Row]:
    """Every study under each root (``<root>/<search>/<direction>/f1_run.json``), in path
    order; a root with none is an error (a mistyped folder must not read as no arms)."""
    rows: list[F1Row] = []
    for root in map(Path, roots):
        studies = sorted(p.parent for p in root.glob("*/*/f1_run.json"))
        if not studies:
            raise F1DirectionsError(f"{root}: no F1 direction study "
                                    "(<search>/<direction>/f1_run.json) under it")
        for study in studies:
            rows.extend(read_study(study))
    return rows


def _push_text(push: Sequence[float] | None) -> str:
    return " ".join(f"{x:+.2f}" for x in push) if push else "-"


def table_markdown(rows: Sequence[F1Row]) -> str:
    """docs/study/f1_directions.md's table: per rule and direction, the push, each
    campaign's successes per actuator count and F1 per engine and jointly."""
    lines = ["| rule | direction | push A1..A6 (mm/mm) | campaign | n=3 | n=4 | n=5 | "
             "F1 effect per actuator [95 % CI] | p | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        label = (", scales pooled" if r.pooled_scales else
                 "" if r.scale is None or not _several_scales(rows, r) else f", scale {r.scale:g}")
        cells = " | ".join(f"{s[0]}/{s[1]}" if s else "-" for s in r.successes)
        eff = (f"{r.effect:+.3f} [{r.ci_low:+.3f}, {r.ci_high:+.3f}]"
               if r.effect == r.effect else "-")
        lines.append(f"| {r.rule} | {r.direction} | {_push_text(r.push)} | {r.engine}, "
                     f"{r.actuation}{label} | {cells} | {eff} | {r.p_value} | {r.verdict} |")
    return "\n".join(lines) + "\n"


def _several_scales(rows: Sequence[F1Row], row: F1Row) -> bool:
    """Whether ``row`` comes from a study of several scales (it has a pooled sibling)."""
    return any(r.pooled_scales and r.rule == row.rule and r.direction == row.direction
               and r.actuation == row.actuation and r.engine == row.engine for r in rows)


@dataclass(frozen=True)
class ArmVerdict:
    """One arm of a direction: its joint verdict and each engine's, and how the primary
    campaign's 3-actuator gait failed."""

    rule: str
    actuation: str
    scale: float
    joint: str
    engines: tuple[tuple[str, str, float, str], ...]  # (engine, verdict, effect, p)
    fails_n3: tuple[int, int, int] | None


@dataclass(frozen=True)
class DirectionVerdict:
    start: str
    target: str
    push: tuple[float, ...] | None
    arms: tuple[ArmVerdict, ...]
    #: rules some study was run under that have no study of this direction
    rules_missing: tuple[str, ...]
    #: arms measured twice whose verdicts differ (named, not hidden)
    conflicts: tuple[str, ...]
    #: F1 pooled over several scales (the study's own pooling), per (rule, actuation):
    #: (rule, actuation, joint verdict) -- beside the arms, not counted among them
    pooled: tuple[tuple[str, str, str], ...] = ()

    @property
    def direction(self) -> str:
        return f"{self.start} -> {self.target}"

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for a in self.arms:
            key = "engine-dependent" if a.joint.startswith("engine-dependent") else a.joint
            out[key] = out.get(key, 0) + 1
        return out

    @property
    def verdict(self) -> str:
        """The verdict every arm agrees on, else ``depends on the arm``."""
        counts = self.counts
        if len(counts) == 1:
            return next(iter(counts))
        return "depends on the arm"


def _arm_label(a: ArmVerdict) -> str:
    return f"{a.rule}, {a.actuation}, scale {a.scale:g}"


def direction_verdicts(rows: Sequence[F1Row]) -> list[DirectionVerdict]:
    """One verdict per direction over its arms (per-scale rows, not pooled ones; an arm
    measured by two studies -- scale 1 in a one-scale and a several-scale run -- counted
    once, a disagreement between them named in ``conflicts``)."""
    rules = sorted({r.rule for r in rows})
    out = []
    for d in sorted(dict.fromkeys(r.direction for r in rows), key=_direction_key):
        mine = [r for r in rows if r.direction == d and r.scale is not None]
        arms: dict[tuple, ArmVerdict] = {}
        conflicts = []
        for key in dict.fromkeys(r.arm for r in mine):
            joint = [r for r in mine if r.arm == key and r.engine == "both"]
            per = [r for r in mine if r.arm == key and r.engine != "both"]
            verdicts = {r.verdict for r in joint} or {r.verdict for r in per}
            if len(verdicts) > 1:
                conflicts.append(f"{key[0]}, {key[1]}, scale {key[2]:g}: "
                                 + " vs ".join(sorted(verdicts)))
            engines = tuple(dict.fromkeys((r.engine, r.verdict, r.effect, r.p_value)
                                          for r in per))
            fails = next((r.fails_n3 for r in per if r.fails_n3 is not None), None)
            first = joint[0].verdict if joint else per[0].verdict
            assert key[2] is not None  # per-scale rows only
            arms[key] = ArmVerdict(key[0], key[1], key[2], first, engines, fails)
        first_row = mine[0] if mine else next(r for r in rows if r.direction == d)
        have = {r.rule for r in mine}
        ordered = sorted(arms.values(), key=lambda a: (a.rule, a.actuation != "shared",
                                                       a.actuation, -a.scale))
        pooled = tuple(dict.fromkeys((r.rule, r.actuation, r.verdict) for r in rows
                                     if r.direction == d and r.pooled_scales
                                     and r.engine == "both"))
        out.append(DirectionVerdict(first_row.start, first_row.target, first_row.push,
                                    tuple(ordered),
                                    tuple(x for x in rules if x not in have),
                                    tuple(conflicts), pooled))
    return out


def _direction_key(direction: str) -> tuple:
    """TC-6 -> TO-4 before TC-6 -> TO-11: faces by their number."""
    return tuple((f.split("-")[0], int(f.split("-")[1])) for f in direction.split(" -> "))


def verdict_markdown(verdicts: Sequence[DirectionVerdict], sources: Sequence[str]) -> str:
    """findings.md's "F1 per rolling direction": a verdict per direction, then every arm
    with each engine's verdict and the 3-actuator gait's failure modes."""
    md = ["| direction | push A1..A6 (mm/mm) | arms | reproduced | not reproduced | "
          "engine-dependent | opposite | verdict | pooled over the scales (joint) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for v in verdicts:
        c = v.counts
        pooled = "; ".join(f"{rule}, {act}: {vd}" for rule, act, vd in v.pooled) or "-"
        md.append(f"| {v.direction} | {_push_text(v.push)} | {len(v.arms)} | "
                  f"{c.get('reproduced', 0)} | {c.get('not reproduced', 0)} | "
                  f"{c.get('engine-dependent', 0)} | {c.get('opposite', 0)} | "
                  f"**{v.verdict}** | {pooled} |")
    md += ["", "Per arm (rule, actuation design, scale): the joint verdict, each engine's "
           "(effect per added actuator, p), and how the 3-actuator gait failed on the "
           "primary campaign (stayed on the start face: too little push; another face: "
           "over-rolled).", "",
           "| direction | rule | actuation | scale | joint | per engine | 3-actuator gait: "
           "stayed / other face / of |", "|---|---|---|---|---|---|---|"]
    for v in verdicts:
        for a in v.arms:
            eng = "; ".join(f"{e}: {vd} ({eff:+.3f}, p {p})" for e, vd, eff, p in a.engines)
            fails = f"{a.fails_n3[0]} / {a.fails_n3[1]} / {a.fails_n3[2]}" if a.fails_n3 else "-"
            md.append(f"| {v.direction} | {a.rule} | {a.actuation} | {a.scale:g} | {a.joint} | "
                      f"{eng} | {fails} |")
    notes = []
    for v in verdicts:
        if v.rules_missing:
            notes.append(f"{v.direction}: no F1 study under rule(s) "
                         f"{', '.join(v.rules_missing)} (that search filled no 3-, 4- and "
                         "5-actuator gait set for this direction, or none was run)")
        notes += [f"{v.direction}: two runs of one arm disagree -- {c}" for c in v.conflicts]
    md += [""] + [f"- {n}" for n in notes] + ([""] if notes else [])
    md.append("A direction's verdict is the one all its arms agree on; \"opposite\" or "
              "\"reproduced\" only then. The last column pools each sample's contrasts over "
              "the scales, as the study's pooled F1 does (not an arm: the same samples "
              "again). Read from: " + ", ".join(sources) + ".")
    return "\n".join(md) + "\n"


def study_section(library: str, directions: Sequence[tuple[str, str]],
                  roots: Sequence[str | Path]) -> str:
    """findings.md's "F1 per rolling direction": the study set's F1 (the table above) set
    against F1 per direction from the studies under ``roots``; ``directions`` are the
    (start, target) faces the study set's TC->TO gaits roll."""
    rows = read_runs(roots)
    rolls = ", ".join(f"{s} -> {t}" for s, t in dict.fromkeys(directions)) or "-"
    return ("## F1 per rolling direction\n\n"
            f"F1 above is this study set's only: library `{library}`, whose TC->TO gaits roll "
            f"{rolls}, with the 4- and 5-actuator gaits its search and necessity rule chose. "
            "Per rolling direction -- each direction's 3-, 4- and 5-actuator gaits searched "
            "at an equal budget per cell under each necessity rule, on campaign samples the "
            "search never saw, on both engines (docs/study/f1_directions.md) -- F1 is:\n\n"
            + verdict_markdown(direction_verdicts(rows), [str(r) for r in roots]))
