"""``tensegrity-eval smoke``: a short run of the embedded twin (:mod:`..smoke`)."""
from __future__ import annotations

import sys

from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from tensegrity_eval.cli.common import CliError, physics_flag


def add_parser(sub) -> None:
    sm = sub.add_parser("smoke", help="short run of the embedded twin")
    sm.add_argument("--face", default=DEFAULT_START_FACE, choices=robot_description().face_names(),
                    help=f"start face (default {DEFAULT_START_FACE})")
    sm.add_argument("--actuation", default="A1=256,A4=156,A6=156",
                    help="target lengths in mm (default 'A1=256,A4=156,A6=156', which tips "
                         "the robot from TC-6 onto TO-11)")
    sm.add_argument("--payload", default="body", choices=("body", "lumped"))
    sm.add_argument("--hold", type=float, default=4.5,
                    help="seconds of sim time to slew before settling (default 4.5)")
    physics_flag(sm)
    sm.set_defaults(func=run)


def parse_actuation(text: str) -> dict[str, float]:
    """``"A1=156,A2=256"`` (mm) -> {"A1": 0.156, "A2": 0.256} (m)."""
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, _, value = item.partition("=")
        if name not in ACTUATOR_NAMES:
            raise CliError(f"unknown actuator {name!r} in --actuation (use A1..A6)")
        try:
            out[name] = float(value) / 1000.0
        except ValueError:
            raise CliError(f"--actuation {item!r}: length must be a number in mm") from None
    return out


def run(args) -> int:
    from tensegrity_msgs_py.interfaces import ActuatorCommand, InterfaceError
    from tensegrity_sim.config import SimConfig, SimConfigError

    from tensegrity_eval.trial.smoke import smoke_run

    try:
        config = SimConfig().with_values({"start_face": args.face,
                                          "payload_mode": args.payload,
                                          "physics": args.physics})
        targets = parse_actuation(args.actuation)
        ActuatorCommand.create(list(targets), list(targets.values()))
    except (SimConfigError, InterfaceError, CliError) as e:
        print(f"tensegrity-eval smoke: {e}", file=sys.stderr)
        return 2
    res = smoke_run(config, targets, args.hold)
    print(f"Tensegrity twin smoke run ({args.physics}, start {args.face}, payload "
          f"{args.payload}, design parameters)")
    print(f"{'phase':<44} {'face':>6} {'settled':>8} {'travel [cm]':>12} {'t_sim [s]':>10}")
    for label, obs, ok in res.rows:
        print(f"{label:<44} {obs.face:>6} {str(ok):>8} {obs.travel * 100:>12.2f} {obs.time:>10.2f}")
    print(f"simulated {res.sim_time:.1f} s in {res.wall:.1f} s wall "
          f"({res.sim_time / res.wall:.1f}x real time)")
    return 0
