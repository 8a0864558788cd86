"""The policy's arrivals on its own model, its robots' gait outcomes drawn per try (what
the policy assumes) or kept per robot (what a sampled twin robot does), beside what the
twin's robots did in a navigation study (docs/navigation.md, "Why not more").

    python -m tests.policy_persistence [--study docs/study/navigation-policy]
        [--runs 500] [--step-limit 30] [--seed 0]

Prints one markdown table: per goal, the policy's predicted arrival within the step
limit, the model robots' arrival rate (95 % Wilson CI) for each way of drawing outcomes,
and the twin's (the study's policy runs with re-planning). No physics: seconds per goal
after the policy's solve.
"""
from __future__ import annotations

import argparse
import sys

from tensegrity_eval.planning.model import TransitionModel
from tensegrity_eval.planning.planner import State
from tensegrity_eval.planning.policy import POLICY, solve_policy
from tensegrity_eval.planning.rollout import rollouts
from tensegrity_eval.planning.study import STUDY_GOALS, STUDY_PLANNER, study_runs
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

#: (persistence, drop a failed gait): the policy's assumption, then a navigation's rule
#: on robots of each kind
ARMS = (("try", False), ("try", True), ("gait", True), ("robot", True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="docs/study/navigation-policy",
                    help="a navigate-study folder with policy runs (the twin's arrivals)")
    ap.add_argument("--model", default="current")
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--step-limit", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        rows = [r for r in study_runs(args.study)
                if r["objective"] == POLICY and r["outcome"] != "infeasible"]
    except ValueError as e:
        print(f"policy_persistence: {e}", file=sys.stderr)
        return 2
    tm = TransitionModel.load(args.model)
    start = State(DEFAULT_START_FACE, 0.0, (0.0, 0.0))
    head = " | ".join(f"{p}{', failed gait dropped' if d else ''}" for p, d in ARMS)
    print(f"| goal (1 m) | predicted within {args.step_limit} | {head} | twin (study) |")
    print("|---" * (3 + len(ARMS)) + "|")
    for goal, xy in STUDY_GOALS.items():
        pol = solve_policy(tm, start, xy, STUDY_PLANNER)
        cells = []
        for persistence, drop in ARMS:
            r = rollouts(pol, tm, start, xy, args.runs, args.step_limit, persistence, drop,
                         seed=args.seed)
            lo, hi = r.interval()
            cells.append(f"{r.rate:.2f} [{lo:.2f}, {hi:.2f}]")
        twin = [r for r in rows if r["goal"] == goal]
        got = sum(r["reached"] for r in twin)
        print(f"| {goal} | {pol.reach_probability(start, args.step_limit):.3f} | "
              f"{' | '.join(cells)} | {got}/{len(twin)} ({got / max(1, len(twin)):.2f}) |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
