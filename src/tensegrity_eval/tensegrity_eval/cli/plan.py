"""``tensegrity-eval plan``: a plan to a goal for every objective of
:data:`..planner.OBJECTIVES`, and with ``--objective policy`` the policy's expected gaits
and probability of arriving within the step limit beside them (docs/navigation.md)."""
from __future__ import annotations

import sys

from tensegrity_msgs_py.robot import robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from tensegrity_eval.cli.common import budget, goal, model, planning_progress


def add_parser(sub) -> None:
    pl = sub.add_parser("plan", help="robustness-weighted gait plan to a goal, and the "
                        "fewest-gaits plan beside it")
    pl.add_argument("--goal", required=True, help="X,Y [m] from the start (x downhill)")
    pl.add_argument("--start-face", default=DEFAULT_START_FACE)
    pl.add_argument("--slope", type=float, help="slope [deg]; must match the model's")
    pl.add_argument("--tolerance", type=float, default=0.10, help="[m] (default 0.1)")
    pl.add_argument("--model", help="transition model JSON, or the one of a named library: "
                    "current (default), v1-nested")
    pl.add_argument("--objective", choices=("plans", "policy"), default="plans",
                    help="plans: the plan of every A* objective (default); policy: also the "
                    "stochastic-shortest-path policy's expected gaits and its probability of "
                    "arriving within --step-limit gaits")
    pl.add_argument("--step-limit", type=int, default=40,
                    help="gaits a navigation may take (default 40): the policy's arrival "
                    "probability is within it")
    pl.add_argument("--budget", type=float, default=60.0,
                    help="[s] wall-clock budget of each search (default 60; inf: none): a "
                    "search that takes longer than 2 s prints its progress and when it will "
                    "give up, and one that runs out ends with the reason")
    pl.set_defaults(func=run)


def run(args) -> int:
    import math

    from tensegrity_eval.planning.planner import OBJECTIVES, PlannerSettings, State, plan
    from tensegrity_eval.planning.policy import POLICY, solve_policy
    from tensegrity_eval.planning.model import PlannerError, placement

    try:
        tm = model(args.model)
        xy = goal(args.goal)
        if args.slope is not None and abs(math.radians(args.slope) - tm.slope) > 1e-3:
            raise PlannerError(f"the transition model was measured on a "
                               f"{math.degrees(tm.slope):g} deg slope, not {args.slope:g} deg: "
                               f"build one with `tensegrity-eval plan-model --slope {args.slope:g} "
                               f"--out model.json` and pass --model model.json")
        robot_description().face(args.start_face)
        placement(args.start_face)
        st = PlannerSettings(tolerance=args.tolerance, time_budget=budget(args.budget),
                             progress=planning_progress)
        start = State(args.start_face, 0.0, (0.0, 0.0))
        if args.step_limit < 1:
            raise PlannerError(f"--step-limit must be at least 1 gait, got {args.step_limit}")
        plans = [plan(tm, start, xy, o, st) for o in OBJECTIVES]
        pol = solve_policy(tm, start, xy, st) if args.objective == POLICY else None
    except (PlannerError, ValueError) as e:
        print(f"tensegrity-eval plan: {e}", file=sys.stderr)
        return 2
    for p in plans:
        print(p.table())
        print()
    if pol is not None:
        print(pol.table(start, args.step_limit))
        for p in plans:  # the plans' figures beside the policy's
            print(f"  {p.objective} plan: {len(p.steps)} gaits, all as planned with p "
                  f"{p.probability:.3f}")
    return 0
