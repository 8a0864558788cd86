"""``tensegrity-eval``: the evaluation command line.

Sub-commands:

* ``smoke`` -- a short run of the embedded PyBullet twin: settle on a start face at
  design parameters, extend/shorten some actuators, return them to 200 mm, and print
  which face the robot rests on after each phase and how far the centroid travelled.
"""
from __future__ import annotations

import argparse
import sys
import time

from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description


class CliError(Exception):
    """A user error on the command line."""


def _parse_actuation(text: str) -> dict[str, float]:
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


def cmd_smoke(args) -> int:
    from tensegrity_msgs_py.interfaces import ActuatorCommand, InterfaceError
    from tensegrity_sim.config import SimConfig, SimConfigError
    from tensegrity_sim.physics import TensegrityPhysics

    try:
        config = SimConfig().with_values({"start_face": args.face,
                                          "payload_mode": args.payload})
        targets = _parse_actuation(args.actuation)
        ActuatorCommand.create(list(targets), list(targets.values()))
    except (SimConfigError, InterfaceError, CliError) as e:
        print(f"tensegrity-eval smoke: {e}", file=sys.stderr)
        return 2
    rows = []
    wall0 = time.perf_counter()
    with TensegrityPhysics(config) as sim:
        settled = sim.settle(10.0)
        sim.mark_origin()
        rows.append(("settle at design parameters", sim.observe(), settled))
        sim.set_targets(targets)
        sim.run(args.hold)
        settled = sim.settle(10.0)
        rows.append(("actuate " + ", ".join(f"{k}={v * 1e3:.0f} mm" for k, v in targets.items()),
                     sim.observe(), settled))
        sim.set_targets({n: ACTUATOR_REST_LENGTH for n in ACTUATOR_NAMES})
        sim.run(args.hold)
        settled = sim.settle(10.0)
        rows.append(("return all actuators to 200 mm", sim.observe(), settled))
        sim_time = sim.time
    wall = time.perf_counter() - wall0
    print(f"Tensegrity twin smoke run (start {args.face}, payload {args.payload}, "
          f"design parameters)")
    print(f"{'phase':<44} {'face':>6} {'settled':>8} {'travel [cm]':>12} {'t_sim [s]':>10}")
    for label, obs, ok in rows:
        print(f"{label:<44} {obs.face:>6} {str(ok):>8} {obs.travel * 100:>12.2f} {obs.time:>10.2f}")
    print(f"simulated {sim_time:.1f} s in {wall:.1f} s wall ({sim_time / wall:.1f}x real time)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tensegrity-eval", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    sm = sub.add_parser("smoke", help="short run of the embedded PyBullet twin")
    sm.add_argument("--face", default="TC-6", choices=robot_description().face_names(),
                    help="start face (default TC-6)")
    sm.add_argument("--actuation", default="A1=256,A4=156,A6=156",
                    help="target lengths in mm (default 'A1=256,A4=156,A6=156', which tips "
                         "the robot from TC-6 onto TO-11)")
    sm.add_argument("--payload", default="body", choices=("body", "lumped"))
    sm.add_argument("--hold", type=float, default=4.5,
                    help="seconds of sim time to slew before settling (default 4.5)")
    sm.set_defaults(func=cmd_smoke)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
