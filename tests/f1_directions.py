"""F1 per rolling direction and necessity rule (issue 39; docs/study/f1_directions.md).
Not a test: a measurement, run by hand.

``python -m tests.f1_directions --search out/search-none,out/search-outcome,out/search-design
--out out/f1 [--samples 56] [--physics both] [--actuation shared] [--scales 1]``: for every
search folder (``gaits search --rule R --out-dir ...``) and every direction set it wrote
(``directions/<start>_<target>.json``: one direction whose 3-, 4- and 5-actuator cells
all have a gait), the robustness study's campaign on that direction's gaits
(``tensegrity-eval study --library ... --campaign-only --executor local``): the campaign
seed's samples (independent of the search's), every engine and actuation design asked
for, F1 tested as the study tests it (``findings.csv``), into ``<out>/<search folder
name>/<direction>``. A direction whose study finished (its ``f1_run.json``) is not run
again; an unfinished one resumes its campaigns.

``python -m tests.f1_directions --verdict out/f1,out/f1-scales``: one verdict per direction
over every arm (rule, actuation design, scale) of those folders, as findings.md states it
(:mod:`tensegrity_eval.analysis.f1_directions`).

``python -m tests.f1_directions --table out/f1``: the Markdown table of
docs/study/f1_directions.md -- per rule and direction, the actuators' quasi-static push
across the direction's edge, the gaits, their successes per engine and F1's verdict
(effect per added actuator, 95 % CI, p) per engine and jointly.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from tensegrity_eval.trial.gait import SCALES


def _ids(lib: Path, scales: list[float]) -> list[int]:
    gaits = json.loads(lib.read_text())["gaits"]
    return [g["gait_id"] for g in gaits if round(g.get("scale", 1.0), 6) in scales]


def run(args) -> int:
    out = Path(args.out)
    scales = [float(s) for s in args.scales.split(",")]
    bad = [s for s in scales if s not in SCALES]
    if bad:
        print(f"f1_directions: scales must be among {SCALES}, got {bad}", file=sys.stderr)
        return 2
    failed = 0
    for search in (Path(s) for s in args.search.split(",")):
        for lib in sorted((search / "directions").glob("*.json")):
            dest = out / search.name / lib.stem  # one folder per search, whatever its rule
            if (dest / "f1_run.json").exists():
                print(f"{search.name} {lib.stem}: done before, not run again", flush=True)
                continue
            cmd = [sys.executable, "-m", "tensegrity_eval.cli", "study", "--library", str(lib),
                   "--gaits", ",".join(map(str, _ids(lib, scales))),
                   "--samples", str(args.samples), "--physics", args.physics,
                   "--actuation", args.actuation, "--campaign-only", "--executor", "local",
                   "--workers", str(args.workers), "--no-progress", "--out", str(dest)]
            t0 = time.perf_counter()
            rc = subprocess.call(cmd)
            wall = time.perf_counter() - t0
            print(f"{search.name} {lib.stem}: rc {rc}, {wall:.0f} s wall", flush=True)
            if rc == 0:
                dest.mkdir(parents=True, exist_ok=True)
                (dest / "f1_run.json").write_text(json.dumps(
                    {"command": cmd, "wall_s": round(wall, 1), "library": str(lib),
                     "physics": args.physics, "actuation": args.actuation,
                     "scales": scales}))
            failed += rc != 0
    return 1 if failed else 0


def table(args) -> int:
    from tensegrity_eval.analysis.f1_directions import (F1DirectionsError, read_runs,
                                                        table_markdown)
    try:
        rows = read_runs([args.table])
    except F1DirectionsError as e:
        print(f"f1_directions: {e}", file=sys.stderr)
        return 1
    print(table_markdown(rows), end="")
    return 0


def verdict(args) -> int:
    from tensegrity_eval.analysis.f1_directions import (F1DirectionsError, direction_verdicts,
                                                        read_runs, verdict_markdown)
    roots = args.verdict.split(",")
    try:
        rows = read_runs(roots)
    except F1DirectionsError as e:
        print(f"f1_directions: {e}", file=sys.stderr)
        return 1
    print(verdict_markdown(direction_verdicts(rows), roots), end="")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.f1_directions", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--search", help="comma-separated search folders (one per rule)")
    ap.add_argument("--out", help="where the per-direction studies go")
    ap.add_argument("--samples", type=int, default=56,
                    help="campaign samples drawn (default 56: >= 50 feasible on TC-6)")
    ap.add_argument("--physics", default="both", choices=("pybullet", "mujoco", "both"))
    ap.add_argument("--actuation", default="shared",
                    help="comma-separated actuation designs (default shared)")
    ap.add_argument("--scales", default="1", help="comma-separated scales (default 1)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table", help="print the Markdown table of a --out folder")
    ap.add_argument("--verdict", help="print the verdict per direction over every arm of "
                                      "comma-separated --out folders (findings.md's section)")
    args = ap.parse_args(argv)
    if args.table:
        return table(args)
    if args.verdict:
        return verdict(args)
    if not (args.search and args.out):
        ap.error("--search and --out (or --table)")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
