"""``tensegrity-eval engines A B``: the same campaign on two physics engines, compared
trial by trial (:mod:`..crossengine`)."""
from __future__ import annotations

import sys


def add_parser(sub) -> None:
    en = sub.add_parser("engines", help="the same campaign on two physics engines, trial by "
                        "trial: success rates, agreement, McNemar, F1-F3 per engine")
    en.add_argument("a", help="campaign directory run with one --physics")
    en.add_argument("b", help="campaign directory of the same plan with the other")
    en.add_argument("--out", default="out/engines", help="where engines.md/.csv go")
    en.add_argument("--threshold", type=float, default=0.8,
                    help="a gait is robust on an engine at this success rate (default 0.8)")
    en.add_argument("--header", help="first paragraph of engines.md (default: the command)")
    en.set_defaults(func=run)


def run(args) -> int:
    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.crossengine import CrossEngineError, write
    from tensegrity_eval.logs.errors import LogError

    header = (args.header or f"Produced by `tensegrity-eval engines {args.a} {args.b} --out "
              f"{args.out}` at commit {code_version()}.")
    try:
        md, csv, rows = write(args.a, args.b, args.out, header, args.threshold)
    except (CrossEngineError, LogError, OSError) as e:
        print(f"tensegrity-eval engines: {e}", file=sys.stderr)
        return 2
    print(md.read_text())
    print(f"report: {md}, {csv}")
    return 0
