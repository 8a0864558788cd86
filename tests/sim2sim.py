"""Sim-to-sim validation of the calibration (issue 35, item 4; docs/study/calibration.md).
Not a test: a measurement, run by hand.

``python -m tests.sim2sim --bank out/bank --robots 20 --out out/sim2sim [--gaits 1 4 10]
[--repeats 10] [--truth 200] [--physics mujoco]``: for each of ``--robots`` hidden robots
drawn from the prior (the shipped robustness config; robot i has seed ``--seed`` + i):

1. the experiment, as a lab runs it: the emulator's twin on ``--physics`` is the hidden
   robot (``stm32_emulator --twin --hidden-robot --operator-socket``), behind hw_node and
   the serial protocol, placed by ``sim_operator``; ``tensegrity-eval campaign robustness
   --backend hw --operator topic`` runs ``--gaits`` x ``--repeats``;
2. the truth: the robot's true robustness of every other library gait, a campaign on the
   same engine in-process with the robot's fixed values pinned and its trial-level values
   drawn from its own spreads (``--truth`` samples per gait);
3. ``tensegrity-eval calibrate`` of the experiment on ``--bank`` (a twin bank, of any
   engine: PyBullet for the cross-engine check, the robot's engine for the same-engine one;
   run with ``face_sensor: imu``, as the truth is, since the rig's hw_node names faces
   from the board's IMU);
   ``--no-calibration`` leaves it for later, ``--recalibrate`` redoes it for every finished
   robot on another bank;
4. with ``--recalibrate --local N``, the second round a lab can run with no robot time:
   ``calibrated.yaml`` of step 3 run as a campaign, N samples of every gait on
   ``--local-physics`` (a local bank over the posterior, ``local-BANK/``), and the
   calibration on ``--bank`` plus that local bank (``calibration-BANK+local-BANK/``).

Each robot's folder keeps all three (``experiment/``, ``truth/``, ``calibration-BANK/``
per bank it was calibrated on), and a finished robot (its ``robot.json``) is not run
again. ``--table OUT`` prints the summary per bank: per hyperparameter the coverage of
the hidden truth by the 90 % interval, and the mean absolute error of the calibrated
robustness (and of the share that stands on the start face) of the gaits the
experiments did not run against their true rates, beside the prior's.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from tensegrity_eval.calibration.inference import CalibrationSettings
from tensegrity_eval.calibration.model import HYPERPARAMETERS, CalibrationError, Prior
from tensegrity_eval.calibration.run import read_trials, run_calibration
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES
from tensegrity_eval.trial.gait import GaitLibrary, default_library_path
from tensegrity_msgs_py.interfaces import TrialOutcome


def robots(n: int, seed: int) -> np.ndarray:
    """The hidden robots (n, 7), drawn from the shipped prior."""
    return Prior(load_config("robustness").marginals).sample(n, np.random.default_rng(seed))


def truth_config(theta: np.ndarray, samples: int, seed: int, physics: str, gaits: list[int],
                 face_sensor: str = "imu") -> dict:
    """A campaign config of the robot ``theta``'s own trials: its fixed values pinned (a
    spread of 1e-9 of the value), its actuation factor and slope from its own normals, its
    faces named as the rig's robot names them (``face_sensor`` imu: hw_node reads them
    from the emulated board's IMU; docs/calibration.md, "Which face the robot senses")."""
    params = {p: {"mean": float(theta[j]), "std": 1e-9 * abs(float(theta[j]))}
              for j, p in enumerate(PARAMETER_NAMES[:3])}
    for p, (mu, sd) in (("actuation_factor", (3, 4)), ("slope", (5, 6))):
        params[p] = {"mean": float(theta[mu]), "std": max(float(theta[sd]), 1e-9)}
    return {"campaign": "truth", "samples": samples, "seed": seed, "physics": physics,
            "sampler": "random", "gaits": gaits, "parameters": params, "face_sensor": face_sensor}


def _hidden(theta: np.ndarray, seed: int) -> dict:
    return {**{h: float(v) for h, v in zip(HYPERPARAMETERS, theta, strict=True)}, "seed": seed}


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, text=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def experiment(d: Path, i: int, theta: np.ndarray, args) -> int:
    """Step 1 (see the module): the campaign's exit status."""
    robot = d / "robot.yaml"
    robot.write_text(yaml.safe_dump(_hidden(theta, args.seed + i)))
    sock, ns = str(d / "operator.sock"), f"/sim2sim{i}"
    em = subprocess.Popen([sys.executable, "-m", "tensegrity_hw.emulator", "--twin", "--physics",
                           args.physics, "--start-face", "TO-5", "--hidden-robot", str(robot),
                           "--operator-socket", sock], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    port = em.stdout.readline().strip() if em.stdout else ""
    procs = [em]
    try:
        procs.append(_start([sys.executable, "-m", "tensegrity_hw.hw_node", "--ros-args", "-r",
                             f"__ns:={ns}", "-p", f"port:={port}", "-p", "start_face:=TO-5"],
                            d / "hw_node.log"))
        procs.append(_start([sys.executable, "-m", "tensegrity_hw.sim_operator", "--ros-args",
                             "-r", f"__ns:={ns}", "-p", f"emulator_socket:={sock}"],
                            d / "sim_operator.log"))
        return subprocess.call([sys.executable, "-m", "tensegrity_eval.cli", "campaign",
                                "robustness", "--backend", "hw", "--namespace", ns,
                                "--operator", "topic", "--gaits", ",".join(map(str, args.gaits)),
                                "--samples", str(args.repeats), "--workers", "1",
                                "--no-progress", "--out", str(d / "experiment")])
    finally:
        for p in reversed(procs):
            _stop(p)


def true_rates(folder: Path) -> tuple[dict[int, tuple[int, int]], dict[int, tuple[int, int]]]:
    """Per gait of a truth campaign: (successes, counted trials), and (trials that stood
    on the start face, trials that stood or were infeasible)."""
    out: dict[int, list[int]] = {}
    for t in read_trials([folder]):
        row = out.setdefault(t.record.gait_id, [0, 0, 0])
        if t.record.outcome in (TrialOutcome.SUCCESS, TrialOutcome.FAILURE, TrialOutcome.TIMEOUT):
            row[0] += t.record.outcome == TrialOutcome.SUCCESS
            row[1] += 1
        elif t.record.outcome == TrialOutcome.INFEASIBLE:
            row[2] += 1
    return ({g: (s, n) for g, (s, n, _) in out.items()},
            {g: (n, n + i) for g, (_, n, i) in out.items()})


def bank_label(banks) -> str:
    """The name a calibration is kept under: its banks' folder names."""
    return "+".join(Path(b).name for b in banks)


def calibrate(d: Path, result: dict, args, library: GaitLibrary, banks=None) -> dict:
    """Step 3 (see the module) on ``banks`` (default ``--bank``) into
    ``result["calibrations"][bank_label(banks)]``, its files in ``d/calibration-LABEL``."""
    banks = list(banks or args.bank)
    label = bank_label(banks)
    old = {k: result.pop(k) for k in ("hyperparameters", "robustness", "trials", "refused", "bank")
           if k in result}  # a robot calibrated before calibrations were kept per bank
    cals = result.setdefault("calibrations", {})
    if old.get("bank"):
        cals.setdefault(bank_label(old["bank"]) + " (before e3819ea)", old)
    if "stands" not in result:  # a robot finished before the truth's stands were kept
        result["stands"] = {str(g): v for g, v in true_rates(d / "truth")[1].items()}
    try:
        cal = run_calibration([d / "experiment"], banks, d / f"calibration-{label}", library,
                              "current", settings=CalibrationSettings(draws=args.draws))
        cals[label] = {"hyperparameters": cal.hyperparameters, "robustness": cal.robustness,
                       "trials": cal.trials, "bank": [str(b) for b in banks],
                       "wall_s": cal.wall_s}
    except CalibrationError as e:  # e.g. a robot whose every trial was aborted
        cals[label] = {"refused": str(e), "bank": [str(b) for b in banks]}
    return result


def local_bank(d: Path, args) -> Path:
    """Where robot folder ``d`` keeps its local bank over its posterior on ``--bank``."""
    return d / f"local-{bank_label(args.bank)}"


def local_round(d: Path, i: int, result: dict, args, library: GaitLibrary) -> dict:
    """Step 4, the second round (see the module): a local bank over the posterior of the
    calibration on ``--bank`` -- its ``calibrated.yaml`` run as a campaign, ``--local``
    samples of every gait on ``--local-physics`` into ``d/local-LABEL`` (resumed if cut
    off) -- then the calibration on ``--bank`` and that bank together."""
    first = bank_label(args.bank)
    config = d / f"calibration-{first}" / "calibrated.yaml"
    if not config.exists():
        raise CalibrationError(f"{d.name}: no calibration on {first} to go local from")
    local = local_bank(d, args)
    if not (local / "results.csv").exists():
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, "-m", "tensegrity_eval.cli", "campaign",
                              "robustness", "--config", str(config), "--samples", str(args.local),
                              "--seed", str(args.seed + 1000 + i), "--physics", args.local_physics,
                              "--executor", "local", "--workers", str(args.workers),
                              "--no-progress", "--out", str(local)], stdout=subprocess.DEVNULL)
        if rc:
            raise CalibrationError(f"{d.name}: the local bank's campaign exited {rc}")
        result.setdefault("local_s", {})[first] = time.perf_counter() - t0
    return calibrate(d, result, args, library, [*args.bank, local])


def recalibrate(args) -> int:
    """Step 3 again, on ``--bank``, for every finished robot (the experiments and truths
    kept)."""
    library = GaitLibrary.load(default_library_path())
    failed = 0
    for p in sorted(Path(args.out).glob("robot*/robot.json")):
        result = json.loads(p.read_text())
        label = bank_label([*args.bank, local_bank(p.parent, args)] if args.local else args.bank)
        if args.missing and label in result.get("calibrations", {}):
            continue
        if args.local:
            try:
                result = local_round(p.parent, int(result["robot"]), result, args, library)
            except CalibrationError as e:
                print(f"{p.parent.name}: {e}", flush=True)
                failed += 1
                continue
        else:
            result = calibrate(p.parent, result, args, library)
        # another --recalibrate (another bank) may have written the file meanwhile: keep
        # its calibrations, replace this bank's only
        latest = json.loads(p.read_text())
        kept = latest.get("calibrations", {})
        result["calibrations"] = {**kept, **{k: v for k, v in result["calibrations"].items()
                                             if k == label or k not in kept}}
        p.write_text(json.dumps(result, indent=1))
        cal = result["calibrations"][label]
        print(f"{p.parent.name}: recalibrated on {label}"
              + (f"; refused: {cal['refused']}" if "refused" in cal else ""), flush=True)
    return 1 if failed else 0


def run(args) -> int:
    out = Path(args.out)
    library = GaitLibrary.load(default_library_path())
    others = [g.gait_id for g in library.gaits if g.gait_id not in set(args.gaits)]
    failed = 0
    for i, theta in enumerate(robots(args.robots, args.seed)):
        if args.only and i not in args.only:
            continue
        d = out / f"robot{i:02d}"
        if (d / "robot.json").exists():
            print(f"robot {i}: done before, not run again", flush=True)
            continue
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        rc = experiment(d, i, theta, args)
        t_exp = time.perf_counter() - t0
        cfg = d / "truth.yaml"
        cfg.write_text(yaml.safe_dump(truth_config(theta, args.truth, args.seed + i,
                                                   args.physics, others, args.face_sensor)))
        rc_truth = subprocess.call([sys.executable, "-m", "tensegrity_eval.cli", "campaign",
                                    "robustness", "--config", str(cfg), "--executor", "local",
                                    "--workers", str(args.workers), "--no-progress",
                                    "--out", str(d / "truth")], stdout=subprocess.DEVNULL)
        t_truth = time.perf_counter() - t0 - t_exp
        rates, stands = true_rates(d / "truth")
        result: dict = {"robot": i, "theta": theta.tolist(), "experiment_rc": rc,
                        "truth_rc": rc_truth, "experiment_s": t_exp, "truth_s": t_truth,
                        "truth": {str(g): v for g, v in rates.items()},
                        "stands": {str(g): v for g, v in stands.items()}}
        if not args.no_calibration:
            calibrate(d, result, args, library)
        if rc or rc_truth:
            failed += 1
            print(f"robot {i}: experiment rc {rc}, truth rc {rc_truth}: not finished, run the "
                  "same command again", flush=True)
            continue
        (d / "robot.json").write_text(json.dumps(result, indent=1))
        print(f"robot {i}: {t_exp:.0f} s experiment, {t_truth:.0f} s truth", flush=True)
    return 1 if failed else 0


def table(out: Path) -> str:
    """The summary of every finished robot under ``out``, per bank it was calibrated on
    (see the module)."""
    done = [json.loads(p.read_text()) for p in sorted(out.glob("robot*/robot.json"))]
    labels = sorted({k for r in done for k in r.get("calibrations", {})})
    lines = [f"{len(done)} robots finished"]
    for label in labels:
        lines += ["", f"### Calibrated on {label}", ""] + _bank_table(done, label)
    return "\n".join(lines)


def _bank_table(done: list[dict], label: str) -> list[str]:
    cals = [(r, r["calibrations"][label]) for r in done if label in r.get("calibrations", {})]
    used = [(r, c) for r, c in cals if "hyperparameters" in c]
    lines = [f"{len(used)} of {len(done)} robots calibrated ({len(cals) - len(used)} refused)", "",
             "| hyperparameter | 90 % coverage of the hidden truth | mean contraction |",
             "|---|---|---|"]
    for j, name in enumerate(HYPERPARAMETERS):
        hits = [c["hyperparameters"][j]["low"] <= r["theta"][j] <= c["hyperparameters"][j]["high"]
                for r, c in used]
        contraction = np.mean([c["hyperparameters"][j]["contraction"] for _, c in used])
        lines.append(f"| {name} | {np.mean(hits):.2f} ({sum(hits)} of {len(hits)}) | {contraction:.2f} |")
    err, err0, cov, near, st, st0 = [], [], [], [], [], []
    per_robot: dict[int, list[float]] = {}
    for r, c in used:
        for row in c["robustness"]:
            t = r["truth"].get(str(row["gait_id"]))
            if t and t[1]:
                true = t[0] / t[1]
                err.append(abs(row["mean"] - true))
                per_robot.setdefault(r["robot"], []).append(err[-1])
                err0.append(abs(row["prior_mean"] - true))
                cov.append(row["low"] <= true <= row["high"])
                near.append(row["low"] - 0.01 <= true <= row["high"] + 0.01)  # a true 0 or 1
            t = r.get("stands", {}).get(str(row["gait_id"]))
            if t and t[1] and "stands" in row:
                st.append(abs(row["stands"] - t[0] / t[1]))
                st0.append(abs(row["prior_stands"] - t[0] / t[1]))
    if err:
        lines += ["", f"gaits not run ({len(err)} robot-gait pairs with a counted truth trial): "
                  f"calibrated robustness mean absolute error {100 * np.mean(err):.1f} pp, the "
                  f"prior's {100 * np.mean(err0):.1f} pp ({np.mean(err) / np.mean(err0):.2f} x); "
                  f"its 90 % interval holds the true rate {np.mean(cov):.2f} of the time, "
                  f"{np.mean(near):.2f} within 1 pp",
                  "", "per robot (its gaits not run): " + ", ".join(
                      f"robot {i} {100 * np.mean(e):.1f} pp" for i, e in sorted(per_robot.items()))]
    if st:
        lines += ["", f"standing on the start face, gaits not run ({len(st)} pairs): calibrated "
                  f"share mean absolute error {100 * np.mean(st):.1f} pp, the prior's "
                  f"{100 * np.mean(st0):.1f} pp"]
    return lines


def at_truth(args) -> str:
    """The surrogates' robustness at each finished robot's true theta, per bank of
    ``--bank``, beside its true rates (the truth campaign's, or the experiment's own for
    the gaits it ran): how far the bank's surrogates are from the robot where it is,
    whatever the inference does; and the range of the surrogates' bootstrap replicates
    there (their error term, docs/calibration.md)."""
    from tensegrity_eval.calibration.inference import Model
    from tensegrity_eval.calibration.observations import bank_from_trials, experiment_from_trials

    library = GaitLibrary.load(default_library_path())
    prior = Prior(load_config("robustness").marginals)
    models = {bank_label([b]): Model(bank_from_trials(read_trials([b]), library), prior)
              for b in args.bank}
    gaits = [g.gait_id for g in library.gaits]
    errors: dict[str, list[float]] = {}
    spans: dict[str, list[bool]] = {}
    lines = ["| robot | gait | true rate (trials) | "
             + " | ".join(f"{k} surrogate (its replicates' range)" for k in models) + " |",
             "|---|---|---|" + "---|" * len(models)]
    for p in sorted(Path(args.out).glob("robot*/robot.json")):
        r = json.loads(p.read_text())
        theta = np.array(r["theta"])[None, :]
        rates = {k: dict(zip(gaits, m.rates_of(theta, gaits)[0][0], strict=True))
                 for k, m in models.items()}
        reps = {k: np.array([rep.rates_of(theta, gaits)[0][0] for rep in m.replicates()])
                for k, m in models.items()}
        own = experiment_from_trials(read_trials([p.parent / "experiment"]), library)[0].counts()
        for j, g in enumerate(gaits):
            t = r["truth"].get(str(g))
            if t and t[1]:
                true, n = t[0] / t[1], t[1]
            elif g in own and sum(v for c, v in own[g].items() if c != "infeasible"):
                n = sum(v for c, v in own[g].items() if c != "infeasible")
                true = own[g].get("success", 0) / n
            else:
                continue
            lines.append(f"| {r['robot']} | {g} | {true:.2f} ({n}) | " + " | ".join(
                f"{rates[k][g]:.2f} ({reps[k][:, j].min():.2f}-{reps[k][:, j].max():.2f})"
                for k in models) + " |")
            for k in models:
                errors.setdefault(k, []).append(abs(rates[k][g] - true))
                spans.setdefault(k, []).append(
                    reps[k][:, j].min() - 0.01 <= true <= reps[k][:, j].max() + 0.01)
    lines += [""] + [f"{k}: mean absolute error at the true theta {np.mean(e):.3f} over "
                     f"{len(e)} (robot, gait) cells; the replicates' range holds the true rate "
                     f"(within 1 pp) in {np.mean(spans[k]):.2f} of them" for k, e in errors.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.sim2sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bank", nargs="+", help="twin bank campaign folder(s)")
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--only", type=int, nargs="+", metavar="I",
                    help="run only these of the --robots robots (the others keep their draws)")
    ap.add_argument("--gaits", type=int, nargs="+", default=[1, 4, 10])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--truth", type=int, default=200, help="truth samples per gait not run")
    ap.add_argument("--face-sensor", choices=("imu", "contact"), default="imu",
                    help="how the truth names faces: imu, as the rig's robot (hw_node) does; "
                         "the bank must name them the same way (its campaign's face_sensor). "
                         "Robots run before the option had contact")
    ap.add_argument("--physics", default="mujoco", help="the hidden robot's engine")
    ap.add_argument("--draws", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=3500)
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--out", default="out/sim2sim")
    ap.add_argument("--table", metavar="OUT", help="print the summary of OUT and exit")
    ap.add_argument("--no-calibration", action="store_true",
                    help="run the experiments and truths only (calibrate later: --recalibrate)")
    ap.add_argument("--recalibrate", action="store_true",
                    help="calibrate every finished robot of --out again on --bank")
    ap.add_argument("--missing", action="store_true",
                    help="with --recalibrate: only the robots not yet calibrated on --bank "
                         "(or its second round)")
    ap.add_argument("--local", type=int, default=0, metavar="N",
                    help="with --recalibrate: the second round -- a local bank of N samples "
                         "per gait over each robot's posterior on --bank, then the "
                         "calibration on both")
    ap.add_argument("--local-physics", default="pybullet",
                    help="the local bank's engine (that of --bank)")
    ap.add_argument("--at-truth", action="store_true",
                    help="print each --bank's surrogate robustness at every finished robot's "
                         "true theta beside its true rates, and exit")
    args = ap.parse_args(argv)
    if args.table:
        print(table(Path(args.table)))
        return 0
    if not args.bank and not args.no_calibration:
        ap.error("--bank is required (a twin campaign covering the prior)")
    if args.at_truth:
        print(at_truth(args))
        return 0
    return recalibrate(args) if args.recalibrate else run(args)


if __name__ == "__main__":
    sys.exit(main())
