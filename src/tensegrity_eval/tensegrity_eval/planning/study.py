"""The navigation study: the planners and the policy compared over sampled robots on the
in-process twin (parallel over samples), its table, paired comparisons (exact McNemar),
figure and page; two studies of the same robots compared (``navigate-compare``) or joined
(``navigate-study --join``). docs/navigation.md says how to read it."""
from __future__ import annotations

import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from tensegrity_msgs_py.interfaces import TrialOutcome
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from tensegrity_eval.analysis.stats import mcnemar_exact, wilson_interval
from tensegrity_eval.planning.model import PlannerError, TransitionModel
from tensegrity_eval.planning.navigation import navigate
from tensegrity_eval.planning.planner import OBJECTIVES, PlannerSettings
from tensegrity_eval.planning.policy import POLICY
from tensegrity_eval.runtime.pool import executor_settings, twin
from tensegrity_eval.trial.backend import BackendError, TwinBackend
from tensegrity_eval.trial.probe import place
_MODELS: dict[str, TransitionModel] = {}


def navigation_trial(task: tuple[str, Sequence[float], str, bool, dict, int]) -> dict[str, Any]:
    """One navigation on the in-process twin: (model path, goal, objective, replan,
    sample parameters, step limit) -> summary (reached, gaits, sim time, distance)."""
    path, goal, objective, replan, params, limit = task
    if path not in _MODELS:
        _MODELS[path] = TransitionModel.load(path)
    model = _MODELS[path]
    b = TwinBackend(twin(), with_nodes=True, fresh=True)
    try:
        place(b, DEFAULT_START_FACE, params)
    except BackendError:
        return {"outcome": "infeasible", "reached": False, "gaits": 0, "sim_s": 0.0,
                "distance_m": math.nan, "reason": "cannot stand on TC-6"}
    try:
        r = navigate(b, model, goal, objective, replan, settings=STUDY_PLANNER, step_limit=limit,
                     executor=executor_settings())
    except PlannerError as e:
        return {"outcome": "no plan", "reached": False, "gaits": 0, "sim_s": 0.0,
                "distance_m": math.hypot(*goal), "reason": str(e)}
    return {"outcome": "reached" if r.reached else "failed", "reached": r.reached,
            "gaits": r.gaits, "sim_s": round(r.duration, 2),
            "distance_m": round(r.final_distance(), 4), "reason": r.reason,
            "predicted_p": round(r.plans[0].probability if r.plans else r.predicted_reach or 0.0, 4),
            "plan_cpu_s": round(r.planning_cpu_s, 4),
            **({"windows_left": r.windows_left} if objective == POLICY else {}),
            "track": [list(x.xy) for x in r.records]}


#: The study plans with weighted A* (plans at most 3 x the optimal cost, within 20000
#: states): optimal A* needs minutes for the 1 m across-slope goal in Python.
STUDY_PLANNER = PlannerSettings(weight=3.0, max_expansions=20000,
                                time_budget=math.inf)  # results independent of the machine
#: The study's goals: 1 m downhill, uphill and across the design slope (x falls downhill).
STUDY_GOALS = {"downhill": (1.0, 0.0), "uphill": (-1.0, 0.0), "across": (0.0, 1.0)}
#: (planner, re-planning): every objective of OBJECTIVES with re-planning, then those
#: that do not price failures without (recovery pricing only matters with re-planning),
#: then the policy (closed loop by construction: a lookup after every gait)
STUDY_VARIANTS = (tuple((o, True) for o in OBJECTIVES)
                  + tuple((o, False) for o, obj in OBJECTIVES.items() if not obj.needs_failures)
                  + ((POLICY, True),))


def navigation_study(model_path: str, samples: Sequence[dict], pool, step_limit: int = 40,
                     goals: dict[str, tuple[float, float]] | None = None,
                     planners: Sequence[str] | None = None) -> list[dict]:
    """Every (goal, planner, re-planning) on every sample: one row per navigation;
    ``planners``: the objectives to include (default all of STUDY_VARIANTS')."""
    goals = goals or STUDY_GOALS
    variants = [v for v in STUDY_VARIANTS if planners is None or v[0] in planners]
    keys, tasks = [], []
    for gname, goal in goals.items():
        for objective, replan in variants:
            for j, s in enumerate(samples):
                keys.append((gname, objective, replan, j))
                tasks.append((str(model_path), goal, objective, replan, s, step_limit))
    out = pool.map(navigation_trial, tasks)
    return [{"goal": g, "objective": o, "replan": r, "sample": j, **res}
            for (g, o, r, j), res in zip(keys, out, strict=True)]


def study_table(rows: Sequence[dict]) -> list[dict]:
    """Per (goal, planner, re-planning): success rate with its Wilson CI, gaits and sim
    time of the successful runs, the predicted success probability of the first plan, the
    planning CPU per navigation (mean and most; NaN for runs of a study that did not
    record it)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["outcome"] == TrialOutcome.INFEASIBLE:
            continue
        groups.setdefault((r["goal"], r["objective"], r["replan"]), []).append(r)
    table = []
    for (g, o, rp), rs in groups.items():
        ok = [r for r in rs if r["reached"]]
        lo, hi = wilson_interval(len(ok), len(rs))
        table.append({"goal": g, "planner": o, "replan": rp, "runs": len(rs),
                      "reached": len(ok), "rate": len(ok) / len(rs), "ci_low": lo, "ci_high": hi,
                      "gaits_mean": float(np.mean([r["gaits"] for r in ok])) if ok else math.nan,
                      "sim_s_mean": float(np.mean([r["sim_s"] for r in ok])) if ok else math.nan,
                      "predicted_p": float(np.mean([r.get("predicted_p", 0.0) for r in rs])),
                      **_cpu(rs),
                      "ended": dict(Counter(_why(r) for r in rs if not r["reached"]))})
    return table


def _cpu(rs: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Planning CPU seconds per navigation of ``rs``: mean and most."""
    cpu = [r["plan_cpu_s"] for r in rs if "plan_cpu_s" in r]
    if len(cpu) < len(rs):
        return {"plan_cpu_mean": math.nan, "plan_cpu_max": math.nan}
    return {"plan_cpu_mean": float(np.mean(cpu)), "plan_cpu_max": float(np.max(cpu))}


def _why(row: Mapping[str, Any]) -> str:
    """What ended a navigation that did not reach its goal, in a few words."""
    reason = row.get("reason", "")
    for key, short in (("no plan", "no plan"), ("step limit", "step limit"),
                       ("finished short", "plan finished short"), ("off plan", "off plan"),
                       ("link lost", "link lost"), ("no prediction", "unknown face"),
                       ("policy gives up", "policy gives up"), ("no policy", "no policy")):
        if key in reason:
            return short
    return "other"


def study_markdown(table: Sequence[dict]) -> str:
    """The study table, and what ended the runs that did not arrive."""
    md = ["| goal (1 m) | planner | re-planning | reached | rate [95 % CI] | gaits (reached) | "
          "sim time [s] | predicted p (first plan as planned; policy: arrival within the "
          "step limit) | planning CPU per navigation [s] mean / most |",
          "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        md.append(f"| {t['goal']} | {t['planner']} | {'yes' if t['replan'] else 'no'} | "
                  f"{t['reached']}/{t['runs']} | {t['rate']:.2f} [{t['ci_low']:.2f}, "
                  f"{t['ci_high']:.2f}] | {t['gaits_mean']:.1f} | {t['sim_s_mean']:.0f} | "
                  f"{t['predicted_p']:.3f} | {_seconds(t.get('plan_cpu_mean'))} / "
                  f"{_seconds(t.get('plan_cpu_max'))} |")
    md += ["", "What ended the runs that did not reach the goal:", "",
           "| goal (1 m) | planner | re-planning | ended by |", "|---|---|---|---|"]
    for t in table:
        ended = ", ".join(f"{k} {v}" for k, v in sorted(t["ended"].items())) or "-"
        md.append(f"| {t['goal']} | {t['planner']} | {'yes' if t['replan'] else 'no'} | "
                  f"{ended} |")
    return "\n".join(md) + "\n"


def _seconds(v: float | None) -> str:
    return "-" if v is None or math.isnan(v) else f"{v:.2f}"


def paired_comparisons(rows: Sequence[dict]) -> list[dict]:
    """The study's comparisons paired on the same sampled robots, per goal: re-planning
    against open loop for each planner run both ways, then each two planners with
    re-planning. Per comparison: the samples both runs counted (neither infeasible), how
    many only the first / only the second reached, and the exact McNemar p."""
    got = _reached(rows)
    goals = list(dict.fromkeys(r["goal"] for r in rows))
    planners = list(dict.fromkeys(r["objective"] for r in rows))
    pairs = [(f"{o}: re-planning vs open loop", (o, True), (o, False)) for o in planners]
    pairs += [(f"re-planning: {a} vs {b}", (a, True), (b, True))
              for a, b in combinations(planners, 2)]
    out = []
    for goal in goals:
        for what, a, b in pairs:
            ra, rb = got.get((goal, *a)), got.get((goal, *b))
            if ra is None or rb is None:
                continue  # a variant the study did not run
            out.append({"goal": goal, "comparison": what, **_discordant(ra, rb)})
    return out


def _reached(rows: Sequence[dict]) -> dict[tuple, dict[int, bool]]:
    """(goal, planner, re-planning) -> sample -> reached, the infeasible samples left out."""
    got: dict[tuple, dict[int, bool]] = {}
    for r in rows:
        if r["outcome"] != TrialOutcome.INFEASIBLE:
            got.setdefault((r["goal"], r["objective"], r["replan"]), {})[r["sample"]] = \
                bool(r["reached"])
    return got


def _discordant(a: Mapping[int, bool], b: Mapping[int, bool]) -> dict[str, Any]:
    """Two runs' arrivals (sample -> reached) paired on the samples both counted: how many,
    how many only ``a`` / only ``b`` reached, and the exact McNemar p."""
    common = set(a) & set(b)
    only_a = sum(a[j] and not b[j] for j in common)
    only_b = sum(b[j] and not a[j] for j in common)
    return {"samples": len(common), "only_first": only_a, "only_second": only_b,
            "p_mcnemar": mcnemar_exact(only_a, only_b)}


class StudyMismatchError(ValueError):
    """Two navigation studies that are not of the same sampled robots."""


def between_studies(first: Sequence[dict], second: Sequence[dict]) -> list[dict]:
    """Two navigation studies of the same sampled robots (the same ``--seed`` and
    ``--samples``; e.g. two transition models) paired per (goal, planner, re-planning)
    both ran: the samples both counted, how many each reached, how many only the first /
    only the second reached, and the exact McNemar p. Raises :class:`StudyMismatchError` when
    they cannot be of the same robots (:func:`_same_robots`)."""
    sa, sb = _same_robots(first, second)
    both = [k for k in sa if k in sb]
    if not both:
        raise StudyMismatchError("the two studies have no (goal, planner, re-planning) in common")
    for k in both:
        if sa[k] != sb[k]:
            raise StudyMismatchError(
                f"{k[0]}, {k[1]}, {'re-planning' if k[2] else 'open loop'}: the studies ran "
                f"{len(sa[k])} and {len(sb[k])} samples; run both with the same --samples")
    ra, rb = _reached(first), _reached(second)
    out = []
    for k in both:
        a, b = ra.get(k, {}), rb.get(k, {})
        out.append({"goal": k[0], "planner": k[1], "replan": k[2],
                    "first": sum(a.values()), "second": sum(b.values()), **_discordant(a, b)})
    return out


def _variant_samples(rows: Sequence[dict]) -> dict[tuple, set[int]]:
    out: dict[tuple, set[int]] = {}
    for r in rows:
        out.setdefault((r["goal"], r["objective"], r["replan"]), set()).add(r["sample"])
    return out


def _same_robots(first: Sequence[dict], second: Sequence[dict]
                 ) -> tuple[dict[tuple, set[int]], dict[tuple, set[int]]]:
    """Each study's samples per (goal, planner, re-planning); raises
    :class:`StudyMismatchError` when the two cannot be of the same sampled robots: standing
    on TC-6 is the robot's, decided before any model or planner is read, so the infeasible
    samples must be the same."""
    def infeasible(rows):
        return {r["sample"] for r in rows if r["outcome"] == TrialOutcome.INFEASIBLE}

    bad_a, bad_b = infeasible(first), infeasible(second)
    if bad_a != bad_b:
        raise StudyMismatchError(
            f"not the same sampled robots: cannot stand on TC-6 in the first only "
            f"{sorted(bad_a - bad_b)}, in the second only {sorted(bad_b - bad_a)}; run both "
            "studies with the same --seed and --samples")
    return _variant_samples(first), _variant_samples(second)


def _outcome(row: Mapping[str, Any]) -> dict[str, Any]:
    """A navigation's row without what differs from run to run of the same navigation:
    its planning CPU and the search time a "no plan" reason quotes (the machine, its load,
    a policy solved before in the same process)."""
    out = {k: v for k, v in row.items() if k != "plan_cpu_s"}
    if isinstance(out.get("reason"), str):
        out["reason"] = re.sub(r"searched in [0-9.]+ s", "searched in _ s", out["reason"])
    return out


def join_studies(parts: Sequence[Sequence[dict]]) -> list[dict]:
    """The runs of studies of the same sampled robots (the same ``--seed``, ``--samples``
    and ``--step-limit``) that ran other planners, as one study: every (goal, planner,
    re-planning) once, in the order the parts give them. A variant two parts both ran must
    have navigated the same: every run's outcome, gaits and track equal (:func:`_outcome`:
    planning CPU and search times aside; the first part's row kept, with the planning CPU
    of a later part where the first did not record it) -- the check that the code between
    the parts did not change what a navigation does. Raises :class:`StudyMismatchError`
    otherwise, or when the parts' robots or samples differ."""
    if not parts:
        raise StudyMismatchError("no study to join")
    joined = [dict(r) for r in parts[0]]
    for k, part in enumerate(parts[1:], 2):
        have, new = _same_robots(joined, part)
        for key, got in new.items():
            same_goal = next((v for g, v in have.items() if g[0] == key[0]), got)
            if got != same_goal:
                raise StudyMismatchError(
                    f"part {k}: {key[0]}, {key[1]}: {len(got)} samples where the others ran "
                    f"{len(same_goal)}; run every part with the same --samples")
        mine = {(r["goal"], r["objective"], r["replan"], r["sample"]): r for r in joined}
        for r in part:
            key = (r["goal"], r["objective"], r["replan"], r["sample"])
            if key[:3] not in have:
                joined.append(dict(r))
                continue
            a, b = _outcome(mine.get(key, {})), _outcome(r)
            if a == b and "plan_cpu_s" in r and "plan_cpu_s" not in mine[key]:
                mine[key].update(plan_cpu_s=r["plan_cpu_s"])  # the part that measured it
            if a != b:
                raise StudyMismatchError(
                    f"part {k}: {key[0]}, {key[1]}, "
                    f"{'re-planning' if key[2] else 'open loop'}, sample {key[3]} navigated "
                    f"otherwise than in an earlier part ({b.get('outcome')} in "
                    f"{b.get('gaits')} gaits, there {a.get('outcome')} in {a.get('gaits')}): "
                    "the code or its settings changed what a navigation does; rerun both")
    return joined


def between_markdown(rows: Sequence[Mapping[str, Any]], names: tuple[str, str]) -> str:
    """:func:`between_studies` as a table, with the arrivals summed over its rows (no
    p-value for the sum: its rows share the sampled robots)."""
    a, b = names
    md = [f"| goal (1 m) | planner | re-planning | samples | reached: {a} / {b} | "
          f"{a} only / {b} only | exact McNemar p |", "|---|---|---|---|---|---|---|"]
    md += [f"| {r['goal']} | {r['planner']} | {'yes' if r['replan'] else 'no'} | "
           f"{r['samples']} | {r['first']} / {r['second']} | {r['only_first']} / "
           f"{r['only_second']} | {r['p_mcnemar']:.2g} |" for r in rows]
    fewer = sum(r["first"] < r["second"] for r in rows)
    more = sum(r["first"] > r["second"] for r in rows)

    def n(k: int, what: str) -> str:
        return f"{k} {what}{'' if k == 1 else 's'}"

    md += ["", f"Over the {n(len(rows), 'row')}: the goal reached by "
               f"{n(sum(r['first'] for r in rows), 'run')} with {a} and "
               f"{sum(r['second'] for r in rows)} with {b}; {a} "
               f"reaches more in {n(more, 'row')}, fewer in {n(fewer, 'row')}, as many in "
               f"{n(len(rows) - more - fewer, 'row')}."]
    return "\n".join(md) + "\n"


def paired_markdown(pairs: Sequence[Mapping[str, Any]]) -> str:
    md = ["| goal (1 m) | comparison | samples | reached by the first only / the second only "
          "| exact McNemar p |", "|---|---|---|---|---|"]
    md += [f"| {c['goal']} | {c['comparison']} | {c['samples']} | {c['only_first']} / "
           f"{c['only_second']} | {c['p_mcnemar']:.2g} |" for c in pairs]
    return "\n".join(md) + "\n"


def plot_study(rows: Sequence[dict], table: Sequence[dict], path) -> None:
    """Success rates per goal and planner (bars with CIs) and the ground tracks of the
    re-planning variant that reached the goals most often (the first of a tie)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    goals = list(dict.fromkeys(t["goal"] for t in table))
    variants = list(dict.fromkeys((t["planner"], t["replan"]) for t in table))
    w = 0.8 / max(1, len(variants))
    for k, (o, rp) in enumerate(variants):
        ts = [next((t for t in table if t["goal"] == g and t["planner"] == o and t["replan"] == rp),
                   None) for g in goals]
        x = np.arange(len(goals)) + (k - (len(variants) - 1) / 2) * w
        y = [t["rate"] if t else 0 for t in ts]
        err = [[t["rate"] - t["ci_low"] if t else 0 for t in ts],
               [t["ci_high"] - t["rate"] if t else 0 for t in ts]]
        ax[0].bar(x, y, w, yerr=err, capsize=3,
                  label=f"{o}, {'re-planning' if rp else 'open loop'}")
    ax[0].set_xticks(range(len(goals)), goals)
    ax[0].set_ylabel("goal reached (95 % Wilson CI)")
    ax[0].set_ylim(0, 1.05)
    ax[0].legend(fontsize=7)
    closed = [t for t in table if t["replan"]] or list(table)
    best = max(dict.fromkeys(t["planner"] for t in closed),
               key=lambda o: sum(t["reached"] for t in closed if t["planner"] == o), default="")
    for r in rows:
        if r["objective"] == best and r["replan"] and r.get("track"):
            xy = np.array([[0.0, 0.0]] + r["track"])
            ax[1].plot(xy[:, 0], xy[:, 1], "-", lw=0.7, alpha=0.5,
                       color="g" if r["reached"] else "r")
    for g, (gx, gy) in STUDY_GOALS.items():
        ax[1].plot(gx, gy, "k*", ms=10)
        ax[1].annotate(g, (gx, gy), fontsize=8)
    ax[1].set_aspect("equal")
    ax[1].set_xlabel("x [m] (downhill)")
    ax[1].set_ylabel("y [m]")
    ax[1].set_title(f"{best} with re-planning: most arrivals (green: reached)", fontsize=9)
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def study_runs(where: str | Path) -> list[dict]:
    """A navigation study's runs: ``where`` is a ``navigate-study --out`` folder or its
    navigation_runs.json. Raises ValueError with what is wrong."""
    path = Path(where)
    if path.is_dir():
        path = path / "navigation_runs.json"
    try:
        rows = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path} does not exist (give a navigate-study --out folder or its "
                         "navigation_runs.json)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a navigation study's runs: {e}") from None
    keys = {"goal", "objective", "replan", "sample", "outcome", "reached"}
    if not isinstance(rows, list) or not all(isinstance(r, dict) and keys <= r.keys()
                                             for r in rows):
        raise ValueError(f"{path}: not a navigation study's runs (each run needs "
                         f"{', '.join(sorted(keys))})")
    return rows


@dataclass(frozen=True)
class Provenance:
    """How a study's runs were produced, from its page: the "Produced by" paragraph (the
    command and commit) and what in it must match for two studies to be compared."""

    paragraph: str
    step_limit: int
    physics: str
    model: str

    def setting(self) -> tuple[int, str, str]:
        return self.step_limit, self.physics, self.model


def study_provenance(where: str | Path) -> Provenance:
    """A study folder's :class:`Provenance`, from its navigation.md. Raises ValueError when
    the folder has no such page (a bare navigation_runs.json says none of it)."""
    path = Path(where)
    page = (path if path.is_dir() else path.parent) / "navigation.md"
    try:
        text = page.read_text()
    except OSError as e:
        raise ValueError(f"{page}: cannot read the study page that says how its runs were "
                         f"produced ({e.strerror or e})") from None
    para = next((p.strip() for p in text.split("\n\n") if p.startswith("Produced by")), "")
    limit = re.search(r"at most (\d+) gaits", para)
    physics = re.search(r"on the in-process (\S+) twin", para)
    model = re.search(r"; model (\S+?)\)", para)
    if not (limit and physics and model):
        raise ValueError(f"{page}: no \"Produced by ... on the in-process ENGINE twin ...; model "
                         "M) ... at most N gaits\" paragraph: not a navigate-study page")
    return Provenance(para, int(limit.group(1)), physics.group(1), model.group(1))


def write_study(rows: Sequence[dict], out, header: str) -> tuple[Any, list[dict]]:
    """The navigation study's files in directory ``out``: the runs
    (navigation_runs.json), the figure (navigation.png) and navigation.md (``header``:
    its first paragraph, how it was produced). Returns (navigation.md's path, the table)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = study_table(rows)
    (out / "navigation_runs.json").write_text(json.dumps(list(rows), indent=0) + "\n")
    plot_study(rows, table, out / "navigation.png")
    planners = list(dict.fromkeys(r["objective"] for r in rows))
    md = (f"# Long-distance rolling: {', '.join(planners)}\n\n"
          + header + "\n\n" + study_markdown(table)
          + "\nPaired on the same sampled robots:\n\n" + paired_markdown(paired_comparisons(rows))
          + "\n![navigation](navigation.png)\n")
    (out / "navigation.md").write_text(md)
    return out / "navigation.md", table
