"""``tensegrity-eval replay FILE``: a trial's messages republished with their timing
(:func:`..replay.replay`)."""
from __future__ import annotations

import sys


def add_parser(sub) -> None:
    rl = sub.add_parser("replay", help="republish a trial's messages with their timing")
    rl.add_argument("file")
    rl.add_argument("--rate", type=float, default=1.0, help="speed factor (0 = no waiting)")
    rl.add_argument("--namespace", default="", help="prefix for relative topic names")
    rl.add_argument("--delay", type=float, default=1.0,
                    help="seconds to wait for subscribers before the first message (default 1)")
    rl.add_argument("--wait-for", action="append", default=[], metavar="TOPIC",
                    help="a logged topic (e.g. /actuator_state) that must have a matched "
                         "subscriber before the first message; repeatable; --delay runs after")
    rl.add_argument("--wait-timeout", type=float, default=30.0,
                    help="seconds to wait for --wait-for subscribers, else exit 3 and publish "
                         "nothing (default 30)")
    rl.set_defaults(func=run)


def run(args) -> int:
    import rclpy

    from tensegrity_msgs_py.stop import ensure_rclpy

    from tensegrity_eval.logs.errors import LogError
    from tensegrity_eval.logs.replay import NoSubscriberError, replay

    own = ensure_rclpy()
    node = None
    try:
        node = rclpy.create_node("replay")
        n = replay(node, args.file, rate=args.rate, namespace=args.namespace, delay=args.delay,
                   wait_for=tuple(args.wait_for), wait_timeout=args.wait_timeout)
        print(f"published {n} messages from {args.file}")
        return 0
    except NoSubscriberError as e:
        print(f"tensegrity-eval replay: {e}", file=sys.stderr)
        return 3
    except LogError as e:  # a damaged file included (mcaplog.reading): one line
        print(f"tensegrity-eval replay: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # not readable at all (a folder, no permission)
        print(f"tensegrity-eval replay: cannot read {args.file}: {e.strerror or e}",
              file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        if own:  # a context this command started (not a caller's, e.g. a test's)
            rclpy.shutdown()
