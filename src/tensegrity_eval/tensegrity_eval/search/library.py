"""What a search writes: the directional library and its study set (the gaits per type and
actuator count), a study set per rolling direction, the nesting of the winners, and the
search log with its per-rung, necessity and budget summaries.
"""
from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from tensegrity_msgs_py.robot import ACTUATOR_NAMES

from tensegrity_eval.search.settings import CANONICAL, SearchError
from tensegrity_eval.trial.gait import ACTUATOR_COUNTS, SCALES, Gait, GaitError, GaitLibrary


@dataclass
class SearchResult:
    """The study set (18 gaits, ids 1..18; None when the search did not cover both
    canonical faces and every actuator count), the directional library, the search log."""

    study: GaitLibrary | None
    directional: GaitLibrary
    log: list[dict]
    #: per direction whose every actuator count has a gait, its own study set
    directions: dict[str, GaitLibrary] = field(default_factory=dict)

    def save(self, out_dir) -> list:
        """Write the libraries (gaits.json: the study set, when there is one;
        directional_gaits.json) and search_log.csv into directory ``out_dir``; returns
        their paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = []
        if self.study is not None:
            self.study.save(out / "gaits.json")
            files.append(out / "gaits.json")
        self.directional.save(out / "directional_gaits.json")
        for old in (out / "directions").glob("*.json"):  # an earlier search's
            old.unlink()
        for name, lib in sorted(self.directions.items()):
            (out / "directions").mkdir(exist_ok=True)
            lib.save(out / "directions" / f"{name}.json")
            files.append(out / "directions" / f"{name}.json")
        (out / "search_log.csv").write_text(log_csv(self.log))
        return files + [out / "directional_gaits.json", out / "search_log.csv"]


def assemble(dirs: Sequence[Gait], meta: Sequence[Mapping], prov: Mapping,
             start_faces: Sequence[str], counts: Sequence[int], log: list[dict]) -> SearchResult:
    """A search's result from its winners (``dirs``, their ``meta``) and provenance: the
    directional library, the study set when ``start_faces`` and ``counts`` cover both
    canonical faces and every actuator count, and the per-direction sets."""
    directional = GaitLibrary(list(dirs), {**prov, "gaits": list(meta)})
    full = (set(CANONICAL.values()) <= set(start_faces)
            and set(ACTUATOR_COUNTS) <= set(counts))
    study = study_set(directional, meta, prov) if full else None
    return SearchResult(study, directional, log, direction_sets(directional, meta, prov))


def study_set(directional: GaitLibrary, meta: Sequence[Mapping], prov: Mapping) -> GaitLibrary:
    """The paper's 18 gaits (ids 1..18): per type, the direction whose base gaits score
    best on average *in the search* (the independent evaluation is not used for
    picking, so it stays unbiased) among those with a gait for the most actuator counts
    (every n = 3, 4, 5 where one has), then scales 1.0, 0.8, 0.6. The ids keep their
    meaning -- type, n and scale -- so an n no direction of a type has leaves its three
    ids out (the necessity rule can leave an n, or a whole start face, without a gait)
    and the provenance says so (``missing``, with ``target_face`` None for a face
    without any)."""
    gaits: list[Gait] = []
    base: list[dict] = []
    missing: list[dict] = []
    for k, start in enumerate(CANONICAL.values()):
        rows = [m for m in meta if m["start_face"] == start]
        scores: dict[str, list[float]] = {}
        for m in rows:
            scores.setdefault(m["target_face"], []).append(
                m["search_successes"] / m["search_samples"] + 1e-3 * m["search_margin"])
        if not scores:  # the rule left this face without any gait: its ids are missing
            _type_gaits(directional, rows, k, start, None, gaits, base, missing)
            continue
        covered = {f: {m["n_actuators"] for m in rows if m["target_face"] == f} for f in scores}
        most = max(len(c & set(ACTUATOR_COUNTS)) for c in covered.values())
        full = {f: s for f, s in scores.items()
                if len(covered[f] & set(ACTUATOR_COUNTS)) == most}
        target = max(sorted(full), key=lambda f: float(np.mean(full[f])))
        _type_gaits(directional, rows, k, start, target, gaits, base, missing)
    return GaitLibrary(gaits, {**prov, "base_gaits": base, "missing": missing})


def _type_gaits(directional: GaitLibrary, rows: Sequence[Mapping], k: int, start: str,
                target: str | None, gaits: list[Gait], base: list[dict], missing: list[dict]) -> None:
    """Append the study-set gaits of type ``k`` (its ids) rolling ``start`` -> ``target``
    (each n's directional gait of ``rows`` at every scale) to ``gaits``, their
    provenance to ``base``, and each n without a gait to ``missing`` (every n when
    ``target`` is None: no direction from ``start`` has a gait)."""
    for j, n in enumerate(ACTUATOR_COUNTS):
        gid = 1 + len(SCALES) * (len(ACTUATOR_COUNTS) * k + j)
        found = next((x for x in rows if x["start_face"] == start
                      and x["target_face"] == target and x["n_actuators"] == n), None)
        if found is None:
            missing.append({"start_face": start, "target_face": target, "n_actuators": n,
                            "gait_ids": list(range(gid, gid + len(SCALES)))})
            continue
        src = directional.get(found["gait_id"])
        b = Gait(gid, start, src.expected_face, src.delta, 1.0, gid)
        base.append({**found, "gait_id": gid, "directional_id": found["gait_id"]})
        gaits.append(b)
        for i, sc in enumerate(SCALES[1:], start=1):
            gaits.append(b.scaled(sc, gid + i))


def direction_sets(directional: GaitLibrary, meta: Sequence[Mapping],
                   prov: Mapping) -> dict[str, GaitLibrary]:
    """Per rolling direction ("<start>_<target>") whose every actuator count has a gait:
    a study set of that direction alone (its type's ids, every scale; the other type's
    ids absent), so F1 can be measured per direction (``study --library``)."""
    out = {}
    for k, start in enumerate(CANONICAL.values()):
        rows = [m for m in meta if m["start_face"] == start]
        for target in sorted({m["target_face"] for m in rows}):
            counts = {m["n_actuators"] for m in rows if m["target_face"] == target}
            if not set(ACTUATOR_COUNTS) <= counts:
                continue
            gaits: list[Gait] = []
            base: list[dict] = []
            _type_gaits(directional, rows, k, start, target, gaits, base, [])
            out[f"{start}_{target}"] = GaitLibrary(gaits, {
                **prov, "base_gaits": base, "direction": [start, target]})
    return out


def nesting(lib: GaitLibrary) -> list[dict]:
    """Per direction and adjacent actuator counts n, n+1 of a library: whether the n+1
    gait's actuator set contains the n gait's (``nested``) and whether it is that gait
    plus one actuator, lengths unchanged (``extends``)."""
    index = {name: i for i, name in enumerate(ACTUATOR_NAMES)}
    by: dict[tuple[str, str], dict[int, Gait]] = {}
    for g in lib.gaits:
        if g.scale == 1.0:
            by.setdefault((g.start_face, g.expected_face), {})[g.n_actuators] = g
    rows = []
    for (start, target), gs in sorted(by.items()):
        for n in sorted(gs):
            if n + 1 not in gs:
                continue
            a, b = gs[n], gs[n + 1]
            used_a = {index[name] for name in a.used}
            used_b = {index[name] for name in b.used}
            rows.append({"start_face": start, "target_face": target, "n": n,
                         "gait": a.gait_id, "gait_plus_one": b.gait_id,
                         "nested": used_a <= used_b,
                         "extends": used_a <= used_b and all(
                             abs(a.delta[i] - b.delta[i]) < 1e-9 for i in used_a),
                         "added": " ".join(ACTUATOR_NAMES[i] for i in sorted(used_b - used_a))})
    return rows


def nesting_markdown(lib: GaitLibrary) -> str:
    lines = ["| start | target | n -> n+1 | gaits | set nested | n gait + one actuator | "
             "added |", "|---|---|---|---|---|---|---|"]
    for r in nesting(lib):
        lines.append(f"| {r['start_face']} | {r['target_face']} | {r['n']} -> {r['n'] + 1} | "
                     f"{r['gait']} -> {r['gait_plus_one']} | {'yes' if r['nested'] else 'no'} | "
                     f"{'yes' if r['extends'] else 'no'} | {r['added'] or '-'} |")
    return "\n".join(lines)


LOG_COLUMNS = ("stage", "rung", "start_face", "target_face", "n_actuators", "candidate",
               "origin", "samples", "successes", "rate", "margin", "necessary", "note",
               "delta_mm")


def log_csv(rows: Iterable[Mapping]) -> str:
    """search_log.csv (csv-quoted: a necessity note holds commas and semicolons)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, extrasaction="ignore", restval="",
                       lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


#: the log of a search that has not finished (``gaits search`` rewrites it after each set
#: of cells and on a stop or an error; removed once search_log.csv is written)
PARTIAL_LOG = "search_log.partial.csv"


def keep_partial_log(rows: Iterable[Mapping], path: str | Path) -> None:
    """Write ``rows`` as search_log.csv is written, to ``path``, whole or not at all (a
    temporary file renamed over it: a kill mid-write leaves the previous version)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(log_csv(rows))
    os.replace(tmp, path)


def rung_summary(rows: Iterable[Mapping]) -> str:
    """Distribution of the objective (success rate) per rung, and of the stress
    tie-breaker's rate: the saturation check."""
    groups: dict[tuple[str, int], list[float]] = {}
    for r in rows:
        if r["rung"].startswith("rung") or r["rung"] == "stress":
            groups.setdefault((r["rung"], int(r["samples"])), []).append(float(r["rate"]))
    lines = ["| rung | samples | candidates | min | p25 | median | p75 | max | at 100 % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (rung, k), v in sorted(groups.items(),
                               key=lambda kv: (kv[0][0] == "stress", kv[0][1], kv[0][0])):
        q = np.percentile(v, [0, 25, 50, 75, 100])
        lines.append(f"| {rung} | {k} | {len(v)} | " + " | ".join(f"{x:.2f}" for x in q)
                     + f" | {sum(x == 1.0 for x in v)} |")
    return "\n".join(lines)


def necessity_summary(rows: Iterable[Mapping]) -> str:
    """Per stage: candidates checked by the necessity rule, and how many it refused."""
    by: dict[str, list[bool]] = {}
    for r in rows:
        if r["rung"] == "necessity":
            by.setdefault(r["stage"].replace(" refine", ""), []).append(
                str(r["necessary"]) == "True")
    lines = ["| stage | checked | every actuator matters | refused (an actuator inert or "
             "no roll) |", "|---|---|---|---|"]
    for st, v in by.items():
        lines.append(f"| {st} | {len(v)} | {sum(v)} | {len(v) - sum(v)} |")
    return "\n".join(lines)


def budget_summary(rows: Iterable[Mapping]) -> str:
    """Per cell (start face, target, n): how many finalists passing the rule were
    evaluated on every search sample, of the budget -- the search's equal budget."""
    lines = ["| start | target | n | budget |", "|---|---|---|---|"]
    for r in rows:
        if r["rung"] == "budget":
            lines.append(f"| {r['start_face']} | {r['target_face']} | {r['n_actuators']} | "
                         f"{r['note']} |")
    return "\n".join(lines)


#: settings that may differ between per-face searches that merge into one library: where
#: and how fast the trials ran, and which faces (they must not overlap)
MERGE_FREE = frozenset({"start_faces", "workers", "pool_mode", "scheduler", "executor",
                        "engine"})


def read_search(out_dir: str | Path) -> tuple[GaitLibrary, list[dict]]:
    """A search's directional library and its log (rows of strings) from ``out_dir``."""
    out = Path(out_dir)
    try:
        lib = GaitLibrary.load(out / "directional_gaits.json")
        with (out / "search_log.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, GaitError) as e:
        raise SearchError(f"{out} is not a finished search (directional_gaits.json and "
                          f"search_log.csv): {e}") from None
    if "settings" not in lib.provenance or "gaits" not in lib.provenance:
        raise SearchError(f"{out}/directional_gaits.json has no search provenance "
                          "(settings, gaits): not written by `gaits search`")
    return lib, rows


@dataclass
class _Part:
    """One per-face search of a merge: its folder, directional library and log rows."""

    folder: str
    lib: GaitLibrary
    rows: list[dict]

    @property
    def faces(self) -> tuple[str, ...]:
        return tuple(self.lib.provenance["settings"]["start_faces"])


def merge_searches(out_dirs: Sequence[str | Path]) -> SearchResult:
    """One library from searches of different start faces under the same settings (rule,
    seeds, screen, budget, physics...): what one search of all their faces gives, since
    each start face draws its own stream from the seed (:func:`..racing.run_search`) --
    the gaits renumbered 101.. in canonical face order, the logs concatenated, the study
    set and the per-direction sets picked again; the provenance keeps each part's
    folder, code version, trials and wall time (``parts``)."""
    order = list(CANONICAL.values())
    parts = [_Part(str(d), *read_search(d)) for d in out_dirs]
    if len(parts) < 2:
        raise SearchError("merge needs at least two searches (one per start face)")
    parts.sort(key=lambda p: min(order.index(f) if f in order else len(order)
                                 for f in p.faces))
    first = parts[0].lib.provenance["settings"]
    seen: set[str] = set()
    for p in parts:
        d, faces, st = p.folder, p.faces, p.lib.provenance["settings"]
        differ = sorted(k for k in set(st) | set(first) if k not in MERGE_FREE
                        and st.get(k) != first.get(k))
        if differ:
            raise SearchError(f"{d} was searched with other settings than {parts[0].folder} "
                              f"({', '.join(f'{k}: {st.get(k)!r} vs {first.get(k)!r}' for k in differ)}); "
                              "only searches under one rule, seed and budget merge")
        if seen & set(faces):
            raise SearchError(f"{d} searched {', '.join(sorted(seen & set(faces)))} again: "
                              "each start face comes from one search")
        seen |= set(faces)
    dirs: list[Gait] = []
    meta: list[dict] = []
    log: list[dict] = []
    push: dict = {}
    for p in parts:
        for m in p.lib.provenance["gaits"]:
            g = p.lib.get(m["gait_id"])
            gid = 101 + len(dirs)
            dirs.append(Gait(gid, g.start_face, g.expected_face, g.delta))
            meta.append({**m, "gait_id": gid})
        push.update(p.lib.provenance.get("push_per_actuator", {}))
        log.extend(p.rows)
    faces_all = [f for p in parts for f in p.faces]
    versions = {str(p.lib.provenance.get("code_version")) for p in parts}
    prov = {k: v for k, v in parts[0].lib.provenance.items() if k != "gaits"}
    prov.update({
        "settings": {**first, "start_faces": faces_all},
        "push_per_actuator": push,
        "code_version": versions.pop() if len(versions) == 1 else "mixed (see parts)",
        "trials": sum(int(p.lib.provenance.get("trials", 0)) for p in parts),
        "total_wall_s": round(sum(float(p.lib.provenance.get("total_wall_s", 0.0))
                                  for p in parts), 1),
        "parts": [{"search": p.folder, "start_faces": list(p.faces),
                   **{k: p.lib.provenance.get(k)
                      for k in ("code_version", "trials", "total_wall_s")}}
                  for p in parts],
    })
    return assemble(dirs, meta, prov, faces_all, first["counts"], log)
