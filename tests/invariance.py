"""What a trial produces, as a fingerprint to compare two commits by (a refactor that
must not change a number: issue 36).

    python -m tests.invariance --out A.json                 # this checkout
    PYTHONPATH=<worktree>/src/... python -m tests.invariance --out B.json   # another
    python -m tests.invariance --compare A.json B.json      # exit 1 on a difference

The fingerprint holds, for each engine:

* trajectory hashes: sha256 of the node positions and velocities every 0.1 s of a 3 s
  roll of gait 1's actuation from the settled start face, for four configurations
  (the design; the payload lumped; the strut mass distributed; per-actuator factors);
* the study set (the library's base gaits with ids 1-18) x ``--samples`` samples of the
  robustness campaign in-process on 2 workers: results.csv's bytes, every trial's
  outcome, final face, travel and simulated duration (and its logs, hashed, which
  ``--compare`` leaves out: :func:`comparable`);
* a 24-trial campaign (gaits 1 and 10 x 12 samples, 1 worker): results.csv, records and
  every logged message (topic, data, time offset in its log) hashed per trial.

Heavy: a study command, not a test (about 5 minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path


def _make_twin(config):
    try:
        from tensegrity_sim.twin import make_twin
    except ImportError:  # a checkout from before the engine registry
        from tensegrity_sim.engine import make_twin
    return make_twin(config)


def trajectory_hashes(physics: str) -> dict[str, str]:
    from tensegrity_sim.config import SimConfig

    configs = {
        "design": {},
        "lumped": {"payload_mode": "lumped"},
        "distributed": {"mass_model": "distributed"},
        "per_actuator": {"actuation": "per_actuator", "actuation_factor_a1": 0.8,
                         "actuation_factor_a4": 1.15, "actuation_factor_a6": 0.9},
    }
    out = {}
    for name, values in configs.items():
        h = hashlib.sha256()
        with _make_twin(SimConfig(physics=physics, **values)) as sim:
            sim.place()
            sim.set_targets({"A1": 0.256, "A4": 0.156, "A6": 0.156})
            for _ in range(30):
                sim.run(0.1)
                h.update(sim.P.tobytes())
                h.update(sim.V.tobytes())
        out[name] = h.hexdigest()
    return out


def _log_digest(path: Path) -> str:
    from mcap.reader import make_reader

    h = hashlib.sha256()
    with open(path, "rb") as f:
        reader = make_reader(f)
        first = None
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            first = message.log_time if first is None else first
            if channel.topic in ("/diagnostics", "/rosout"):
                continue  # wall-clock text
            h.update(channel.topic.encode())
            h.update(str(message.log_time - first).encode())
            h.update(message.data)
    return h.hexdigest()


def campaign_fingerprint(physics: str, gaits: list[int], samples: int, workers: int,
                         out: Path) -> dict:
    from tensegrity_eval.campaigns.campaign import load_outcomes

    try:
        from tensegrity_eval.campaigns.loading import load_config
    except ImportError:  # before campaign.py was split
        from tensegrity_eval.campaigns.campaign import load_config
    from tensegrity_eval.logs.mcaplog import trial_files

    try:
        from tensegrity_eval.runtime.executors import run_executor as run
    except ImportError:  # before the executor rename
        from tensegrity_eval.runtime.engines import run_engine as run
    config = load_config("robustness", overrides={"physics": physics, "samples": samples,
                                                  "gaits": gaits, "workers": workers})
    run(config, out, "local", progress=False)
    trials = {}
    for o in load_outcomes(out / "trials"):
        r = o.record
        trials[r.trial_id] = [str(r.outcome), r.final_face, repr(r.travel), repr(r.sim_duration),
                              r.reason]
    logs = {p.name: _log_digest(p) for p in trial_files(out / "trials")}
    return {"results_csv": (out / "results.csv").read_text(), "trials": trials, "logs": logs}


def fingerprint(samples: int) -> dict:
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

    lib = GaitLibrary.load(default_library_path())
    study = sorted(g.gait_id for g in lib.gaits if g.gait_id <= 18)
    out: dict = {"study_gaits": study}
    with tempfile.TemporaryDirectory(prefix="invariance-") as d:
        for physics in ("pybullet", "mujoco"):
            out[physics] = {
                "trajectories": trajectory_hashes(physics),
                "study": campaign_fingerprint(physics, study, samples, 2, Path(d) / physics),
                "campaign24": campaign_fingerprint(physics, [1, 10], 12, 1,
                                                   Path(d) / f"{physics}-24"),
            }
    return out


def comparable(fp: dict) -> dict:
    """What must be identical between two commits. The study set runs on 2 workers, so
    which trials share a worker's twin depends on scheduling: a reused twin's clock
    starts a trial at another sim time, which moves its logged stamps and its simulated
    duration in the 1e-9 s digit (measured: 11.98 vs 11.980000001 s between two runs),
    never an outcome, a face or a travel. The study's logs are left out and its durations
    compared to 1e-6 s; the 1-worker campaign's logs and records must match exactly."""
    out = json.loads(json.dumps(fp))
    for e in ("pybullet", "mujoco"):
        study = out[e]["study"]
        study.pop("logs", None)
        for row in study["trials"].values():
            row[3] = f"{float(row[3]):.6f}"
    return out


def differences(a: dict, b: dict, where: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'B' if k not in a else 'A'}")
            else:
                out += differences(a[k], b[k], f"{where}/{k}")
        return out
    return [] if a == b else [f"{where}: {a!r:.120} != {b!r:.120}"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.invariance", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="write this checkout's fingerprint here (JSON)")
    ap.add_argument("--samples", type=int, default=10, help="samples of the study set (10)")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two fingerprints")
    args = ap.parse_args(argv)
    if args.compare:
        a, b = (comparable(json.loads(Path(p).read_text())) for p in args.compare)
        diff = differences(a, b)
        n = sum(len(a[e]["study"]["trials"]) + len(a[e]["campaign24"]["trials"])
                for e in ("pybullet", "mujoco"))
        print(f"{n} trials, {sum(len(a[e]['trajectories']) for e in ('pybullet', 'mujoco'))} "
              f"trajectories compared: {len(diff)} difference(s)")
        print("\n".join(diff[:50]))
        return 1 if diff else 0
    if not args.out:
        ap.error("--out or --compare")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    fp = fingerprint(args.samples)
    Path(args.out).write_text(json.dumps(fp, indent=1, sort_keys=True))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
