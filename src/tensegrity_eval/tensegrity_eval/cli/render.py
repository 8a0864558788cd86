"""``tensegrity-eval render FILE --out trial.gif``: a trial drawn from its log alone
(:mod:`..render`)."""
from __future__ import annotations

import sys


def add_parser(sub) -> None:
    rd = sub.add_parser("render", help="draw a trial from its MCAP log alone (GIF or MP4)")
    rd.add_argument("file", help="a trial's .mcap file")
    rd.add_argument("--out", required=True, help="trial.gif (or .mp4 with ffmpeg installed)")
    rd.add_argument("--fps", type=int, default=10, help="video frames per second (default 10)")
    rd.add_argument("--speed", type=float, default=2.0,
                    help="trial seconds per video second (default 2)")
    rd.set_defaults(func=run)


def run(args) -> int:
    from tensegrity_eval.logs.render import RenderError, load_frames, render

    try:
        path = render(load_frames(args.file), args.out, fps=args.fps, speed=args.speed)
    except RenderError as e:
        print(f"tensegrity-eval render: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
