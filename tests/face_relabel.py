"""How many of a twin bank's trials would an IMU name differently from the twin's contact
rule? (docs/calibration.md, "Which face the robot senses"). Not a test: a measurement, run
by hand.

``python -m tests.face_relabel BANK [--every 4]``: for every ``--every``-th trial of the
campaign folder BANK (run with ``face_sensor: contact``), the face an IMU fixed to the body
would read (tensegrity_msgs_py.imu.sensed_face) from the node positions of the first and
the last robot state the log keeps, beside the contact faces the trial recorded; prints
the counts: infeasible trials that would stand by IMU, counted trials whose start or final
face would differ.
"""
from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path


def relabel(bank: Path, every: int) -> collections.Counter:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from tensegrity_eval.logs.mcaplog import iter_messages, read_trial_record
    from tensegrity_msgs_py import interfaces as I
    from tensegrity_msgs_py.conversions import robot_state_from_msg
    from tensegrity_msgs_py.imu import sensed_face
    from tensegrity_sim.config import SimConfig

    counts: collections.Counter = collections.Counter()
    for f in sorted((bank / "trials").glob("*.mcap"))[::every]:
        rec = read_trial_record(f)
        gravity = SimConfig(slope=rec.parameters["slope"]).gravity_vector
        nodes = []
        for topic, _schema, data, _t, _p in iter_messages(f):
            if topic.rsplit("/", 1)[-1] != I.ROBOT_STATE_TOPIC.rsplit("/", 1)[-1]:
                continue
            state = robot_state_from_msg(deserialize_message(data, DiagnosticArray))
            if state.nodes is not None:
                nodes.append(state.nodes)
        if not nodes:
            counts[(rec.outcome, "no node positions")] += 1
            continue
        start, end = sensed_face(nodes[0], gravity), sensed_face(nodes[-1], gravity)
        if rec.outcome == I.TrialOutcome.INFEASIBLE:
            counts[(rec.outcome, "stands by IMU" if start == rec.start_face else "not by IMU")] += 1
        else:
            same = start == rec.start_face and end == rec.final_face
            counts[(rec.outcome, "same faces by IMU" if same else "a face differs by IMU")] += 1
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.face_relabel", description=__doc__)
    ap.add_argument("bank", type=Path)
    ap.add_argument("--every", type=int, default=4)
    args = ap.parse_args(argv)
    counts = relabel(args.bank, args.every)
    print(f"{sum(counts.values())} trials of {args.bank}")
    for key, n in sorted(counts.items()):
        print(f"{n:6d}  {' / '.join(key)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
