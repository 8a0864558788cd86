"""``tensegrity-eval navigate``: a plan executed closed-loop on the twin or the robot
(:func:`..navigator_node.run_navigation`, docs/navigation.md)."""
from __future__ import annotations

import sys

from tensegrity_msgs_py.interfaces import RobotKind
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE
from tensegrity_sim.registry import DEFAULT_ENGINE

from tensegrity_eval.cli.common import (CliError, budget, goal, model, physics_flag,
                                        planning_progress)


def add_parser(sub) -> None:
    from tensegrity_eval.planning.policy import navigation_objectives

    objectives = navigation_objectives()
    nv = sub.add_parser("navigate", help="execute a plan closed-loop on the twin or the robot")
    nv.add_argument("--goal", required=True, help="X,Y [m] from the start (x downhill)")
    nv.add_argument("--backend", default=RobotKind.SIM.value, choices=tuple(RobotKind))
    nv.add_argument("--namespace", help="namespace of a running sim_node / hw_node "
                                        "(default: start a sim node)")
    nv.add_argument("--objective", default="robust", choices=tuple(objectives),
                    help="; ".join(f"{name}: {what}" + (" (default)" if name == "robust" else "")
                                   for name, what in objectives.items()))
    nv.add_argument("--no-replan", action="store_true", help="follow the first plan open loop")
    nv.add_argument("--step-limit", type=int, default=40)
    nv.add_argument("--model", help="transition model JSON, or the one of a named library: "
                    "current (default), v1-nested")
    nv.add_argument("--out", default="out/navigate", help="MCAP log and ground-track plot")
    physics_flag(nv, help=f"of the sim node this command starts (default {DEFAULT_ENGINE}; "
                 "a running node given by --namespace keeps its own)")
    nv.add_argument("--budget", type=float, default=60.0,
                    help="[s] wall-clock budget of each (re-)plan (default 60; inf: none); "
                    "progress of a long search on stderr")
    nv.set_defaults(func=run)


def run(args) -> int:
    """Exit codes: 0 reached, 3 not reached, 2 bad input, 1 an error, 128 + signal
    (130 SIGINT, 143 SIGTERM) stopped by a signal: the gaits done so far are logged;
    nothing resumes a navigation (run it again for a new one)."""
    from tensegrity_eval.nodes.navigator_node import NavigationStopped

    try:
        return _navigate(args)
    except NavigationStopped as e:  # nothing resumes a navigation: say what there is
        print(f"tensegrity-eval navigate: stopped by {_signal_name(e)} after {e.gaits} "
              f"gait(s), goal not reached; the run so far is logged in {e.log}",
              file=sys.stderr)
        return _stopped_code(e)
    except KeyboardInterrupt as e:  # before the gaits began: nothing was logged
        print(f"tensegrity-eval navigate: stopped by {_signal_name(e)} before the first gait; "
              "nothing was logged", file=sys.stderr)
        return _stopped_code(e)


def _navigate(args) -> int:
    from tensegrity_eval.runtime.runner import EvalError
    from tensegrity_eval.nodes.navigator_node import run_navigation
    from tensegrity_eval.planning.model import PlannerError
    from tensegrity_eval.planning.planner import PlannerSettings, State, check_goal

    try:
        tm = model(args.model)
        xy = goal(args.goal)
        check_goal(State(DEFAULT_START_FACE, 0.0, (0.0, 0.0)), xy, PlannerSettings())
        st = PlannerSettings(time_budget=budget(args.budget), progress=planning_progress)
        if args.physics != DEFAULT_ENGINE and (args.namespace or args.backend != RobotKind.SIM):
            raise CliError(f"--physics {args.physics} chooses the engine of the sim node this "
                           "command starts: a running node (--namespace) or the robot keeps "
                           "its own")
    except (PlannerError, CliError) as e:
        print(f"tensegrity-eval navigate: {e}", file=sys.stderr)
        return 2
    try:
        res, mcap, png = run_navigation(tm, xy, args.out, args.objective, not args.no_replan,
                                        args.namespace or None, args.backend, args.step_limit,
                                        settings=st, physics=args.physics)
    except (EvalError, PlannerError) as e:
        print(f"tensegrity-eval navigate: {e}", file=sys.stderr)
        return 1
    for r in res.records:
        print(f"{r.k + 1:>3} {r.start_face:<6} -> {r.final_face:<6} (planned {r.planned_face}, "
              f"p {r.p:.2f}) {r.outcome:<8} at ({r.xy[0]:.3f}, {r.xy[1]:.3f}) m")
    print(f"{'reached' if res.reached else 'NOT reached'}: {res.reason}; {res.gaits} gaits, "
          f"{res.duration:.0f} s robot time, {res.planning_cpu_s:.2f} s planning CPU; "
          f"log {mcap}, plot {png}")
    return 0 if res.reached else 3


def _signal_name(e: KeyboardInterrupt) -> str:
    """The stop signal's name (``SIGTERM``; a KeyboardInterrupt without one: interrupt)."""
    import signal

    signum = getattr(e, "signum", None)
    return signal.Signals(signum).name if signum is not None else "interrupt"


def _stopped_code(e: KeyboardInterrupt) -> int:
    """128 + the stop signal's number, as the other commands exit (130 without one)."""
    signum = getattr(e, "signum", None)
    return 130 if signum is None else 128 + int(signum)
