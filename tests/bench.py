"""Benchmarks (``make bench``). Speed targets live here, never in the test suite.

``python -m tests.bench [sim|campaign|profile|all] [--samples N]``

sim_rtf: simulated seconds per wall second of the full twin (payload box on 24 ropes,
24 tendons, node-ground contacts) running a standard 12 s gait at design parameters:
A1 -> 256 mm, A4, A6 -> 156 mm for 6 s (the robot tips from TC-6 onto TO-11), then
all actuators back to 200 mm for 6 s. One process, one core. Median of 3 runs, at the
twin's default (converged) time step and at the old 4 ms in the same run, interleaved,
so machine speed cancels in their ratio; plus the per-step profile.

profile: the shares of a trial's wall per part (stepping, state reads, the executor's
looks and settle checks, resets and placement, logging, ROS) for each engine on the
local and graph executors, from py-spy (:mod:`tests.trial_profile`).
"""
from __future__ import annotations

import math
import os
import statistics
import sys
import time

from tensegrity_msgs_py.robot import ACTUATOR_NAMES
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics

GAIT = {"A1": 0.256, "A4": 0.156, "A6": 0.156}


def standard_gait_rtf(repeats: int = 3, time_step: float | None = None,
                      physics: str = "pybullet") -> tuple[float, float, str]:
    from tensegrity_sim.twin import make_twin

    rtfs = []
    face = ""
    config = SimConfig(payload_mode="body", physics=physics)
    if time_step is not None:
        config = config.with_values({"time_step": time_step})
    for _ in range(repeats):
        with make_twin(config) as sim:
            sim.settle(10.0)
            t_sim0, t0 = sim.time, time.perf_counter()
            sim.set_targets(GAIT)
            sim.run(6.0)
            face = sim.observe().face
            sim.set_targets({n: 0.2 for n in ACTUATOR_NAMES})
            sim.run(6.0)
            rtfs.append((sim.time - t_sim0) / (time.perf_counter() - t0))
    return statistics.median(rtfs), config.time_step, face


_BASELINE_GAIT = r"""
import sys, time
sys.path[:0] = [ROOT + "/src/tensegrity_sim", ROOT + "/src/tensegrity_msgs_py"]
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics
from tensegrity_msgs_py.robot import ACTUATOR_NAMES
with TensegrityPhysics(SimConfig(time_step=DT)) as sim:
    sim.settle(10.0)
    t, t0 = time.perf_counter(), sim.time
    sim.set_targets({"A1": 0.256, "A4": 0.156, "A6": 0.156}); sim.run(6.0)
    sim.set_targets({n: 0.2 for n in ACTUATOR_NAMES}); sim.run(6.0)
    print((sim.time - t0) / (time.perf_counter() - t))
"""


def baseline_comparison(baseline: str, steps=(0.004, 0.002, 0.001), repeats: int = 3) -> dict:
    """sim_rtf of the standard gait for another checkout at 4 ms (e.g. a ``git worktree``
    of an older commit) and this one at ``steps``, interleaved, one core, in subprocesses;
    medians {label: rtf}."""
    import subprocess

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    runs: dict[str, list[float]] = {}
    cases = [(f"{baseline} 4 ms", baseline, 0.004)] + [(f"this checkout {dt * 1e3:g} ms", here, dt)
                                                       for dt in steps]
    for _ in range(repeats):
        for label, root, dt in cases:
            code = _BASELINE_GAIT.replace("ROOT", repr(root)).replace("DT", repr(dt))
            out = subprocess.run(["taskset", "-c", "0", sys.executable, "-c", code],
                                 capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""})
            runs.setdefault(label, []).append(float(out.stdout.split()[-1]))
    return {k: statistics.median(v) for k, v in runs.items()}


def step_profile(seconds: float = 4.0) -> dict[str, float]:
    """Mean wall time per physics step of each part of TensegrityPhysics.step [us], over
    the tipping part of the standard gait (contacts changing, cables loaded)."""
    import pybullet as pb

    parts = {"cable forces": 0.0, "apply forces": 0.0, "servo": 0.0, "stepSimulation": 0.0,
             "read state": 0.0}
    with TensegrityPhysics(SimConfig()) as sim:
        sim.settle(10.0)
        sim.set_targets(GAIT)
        n = round(seconds / sim.config.time_step)
        clock = time.perf_counter
        for _ in range(n):
            t0 = clock()
            F, bf, bt, _ = sim._cable_forces()
            t1 = clock()
            sim._apply(F, bf, bt)
            t2 = clock()
            sim._drive()
            t3 = clock()
            pb.stepSimulation(physicsClientId=sim._client)
            sim._steps += 1
            sim.time += sim.config.time_step
            t4 = clock()
            sim._read_state()
            t5 = clock()
            for k, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
                parts[k] += dt
    return {k: v / n * 1e6 for k, v in parts.items()}


def _engine_run(engine: str, samples: int, workers: int, out: str,
                physics: str = "pybullet") -> tuple[float, float, bytes]:
    """(wall s, total sim s of the trials, results.csv bytes) of one robustness campaign."""
    from pathlib import Path

    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.runtime.executors import run_executor
    from tensegrity_eval.runtime.graph import run_campaign

    config = load_config("robustness", overrides={"samples": samples, "workers": workers,
                                                  "physics": physics})
    summary: list = []
    t0 = time.perf_counter()
    outcomes, _ = (run_campaign(config, out, progress=False, summary=summary)
                   if engine == "graph" else
                   run_executor(config, out, engine, progress=False, summary=summary))
    wall = time.perf_counter() - t0
    if not summary or not summary[0].complete:
        raise SystemExit(f"make bench: the {engine} campaign did not run every trial: "
                         f"{summary[0].text() if summary else 'no summary'}")
    return wall, sum(o.record.sim_duration for o in outcomes), (Path(out) / "results.csv").read_bytes()


def _baseline_campaign(baseline: str, samples: int, out: str) -> float:
    """Wall time of ``make run``'s campaign of another checkout (a worktree of an older
    commit), run here and now with this venv."""
    import subprocess

    src = os.path.join(baseline, "src")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        os.path.join(src, p) for p in ("tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw",
                                       "tensegrity_eval")))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "campaign", "robustness",
                    "--samples", str(samples), "--no-progress", "--out", out], env=env,
                   cwd=baseline, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def reset_share(samples: int, reuse: bool) -> tuple[float, float, int]:
    """(wall s in resets, wall s of the trials, placements reused) of the robustness
    campaign's trials on one in-process twin, in the order a worker gets them; ``reuse``
    False: every reset lowers and settles the robot in place (reset, settle), as
    ``place`` did before settled placements were kept."""
    import tempfile
    from pathlib import Path

    from tensegrity_eval.trial.backend import BackendError, TwinBackend
    from tensegrity_eval.campaigns.plans import dispatch_order
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.analyses import plan
    from tensegrity_eval.campaigns.campaign import run_campaign_trial
    from tensegrity_eval.runtime.pool import twin as _twin

    config = load_config("robustness", overrides={"samples": samples, "workers": 1})
    spent = [0.0]

    class Timed(TwinBackend):
        def reset(self) -> str:
            t0 = time.perf_counter()
            try:
                if reuse:
                    return super().reset()
                ph = self.physics  # the placement before placements were kept
                face = ph.config.start_face
                ph.reset(face)
                settled = ph.settle(10.0)
                ph.mark_origin()
                self._emit()
                if not settled or ph.observe().face != face:
                    raise BackendError(f"reset: placed on {face} but did not stay")
                return f"placed on {face}"
            finally:
                spent[0] += time.perf_counter() - t0

    twin = _twin()
    backend = Timed(twin)
    reused0 = twin.placements_reused
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        for spec in dispatch_order(plan(config)):
            run_campaign_trial(spec, backend, config, Path(d), executor="local")
    return spent[0], time.perf_counter() - t0, twin.placements_reused - reused0


def campaign_benchmark(samples: int, baseline: str | None = None,
                       keep: str | None = None) -> dict[str, float]:
    """The robustness campaign through the ROS graph (lock-step, 2 sim workers), the same
    trials in-process on 2 and on 1 worker processes, all in one run (so the ratios are
    of one machine at one time); asserts that they give the same results.csv."""
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        tmp = keep or scratch  # --keep DIR: the campaigns' outputs (reports, trial logs) stay
        g_wall, g_sim, g_csv = _engine_run("graph", samples, 2, os.path.join(tmp, "graph"))
        l2_wall, l_sim, l2_csv = _engine_run("local", samples, 2, os.path.join(tmp, "local2"))
        l1_wall, _, l1_csv = _engine_run("local", samples, 1, os.path.join(tmp, "local1"))
        if not g_csv == l2_csv == l1_csv:
            raise SystemExit("make bench: the engines disagree: results.csv differs between "
                             "the graph and in-process runs (determinism is broken)")
        m2_wall, _, _ = _engine_run("local", samples, 2, os.path.join(tmp, "mujoco2"),
                                    physics="mujoco")
        out = {"campaign_wall_s": g_wall, "ros_overhead": g_wall / l2_wall,
               "campaign_wall_pybullet": l2_wall, "campaign_wall_mujoco": m2_wall,
               "scaling_1_to_2": l1_wall / l2_wall, "trial_sim_rtf": l_sim / l1_wall,
               "graph_sim_rtf_per_worker": g_sim / (2 * g_wall)}
        for label, reuse in (("before", False), ("after", True)):
            spent, total, reused = reset_share(max(2, samples // 10), reuse)
            out[f"reset_share_{label}"] = spent / total
            out[f"trials_wall_{label}"] = total
            out[f"reset_reused_{label}"] = reused
        if baseline:
            out["baseline_wall_s"] = _baseline_campaign(baseline, samples,
                                                        os.path.join(tmp, "baseline"))
    return out


def cpu_counts(samples: int) -> list[str]:
    """Wall and CPU (user + system) of the robustness campaign through the graph (2
    lock-stepped sim workers) and in process (2 workers), per engine: the eval process's
    own CPU and its children's (the sim nodes or the worker processes), so a graph that
    is CPU-bound shows as one whose CPU fills its cores (a baseline: the same command with
    the other checkout's packages on PYTHONPATH)."""
    import resource
    import tempfile

    def cpu(r) -> float:
        return r.ru_utime + r.ru_stime

    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for physics in ("pybullet", "mujoco"):
            for engine in ("graph", "local"):
                s0 = resource.getrusage(resource.RUSAGE_SELF)
                c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                wall, _, _ = _engine_run(engine, samples, 2, os.path.join(tmp, f"{engine}-{physics}"),
                                         physics=physics)
                s1 = resource.getrusage(resource.RUSAGE_SELF)
                c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                own, children = cpu(s1) - cpu(s0), cpu(c1) - cpu(c0)
                lines.append(f"cpu {engine} {physics}: wall {wall:.1f} s, cpu {own:.1f} s here + "
                             f"{children:.1f} s in its processes = "
                             f"{(own + children) / (2 * wall):.0%} of 2 cores")
                print(lines[-1], flush=True)
    return lines


def calibrate_benchmark() -> str:
    """The time of one calibration once the bank exists (issue 35's goal: <= 60 s on one
    core for 30 trials): a planted bank of 6 gaits x 1500 trials (tests/planted.py), 3 gaits
    x 10 repeats of a hidden robot, the default settings (20000 draws of theta, 256 points)."""
    import numpy as np

    from tensegrity_eval.calibration.bank import Bank, Proposal
    from tensegrity_eval.calibration.inference import Model, calibrate, calibrated_robustness
    from tensegrity_eval.calibration.model import Prior

    from tests.planted import GAITS, MARGINALS, experiment, planted

    rng = np.random.default_rng(35)
    bank = Bank.synthetic(Proposal.covering(MARGINALS), list(GAITS), 1500, planted, rng)
    model = Model(bank, Prior(MARGINALS))
    t0 = time.perf_counter()
    for g in GAITS:
        model.surrogate(g)
    t_fit = time.perf_counter() - t0
    truth = Prior(MARGINALS).sample(1, rng)[0]
    t1 = time.perf_counter()
    post = calibrate(model, experiment(truth, 10, rng))
    t_post = time.perf_counter() - t1
    t2 = time.perf_counter()
    for rep in model.replicates():
        for g in GAITS:
            rep.surrogate(g)
    t_rep = time.perf_counter() - t2
    calibrated_robustness(model, post)
    t_all = time.perf_counter() - t0
    return (f"calibrate_s: {t_all:.1f}  (one core; 30 trials of 3 gaits, a planted bank of 6 "
            f"gaits x 1500 trials: surrogates {t_fit:.1f} s, posterior {t_post:.1f} s "
            f"(20000 draws, effective {post.ess:.0f}), {model.settings.replicates} bootstrap "
            f"replicates {t_rep:.1f} s, every gait's robustness the rest; goal <= 60 s, "
            "issue 35)")


def log_write_cost(physics: str, looks: int = 200, repeats: int = 7) -> dict[str, float]:
    """What one look of an in-process trial costs its log [ms]: the emit (the look's
    messages built, encoded and written) and its share of the commit (the typed forms
    and /tf derived from each robot state), on a placed twin of ``physics``; the least of
    ``repeats`` runs of ``looks`` looks (the least is the one the machine's other load
    disturbed least)."""
    import tempfile

    from tensegrity_eval.logs.mcaplog import TrialLog
    from tensegrity_eval.logs.ros2msg import typestore
    from tensegrity_eval.runtime.pool import twin
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_msgs_py import interfaces as I

    typestore()  # loaded once per process: not a look's cost
    ph = twin(physics)
    ph.place(ph.config.start_face, 10.0)
    backend = TwinBackend(ph)
    best = {"emit": math.inf, "commit": math.inf}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            with TrialLog(os.path.join(tmp, f"g01-s{k:03d}.mcap")) as log:
                backend.begin_log(log.write)
                t0 = time.perf_counter()
                for _ in range(looks):
                    ph.time += ph.dt  # a new stamp per look, the state as it is
                    backend._emit()
                t1 = time.perf_counter()
                log.commit(I.TrialRecord("bench", f"g01-s{k:03d}", 1, "TC-6", "TO-11", "TC-6",
                                         {}, 0, "failure"))
                t2 = time.perf_counter()
                backend.end_log()
            best["emit"] = min(best["emit"], (t1 - t0) / looks * 1e3)
            best["commit"] = min(best["commit"], (t2 - t1) / looks * 1e3)
    return best


def log_read_benchmark(samples: int = 10, directory: str | None = None,
                       repeats: int = 3) -> str:
    """A campaign's trial logs read cold (every log validated) and warm (unchanged logs
    answered from the folder's index, tensegrity_eval.logs.index), interleaved
    ``repeats`` times, in CPU seconds: what a resume, a report or a calibration's bank read
    costs. ``directory``: a campaign folder to read (default: a MuJoCo campaign of
    ``samples`` samples run here first)."""
    import tempfile
    from pathlib import Path

    from tensegrity_eval.campaigns.campaign import load_outcomes
    from tensegrity_eval.logs.index import INDEX_NAME

    with tempfile.TemporaryDirectory() as tmp:
        if directory is None:
            directory = os.path.join(tmp, "campaign")
            _engine_run("local", samples, 2, directory, "mujoco")
        trials = Path(directory) / "trials"
        cold, warm, n = [], [], 0
        for _ in range(repeats):
            (trials / INDEX_NAME).unlink(missing_ok=True)
            for into in (cold, warm):
                t0 = time.process_time()
                n = len(load_outcomes(trials))
                into.append(time.process_time() - t0)
    c, w = statistics.median(cold), statistics.median(warm)
    return (f"log_read_ms_per_log: cold {1e3 * c / n:.2f}, warm {1e3 * w / n:.3f}  ({n} logs, "
            f"CPU, median of {repeats} interleaved; {c / w:.0f} x: a resume, report or "
            "calibration reads again only the logs changed since the folder's index)")


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="make bench")
    ap.add_argument("which", nargs="?", default="all",
                    choices=("sim", "campaign", "cpu", "profile", "calibrate", "all"))
    ap.add_argument("--samples", type=int, default=50, help="campaign samples (default 50)")
    ap.add_argument("--keep", help="campaign: keep the runs' outputs in this directory")
    ap.add_argument("--baseline", help="another checkout (e.g. a git worktree of an older "
                                       "commit) whose twin (sim) or campaign (campaign) to "
                                       "time against this one, in the same run")
    args = ap.parse_args(argv)
    if args.baseline and args.which == "sim":
        res = baseline_comparison(args.baseline)
        ref = next(iter(res.values()))
        for label, rtf in res.items():
            print(f"sim_rtf {label}: {rtf:.1f} ({rtf / ref:.2f} x the baseline)")
        return 0
    cores = len(os.sched_getaffinity(0))
    if args.which == "cpu":
        cpu_counts(args.samples)
        return 0
    if args.which in ("sim", "all"):
        pid = os.fork()
        if pid == 0:  # the twin alone on one core, in a child so the parent keeps both
            try:
                os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
            except (AttributeError, OSError):
                pass
            runs: dict[float, list[float]] = {}
            faces = {}
            chosen = SimConfig().time_step
            for _ in range(3):  # interleaved, so a change of machine speed hits both
                for dt in dict.fromkeys((chosen, 0.004)):
                    rtf, _, faces[dt] = standard_gait_rtf(1, dt)
                    runs.setdefault(dt, []).append(rtf)
            for dt, rtfs in runs.items():
                what = ("converged default" + (", the same as the old 4 ms" if dt == 0.004 else "")
                        if dt == chosen else "old default")
                print(f"sim_rtf: {statistics.median(rtfs):.1f}  (one core; time step "
                      f"{dt * 1e3:g} ms, {what}; full model: payload body, 48 ropes, contacts; "
                      f"face after actuation {faces[dt]})", flush=True)
            # both engines at their converged steps, interleaved: sim_rtf <engine>: X
            engines: dict[str, list[float]] = {}
            eface: dict[str, str] = {}
            for _ in range(3):
                for physics in ("pybullet", "mujoco"):
                    rtf, _, eface[physics] = standard_gait_rtf(1, None, physics)
                    engines.setdefault(physics, []).append(rtf)
            ref = statistics.median(engines["pybullet"])
            for physics, rtfs in engines.items():
                c = SimConfig(physics=physics)
                print(f"sim_rtf {physics}: {statistics.median(rtfs):.1f}  (one core; its "
                      f"converged step {c.step_size * 1e3:g} ms; "
                      f"{statistics.median(rtfs) / ref:.2f} x pybullet in the same run, goal "
                      f"for mujoco >= 3; face after actuation {eface[physics]})", flush=True)
            prof = step_profile()
            total = sum(prof.values())
            print("step_profile_us: " + ", ".join(f"{k} {v:.1f}" for k, v in prof.items())
                  + f"; total {total:.1f} us per step at {chosen * 1e3:g} ms", flush=True)
            os._exit(0)
        os.waitpid(pid, 0)
    if args.which in ("campaign", "all"):
        r = campaign_benchmark(args.samples, args.baseline, args.keep)
        from tensegrity_eval.trial.gait import GaitLibrary, default_library_path

        n_gaits = len(GaitLibrary.load(default_library_path()).gaits)
        n = n_gaits * args.samples
        print(f"campaign_wall_s: {r['campaign_wall_s']:.0f}  ({n} trials, {n_gaits} gaits x "
              f"{args.samples} samples, 2 lock-stepped sim workers through the ROS graph, "
              f"{cores} cores)")
        print(f"ros_overhead: {r['ros_overhead']:.2f}  (graph wall / in-process wall of the same "
              f"trials on 2 processes, same run; goal <= 1.10, issue 37)")
        print(f"scaling_1_to_2_workers: {r['scaling_1_to_2']:.2f}  (in-process wall on 1 worker "
              f"/ on 2; goal >= 1.8 -- {cores} cores)")
        print(f"trial_sim_rtf: {r['trial_sim_rtf']:.1f}  (sim s of the trials per wall s, one "
              f"in-process worker: the twin plus the executor, resets included; compare "
              f"sim_rtf above, goal >= 0.8 x it, issue 37); graph: "
              f"{r['graph_sim_rtf_per_worker']:.1f} per worker")
        print(f"reset_share: {r['reset_share_before']:.2f} of a trial's wall before (every "
              f"reset lowers and settles the robot), {r['reset_share_after']:.2f} after "
              f"(settled placements reused: {r['reset_reused_after']} of "
              f"{18 * max(2, args.samples // 10)} resets; one in-process twin, same run); "
              f"those trials' wall {r['trials_wall_before']:.1f} s before, "
              f"{r['trials_wall_after']:.1f} s after "
              f"({r['trials_wall_before'] / r['trials_wall_after']:.2f} x faster)")
        print(f"campaign_wall pybullet: {r['campaign_wall_pybullet']:.0f} s, campaign_wall "
              f"mujoco: {r['campaign_wall_mujoco']:.0f} s  (the same campaign in-process on 2 "
              f"workers, same run; mujoco / pybullet = "
              f"{r['campaign_wall_mujoco'] / r['campaign_wall_pybullet']:.2f}, goal <= 0.40, issue 37)")
        print("determinism: results.csv identical on the graph (2 workers) and in-process "
              "(1 and 2 workers)")
        for physics in ("pybullet", "mujoco"):
            c = log_write_cost(physics)
            print(f"log_write_ms_per_look {physics}: {c['emit'] + c['commit']:.3f}  (emit "
                  f"{c['emit']:.3f}, its share of the commit {c['commit']:.3f}; in-process, "
                  "least of 7 x 200 looks)", flush=True)
        if "baseline_wall_s" in r:
            print(f"make_run_wall_s: {r['campaign_wall_s']:.0f} vs {r['baseline_wall_s']:.0f} for "
                  f"{args.baseline} ({r['campaign_wall_s'] / r['baseline_wall_s']:.2f} x; goal "
                  f"<= 0.33)")
    if args.which in ("calibrate", "all"):
        pid = os.fork()
        if pid == 0:  # one calibration on one core
            try:
                os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
            except (AttributeError, OSError):
                pass
            from threadpoolctl import threadpool_limits

            with threadpool_limits(1):  # one core: OpenBLAS's second thread would only contend
                print(calibrate_benchmark(), flush=True)
            os._exit(0)
        os.waitpid(pid, 0)
        print(log_read_benchmark(), flush=True)  # reading the bank, the rest of a calibration
    if args.which in ("profile", "all"):  # where a trial's time goes, per engine and executor
        from tests.trial_profile import main as profile_main

        profile_main(["--samples", str(max(1, min(args.samples, 3)))])
    return 0


if __name__ == "__main__":
    sys.exit(main())
