"""``tensegrity-eval navigate-compare FIRST SECOND``: two navigation studies of the same
sampled robots (e.g. two transition models) compared row by row, paired on the robots
(:func:`..planning.study.between_studies`, docs/navigation.md)."""
from __future__ import annotations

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


def run(args) -> int:
    from tensegrity_eval.planning.study import between_markdown, between_studies, study_runs

    names = tuple(n.strip() for n in args.names.split(","))
    if len(names) != 2 or not all(names):
        print("tensegrity-eval navigate-compare: --names takes two names, e.g. "
              "current,v1-nested", file=sys.stderr)
        return 2
    try:
        table = between_markdown(between_studies(study_runs(args.first), study_runs(args.second)),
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
