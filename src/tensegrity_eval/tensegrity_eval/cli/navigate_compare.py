"""``tensegrity-eval navigate-compare FIRST SECOND``: two navigation studies of the same
sampled robots (e.g. two transition models) compared row by row, paired on the robots
(:func:`..navigation.between_studies`, docs/navigation.md)."""
from __future__ import annotations

import json
import sys
from pathlib import Path


def add_parser(sub) -> None:
    nc = sub.add_parser("navigate-compare", help="two navigation studies of the same sampled "
                        "robots compared per goal and planner (exact McNemar)")
    nc.add_argument("first", help="a navigate-study folder, or its navigation_runs.json")
    nc.add_argument("second", help="the other study (the same --seed and --samples)")
    nc.add_argument("--names", default="first,second",
                    help="what to call the two studies in the table, comma-separated "
                         "(default first,second)")
    nc.add_argument("--out", help="also write the table to this markdown file")
    nc.set_defaults(func=run)


def _runs(where: str) -> list[dict]:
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


def run(args) -> int:
    from tensegrity_eval.planning.navigation import between_markdown, between_studies

    names = tuple(n.strip() for n in args.names.split(","))
    if len(names) != 2 or not all(names):
        print("tensegrity-eval navigate-compare: --names takes two names, e.g. "
              "current,v1-nested", file=sys.stderr)
        return 2
    try:
        table = between_markdown(between_studies(_runs(args.first), _runs(args.second)),
                                 (names[0], names[1]))
    except ValueError as e:  # StudyMismatchError is one: the studies' robots differ
        print(f"tensegrity-eval navigate-compare: {e}", file=sys.stderr)
        return 2
    print(table, end="")
    if args.out:
        try:
            Path(args.out).write_text(table)
        except OSError as e:
            print(f"tensegrity-eval navigate-compare: cannot write {args.out}: {e.strerror}",
                  file=sys.stderr)
            return 2
    return 0
