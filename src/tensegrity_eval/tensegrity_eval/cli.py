"""``tensegrity-eval``: the evaluation command line.

Sub-commands:

* ``campaign {sensitivity,robustness}`` -- run a campaign through the ROS graph (or, with
  ``--engine local|dask``, on in-process twins: the same trials), log every trial to
  MCAP, write the report (docs/campaign.md);
* ``report DIR`` -- rebuild every table and figure from a campaign's MCAP logs (each log
  validated; bad ones are moved to trials/corrupt/);
* ``compare EXPERIMENT SIMULATION`` -- hardware vs twin success rates (Fisher test);
* ``replay FILE`` -- republish a trial's messages with their timing;
* ``render FILE --out trial.gif`` -- draw a trial from its log alone (robot in 3-D,
  touching face, actuator lengths over time);
* ``plan`` / ``plan-model`` / ``navigate`` / ``navigate-study`` -- long-distance rolling
  (docs/navigation.md);
* ``gaits list`` / ``gaits search`` -- the gait library, and its search in the twin;
* ``study`` -- the robustness campaign of the study set through the ROS graph, the
  paper's findings F1-F3 tested with statistics, robustness vs uncertainty magnitude,
  Sobol' indices vs the tornado ranking, and the samples a user needs (docs/study/);
* ``convergence`` -- time-step convergence of trial outcomes (docs/simulation.md);
* ``smoke`` -- a short run of the embedded PyBullet twin: settle on a start face at
  design parameters, extend/shorten some actuators, return them to 200 mm, and print
  which face the robot rests on after each phase and how far the centroid travelled.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import ACTUATOR_NAMES, robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE

from . import seeds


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
    from tensegrity_sim.engine import make_twin

    try:
        config = SimConfig().with_values({"start_face": args.face,
                                          "payload_mode": args.payload,
                                          "physics": args.physics})
        targets = _parse_actuation(args.actuation)
        ActuatorCommand.create(list(targets), list(targets.values()))
    except (SimConfigError, InterfaceError, CliError) as e:
        print(f"tensegrity-eval smoke: {e}", file=sys.stderr)
        return 2
    rows = []
    wall0 = time.perf_counter()
    with make_twin(config) as sim:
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
    print(f"Tensegrity twin smoke run ({args.physics}, start {args.face}, payload "
          f"{args.payload}, design parameters)")
    print(f"{'phase':<44} {'face':>6} {'settled':>8} {'travel [cm]':>12} {'t_sim [s]':>10}")
    for label, obs, ok in rows:
        print(f"{label:<44} {obs.face:>6} {str(ok):>8} {obs.travel * 100:>12.2f} {obs.time:>10.2f}")
    print(f"simulated {sim_time:.1f} s in {wall:.1f} s wall ({sim_time / wall:.1f}x real time)")
    return 0


def cmd_gaits_list(args) -> int:
    from .gait import (GaitError, GaitLibrary, default_library_path, directional_table,
                       library_table)

    try:
        path = args.library or default_library_path(
            "directional_gaits.json" if args.directional else "gaits.json")
        lib = GaitLibrary.load(path)
    except GaitError as e:
        print(f"tensegrity-eval gaits list: {e}", file=sys.stderr)
        return 2
    print(directional_table(lib) if args.directional else library_table(lib))
    prov = lib.provenance
    if prov:
        print(f"\nsearched with seed {prov.get('settings', {}).get('seed', prov.get('seed'))}, "
              f"code {prov.get('code_version')}, {prov.get('total_wall_s')} s wall, "
              f"{prov.get('trials', '?')} trials")
    return 0


def cmd_gaits_search(args) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from .engines import EngineError
    from .gait import default_library_path
    from .search import SearchError, SearchSettings, log_csv, rung_summary, run_search

    s = SearchSettings()
    try:
        s = replace(s, seed=args.seed, eval_seed=args.seed + 1, workers=args.workers,
                    engine=args.engine, scheduler=args.scheduler, screen=args.screen,
                    physics=args.physics,
                    samples=args.samples, eval_samples=args.eval_samples,
                    rungs=tuple(int(x) for x in args.rungs.split(",")) if args.rungs
                    else tuple(sorted({max(1, args.samples // 8), max(1, args.samples // 3),
                                       args.samples})),
                    start_faces=tuple(args.start.split(",")),
                    counts=tuple(int(x) for x in args.counts.split(","))).validated()
    except (SearchError, ValueError) as e:
        print(f"tensegrity-eval gaits search: {e}", file=sys.stderr)
        return 2
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tqdm(desc="gait search", unit="trial", dynamic_ncols=True, mininterval=1.0) as bar:
        def say(msg):
            bar.write(msg)
        try:
            res = run_search(s, progress=say, bar=bar)
        except (SearchError, EngineError) as e:
            print(f"tensegrity-eval gaits search: {e}", file=sys.stderr)
            return 1
    if res.study is not None:
        res.study.save(out / "gaits.json")
    else:
        print("no study set: the search did not cover TC-6 and TO-5 with 3, 4 and 5 actuators",
              file=sys.stderr)
    res.directional.save(out / "directional_gaits.json")
    (out / "search_log.csv").write_text(log_csv(res.log))
    print(rung_summary(res.log))
    print(f"wrote {len(res.directional.gaits)} directional gaits"
          f"{'' if res.study is None else ' and the 18-gait study set'} and the search log to "
          f"{out} in {time.perf_counter() - t0:.0f} s "
          f"({res.directional.provenance['trials']} trials on {s.workers} workers); install "
          f"with: cp {out}/*gaits.json {default_library_path().parent}/")
    return 0


def _gait_list(text: str | None) -> list[int] | None:
    if text is None:
        return None
    if not text.strip():
        raise CliError("--gaits is empty: give gait ids like 1,2,10 (or leave it out for all)")
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--gaits {text!r}: give gait ids like 1,2,10") from None


def cmd_campaign(args) -> int:
    from .campaign import CampaignConfigError, load_config
    from .study import BOTH

    engines = BOTH if args.physics == "both" else (args.physics,)
    try:
        configs = [load_config(args.analysis, args.config,
                               {"gaits": _gait_list(args.gaits),
                                **{k: getattr(args, k) for k in CAMPAIGN_FLAGS},
                                "physics": e}) for e in engines]
    except (CampaignConfigError, CliError) as e:
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 2
    if args.scheduler and args.engine != "dask":
        print("tensegrity-eval campaign: --scheduler needs --engine dask", file=sys.stderr)
        return 2
    if args.namespace and args.engine != "graph":
        print("tensegrity-eval campaign: --namespace needs --engine graph", file=sys.stderr)
        return 2
    if len(engines) > 1 and (args.namespace or configs[0].backend != "sim"):
        print("tensegrity-eval campaign: --physics both runs the twin on each engine: not "
              "with --namespace or the hw backend", file=sys.stderr)
        return 2
    out = args.out or f"out/{configs[0].campaign}"
    if len(engines) == 1:
        return _campaign(args, configs[0], out)
    from pathlib import Path

    from .crossengine import CrossEngineError, holds_table, write

    codes = [_campaign(args, c, str(Path(out) / c.physics)) for c in configs]
    if any(codes):
        print("tensegrity-eval campaign: not compared across engines: a campaign did not "
              "finish (run the same command again to resume)", file=sys.stderr)
        return max(codes)
    if configs[0].analysis != "robustness":
        return 0
    from . import code_version

    try:
        md, _csv, rows = write(Path(out) / engines[0], Path(out) / engines[1], out,
                               f"Produced by `tensegrity-eval campaign {args.analysis} "
                               f"--physics both --out {out}` at commit {code_version()}.")
    except CrossEngineError as e:
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 1
    print(f"\nwhether each gait's robustness holds on both engines ({' and '.join(engines)}):")
    print(holds_table(rows, *engines))
    print(f"report: {md}")
    return 0


def _campaign(args, config, out: str) -> int:
    """Run one campaign of ``config`` into ``out`` and print its table (exit status)."""
    from .campaign import CampaignError
    from .engines import EngineError, run_engine
    from .mcaplog import LogError
    from .runner import EvalError
    from .report import robustness_table, sensitivity_rows, sensitivity_table, robustness_rows

    t0 = time.perf_counter()
    summary: list = []
    try:
        outcomes, files = run_engine(config, out, args.engine, args.scheduler,
                                     progress=not args.no_progress, summary=summary,
                                     namespaces=args.namespace or None,
                                     **({"operator_console": config.backend == "hw"}
                                        if args.engine == "graph" else {}))
    except (EvalError, EngineError, CampaignError, LogError) as e:
        if summary:
            print(summary[0].text(), file=sys.stderr)
        print(f"tensegrity-eval campaign: {e}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    print(f"\n{len(outcomes)} trials in {out} ({wall:.0f} s wall, {config.workers} worker(s)"
          f"{', ' + config.physics if config.backend == 'sim' else ''})")
    if config.analysis == "robustness":
        print(robustness_table(robustness_rows(outcomes)))
    else:
        print(sensitivity_table(sensitivity_rows(outcomes)))
    print(f"\n{summary[0].text()}")
    print(f"report: {files['report']}")
    return 0 if summary[0].complete else 3


def cmd_convergence(args) -> int:
    from . import code_version
    from . import convergence as cv
    from .campaign import CampaignConfigError, load_config

    if args.report:
        from pathlib import Path

        try:
            points = cv.load_points(Path(args.report) / "convergence_trials.csv")
        except cv.ConvergenceError as e:
            print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
            return 2
        old = Path(args.report) / "convergence.md"
        first = old.read_text().splitlines()[2] if old.exists() else ""
        header = (f"Trials: {first.strip() or 'an earlier run'} Summarised again by "
                  f"`tensegrity-eval convergence --report {args.report}` at commit "
                  f"{code_version()}.")
        path = cv.write(points, args.report, header)
        print(cv.table(cv.summarise(points)))
        print(f"report: {path}")
        return 0

    try:
        dts = [float(x) * 1e-3 for x in args.dt.split(",") if x.strip()]
    except ValueError:
        print(f"tensegrity-eval convergence: --dt {args.dt!r}: give steps in ms like 4,2,1",
              file=sys.stderr)
        return 2
    if len(dts) < 2 or any(not 1e-4 <= d <= 5e-3 for d in dts) or len(set(dts)) != len(dts):
        print("tensegrity-eval convergence: --dt needs two or more distinct steps in "
              "0.1..5 ms", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("tensegrity-eval convergence: --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        config = load_config("robustness", args.config,
                             {"samples": args.samples, "gaits": _gait_list(args.gaits),
                              "physics": args.physics})
    except (CampaignConfigError, CliError) as e:
        print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
        return 2
    n = len(cv.base_specs(config)) * len(dts)
    from tqdm import tqdm

    t0 = time.perf_counter()
    with tqdm(total=n, unit="trial", desc="convergence", dynamic_ncols=True,
              disable=args.no_progress) as bar:
        try:
            points = cv.run(config, sorted(dts, reverse=True), args.workers,
                            on_result=lambda p: bar.update(1))
        except cv.ConvergenceError as e:
            print(f"tensegrity-eval convergence: {e}", file=sys.stderr)
            return 1
    wall = time.perf_counter() - t0
    header = (f"Produced by `tensegrity-eval convergence --samples {config.samples} --dt {args.dt}"
              f"{' --physics ' + config.physics if config.physics != 'pybullet' else ''}` "
              f"at commit {code_version()} ({n} trials, {wall:.0f} s wall, {args.workers} "
              f"processes; base gaits {sorted({s.gait.gait_id for s in cv.base_specs(config)})}, "
              f"samples of the robustness campaign, seed {config.seed}).")
    path = cv.write(points, args.out, header)
    summary = cv.summarise(points)
    print(cv.table(summary))
    dt = cv.chosen_step(summary)
    print(f"\nlargest converged step: {dt * 1e3:g} ms" if dt else "\nno coarser step converged")
    print(f"report: {path}")
    return 0


def cmd_study(args) -> int:
    from .campaign import CampaignConfigError, CampaignError
    from .graph import EvalError
    from .mcaplog import LogError
    from .study import StudyConfigError, load_study_config, run_study

    try:
        cfg = load_study_config(args.config, {"samples": args.samples, "workers": args.workers,
                                              "gaits": _gait_list(args.gaits),
                                              "physics": args.physics})
    except (StudyConfigError, CliError) as e:
        print(f"tensegrity-eval study: {e}", file=sys.stderr)
        return 2
    try:
        res = run_study(cfg, args.out, args.docs, progress=not args.no_progress,
                        campaign_only=args.campaign_only)
    except (StudyConfigError, CampaignConfigError, EvalError, CampaignError, LogError) as e:
        print(f"tensegrity-eval study: {e}", file=sys.stderr)
        return 1
    for r in res["rows"]:
        if r["stratum"] == "pooled":
            stats = ("" if r["engine"] == "both" else
                     f" (effect {r['effect']:+.3f}, 95 % CI [{r['ci_low']:+.3f}, "
                     f"{r['ci_high']:+.3f}], p = {r['p_value']:.3g})")
            print(f"{r['finding']} {r['statement']} [{r['engine']}]: {r['verdict']}{stats}")
    print("wall: " + ", ".join(f"{k} {v:.0f} s" for k, v in res["wall_s"].items()))
    print("wrote " + ", ".join(str(f) for f in res["files"]))
    if not res["complete"]:
        print(f"tensegrity-eval study: the campaign is INCOMPLETE; "
              f"{res['summary'].text() if res['summary'] else ''}", file=sys.stderr)
        return 3
    return 0


def cmd_report(args) -> int:
    from .campaign import load_outcomes
    from .mcaplog import LogError
    from pathlib import Path

    trials = Path(args.dir) / "trials"
    from .study import BOTH

    if not trials.is_dir() and all((Path(args.dir) / e / "trials").is_dir() for e in BOTH):
        return _report_both(args)
    if not trials.is_dir():
        print(f"tensegrity-eval report: {trials} does not exist", file=sys.stderr)
        return 2
    bad: list = []
    stuck: list = []  # bad logs a read-only trials/ keeps in place
    try:
        outcomes = load_outcomes(trials, bad, stuck)
    except (LogError, ValueError, OSError) as e:
        print(f"tensegrity-eval report: {e}", file=sys.stderr)
        return 2
    from .report import write_report

    campaigns = sorted({o.record.campaign for o in outcomes})
    try:
        files = write_report(outcomes, args.dir, title=", ".join(campaigns))
    except OSError as e:
        print(f"tensegrity-eval report: cannot write to {args.dir}: {e.strerror}", file=sys.stderr)
        return 2
    for path, why in bad:
        print(f"tensegrity-eval report: left out a bad trial log, moved to {path}: {why}",
              file=sys.stderr)
    for _path, why in stuck:
        print(f"tensegrity-eval report: left out a bad trial log: {why}", file=sys.stderr)
    print(f"{len(outcomes)} trials; report: {files['report']}")
    if bad or stuck:
        print(f"{len(bad) + len(stuck)} bad trial log(s) left out"
              f"{f' ({len(stuck)} could not be moved to corrupt/)' if stuck else ''}; "
              f"{f'make {trials} writable and ' if stuck else ''}"
              "resume the campaign to run them again", file=sys.stderr)
        return 1
    return 0


def _report_both(args) -> int:
    """``report DIR`` of ``campaign --physics both``: each engine's report, then engines.md."""
    import argparse
    from pathlib import Path

    from . import code_version
    from .crossengine import CrossEngineError, holds_table, write
    from .study import BOTH

    codes = [cmd_report(argparse.Namespace(dir=str(Path(args.dir) / e))) for e in BOTH]
    try:
        md, _csv, rows = write(Path(args.dir) / BOTH[0], Path(args.dir) / BOTH[1], args.dir,
                               f"Rebuilt by `tensegrity-eval report {args.dir}` at commit "
                               f"{code_version()}.")
    except CrossEngineError as e:
        print(f"tensegrity-eval report: {e}", file=sys.stderr)
        return 2
    print(holds_table(rows, *BOTH))
    print(f"report: {md}")
    return max(codes)


def cmd_engines(args) -> int:
    from . import code_version
    from .crossengine import CrossEngineError, write
    from .mcaplog import LogError

    header = (args.header or f"Produced by `tensegrity-eval engines {args.a} {args.b} --out "
              f"{args.out}` at commit {code_version()}.")
    try:
        md, csv, rows = write(args.a, args.b, args.out, header, args.threshold)
    except (CrossEngineError, LogError, OSError) as e:
        print(f"tensegrity-eval engines: {e}", file=sys.stderr)
        return 2
    print(md.read_text())
    print(f"report: {md}, {csv}")
    return 0


def cmd_compare(args) -> int:
    from pathlib import Path

    from .campaign import load_outcomes
    from .report import compare_rows, compare_table, write_comparison

    dirs = [Path(args.experiment) / "trials", Path(args.simulation) / "trials"]
    for d in dirs:
        if not d.is_dir():
            print(f"tensegrity-eval compare: {d} does not exist", file=sys.stderr)
            return 2
    exp, sim = (load_outcomes(d) for d in dirs)
    path = write_comparison(exp, sim, args.out or args.experiment)
    print(compare_table(compare_rows(exp, sim)))
    print(f"\nwritten: {path}")
    return 0


def cmd_render(args) -> int:
    from .render import RenderError, load_frames, render

    try:
        path = render(load_frames(args.file), args.out, fps=args.fps, speed=args.speed)
    except RenderError as e:
        print(f"tensegrity-eval render: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def cmd_replay(args) -> int:
    import rclpy

    from .mcaplog import LogError
    from .replay import replay

    from tensegrity_msgs_py.stop import ensure_rclpy

    ensure_rclpy()
    try:
        node = rclpy.create_node("replay")
        n = replay(node, args.file, rate=args.rate, namespace=args.namespace, delay=args.delay)
        print(f"published {n} messages from {args.file}")
        return 0
    except LogError as e:
        print(f"tensegrity-eval replay: {e}", file=sys.stderr)
        return 2
    finally:
        rclpy.shutdown()


def _goal(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"--goal {text!r}: give X,Y in metres, e.g. 1.0,0.0") from None
    return x, y


def _model(path: str | None):
    from .navigator_node import default_model_path
    from .planner import TransitionModel

    return TransitionModel.load(path or default_model_path())


def cmd_plan_model(args) -> int:
    import math

    from tensegrity_msgs_py import parameters as P

    from tqdm import tqdm

    from . import code_version
    from .gait import GaitError, GaitLibrary, default_library_path
    from .planner import measure_model
    from .campaign import campaign_executor
    from .runtime import Pool
    from .search import uncertainty_samples

    try:
        lib = GaitLibrary.load(args.library or default_library_path("directional_gaits.json"))
        dirs = [math.radians(float(x)) for x in args.directions.split(",")]
    except (GaitError, ValueError) as e:
        print(f"tensegrity-eval plan-model: {e}", file=sys.stderr)
        return 2
    if args.samples < 1 or len(dirs) < 2:
        print("tensegrity-eval plan-model: --samples >= 1 and two or more --directions",
              file=sys.stderr)
        return 2
    slope = math.radians(args.slope)
    shift = slope - P.design_values()["slope"]
    samples = [{**s, "slope": s["slope"] + shift} for s in
               uncertainty_samples(args.seed, args.samples)]
    n = len(lib.gaits) * len(dirs) * len(samples)
    t0 = time.perf_counter()
    with tqdm(total=n, desc="transition model", unit="trial") as bar, \
            Pool(args.workers, physics=args.physics, executor=campaign_executor(),
                 progress=bar.update) as pool:
        model = measure_model(lib, dirs, samples, pool, slope, {
            "command": "tensegrity-eval plan-model", "code_version": code_version(),
            **({"physics": args.physics} if args.physics != "pybullet" else {}),
            "samples": args.samples, "seed": args.seed, "slope_deg": args.slope,
            "directions_deg": args.directions, "trials": n})
    model.provenance["wall_s"] = round(time.perf_counter() - t0, 1)
    model.save(args.out)
    print(f"wrote {args.out}: {len(model.responses)} gaits x {len(dirs)} slope directions x "
          f"{len(samples)} samples ({n} trials, {time.perf_counter() - t0:.0f} s)")
    return 0


def cmd_plan(args) -> int:
    import math

    from .planner import OBJECTIVES, PlannerError, PlannerSettings, State, _placement, plan

    try:
        model = _model(args.model)
        goal = _goal(args.goal)
        if args.slope is not None and abs(math.radians(args.slope) - model.slope) > 1e-3:
            raise PlannerError(f"the transition model was measured on a "
                               f"{math.degrees(model.slope):g} deg slope, not {args.slope:g} deg: "
                               f"build one with `tensegrity-eval plan-model --slope {args.slope:g} "
                               f"--out model.json` and pass --model model.json")
        robot_description().face(args.start_face)
        _placement(args.start_face)
        st = PlannerSettings(tolerance=args.tolerance, time_budget=_budget(args.budget),
                             progress=_planning_progress)
        start = State(args.start_face, 0.0, (0.0, 0.0))
        plans = [plan(model, start, goal, o, st) for o in OBJECTIVES]
    except (PlannerError, ValueError) as e:
        print(f"tensegrity-eval plan: {e}", file=sys.stderr)
        return 2
    for p in plans:
        print(p.table())
        print()
    return 0


def _planning_progress(p) -> None:
    """A search that takes a while says where it stands, on stderr (planner.SearchProgress)."""
    print(p.line(), file=sys.stderr, flush=True)


def _budget(seconds: float) -> float:
    import math

    if not (seconds > 0):  # NaN too
        raise CliError(f"--budget {seconds:g} s: give a time in seconds > 0 (or inf)")
    return math.inf if math.isinf(seconds) else float(seconds)


def cmd_navigate(args) -> int:
    from .graph import EvalError
    from .navigator_node import run_navigation
    from .planner import PlannerError, PlannerSettings, State, check_goal

    try:
        model = _model(args.model)
        goal = _goal(args.goal)
        check_goal(State(DEFAULT_START_FACE, 0.0, (0.0, 0.0)), goal, PlannerSettings())
        st = PlannerSettings(time_budget=_budget(args.budget), progress=_planning_progress)
        if args.physics != "pybullet" and (args.namespace or args.backend != "sim"):
            raise CliError(f"--physics {args.physics} chooses the engine of the sim node this "
                           "command starts: a running node (--namespace) or the robot keeps "
                           "its own")
    except (PlannerError, CliError) as e:
        print(f"tensegrity-eval navigate: {e}", file=sys.stderr)
        return 2
    try:
        res, mcap, png = run_navigation(model, goal, args.out, args.objective, not args.no_replan,
                                        args.namespace or None, args.backend, args.step_limit,
                                        settings=st, physics=args.physics)
    except (EvalError, PlannerError) as e:
        print(f"tensegrity-eval navigate: {e}", file=sys.stderr)
        return 1
    for r in res.records:
        print(f"{r.k + 1:>3} {r.start_face:<6} -> {r.final_face:<6} (planned {r.planned_face}, "
              f"p {r.p:.2f}) {r.outcome:<8} at ({r.xy[0]:.3f}, {r.xy[1]:.3f}) m")
    print(f"{'reached' if res.reached else 'NOT reached'}: {res.reason}; {res.gaits} gaits, "
          f"{res.duration:.0f} s robot time; log {mcap}, plot {png}")
    return 0 if res.reached else 3


def cmd_navigate_study(args) -> int:
    import json
    from pathlib import Path

    from tqdm import tqdm

    from . import code_version
    from .navigation import (STUDY_GOALS, STUDY_VARIANTS, navigation_study, plot_study,
                             study_markdown, study_table)
    from .navigator_node import default_model_path
    from .planner import PlannerError
    from .campaign import campaign_executor
    from .runtime import Pool
    from .search import uncertainty_samples

    path = args.model or str(default_model_path())
    try:
        _model(path)
    except PlannerError as e:
        print(f"tensegrity-eval navigate-study: {e}", file=sys.stderr)
        return 2
    planners = tuple(args.planners.split(","))
    if not set(planners) <= {o for o, _ in STUDY_VARIANTS}:
        print(f"tensegrity-eval navigate-study: --planners: use some of "
              f"{', '.join(dict.fromkeys(o for o, _ in STUDY_VARIANTS))}", file=sys.stderr)
        return 2
    samples = uncertainty_samples(args.seed, args.samples)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n = len(samples) * len(STUDY_GOALS) * sum(o in planners for o, _ in STUDY_VARIANTS)
    t0 = time.perf_counter()
    with tqdm(total=n, desc="navigations", unit="run") as bar, \
            Pool(args.workers, physics=args.physics, executor=campaign_executor(),
                 progress=bar.update) as pool:
        rows = navigation_study(path, samples, pool, args.step_limit, planners=planners)
    wall = time.perf_counter() - t0
    table = study_table(rows)
    (out / "navigation_runs.json").write_text(json.dumps(rows, indent=0) + "\n")
    plot_study(rows, table, out / "navigation.png")
    md = (f"# Long-distance rolling: robust, recovery-priced and fewest-gaits planners\n\n"
          f"Produced by "
          f"`tensegrity-eval navigate-study --samples {args.samples} --seed {args.seed} "
          f"--step-limit {args.step_limit} --planners {args.planners}"
          f"{' --physics ' + args.physics if args.physics != 'pybullet' else ''}` at "
          f"commit {code_version()} ({n} navigations on the in-process {args.physics} twin, "
          f"{wall:.0f} s on "
          f"{args.workers} processes; model {Path(path).name}). Goals 1 m from the start "
          f"(x falls downhill); tolerance 0.1 m; at most {args.step_limit} gaits.\n\n"
          + study_markdown(table) + "\n![navigation](navigation.png)\n")
    (out / "navigation.md").write_text(md)
    print(study_markdown(table))
    print(f"wrote {out / 'navigation.md'} ({wall:.0f} s)")
    return 0


def _physics_flag(parser, both: bool = False) -> None:
    """``--physics``: the twin's engine (tensegrity_sim.config.ENGINES); ``both`` runs
    the command on each engine and compares them."""
    from tensegrity_sim.config import ENGINES

    choices = ENGINES + (("both",) if both else ())
    parser.add_argument("--physics", choices=choices, default="pybullet",
                        help="the twin's physics engine (default pybullet; docs/simulation.md)"
                             + ("; both: run on each engine and compare them trial by trial"
                                if both else ""))


#: The campaign config fields offered as ``tensegrity-eval campaign`` flags.
CAMPAIGN_FLAGS = ("samples", "seed", "std_factor", "sampler", "workers", "backend",
                  "settle_timeout", "poll", "physics", "actuation", "actuation_correlation",
                  "stroke_end")


def _add_smoke(sub) -> None:
    sm = sub.add_parser("smoke", help="short run of the embedded twin")
    sm.add_argument("--face", default=DEFAULT_START_FACE, choices=robot_description().face_names(),
                    help=f"start face (default {DEFAULT_START_FACE})")
    sm.add_argument("--actuation", default="A1=256,A4=156,A6=156",
                    help="target lengths in mm (default 'A1=256,A4=156,A6=156', which tips "
                         "the robot from TC-6 onto TO-11)")
    sm.add_argument("--payload", default="body", choices=("body", "lumped"))
    sm.add_argument("--hold", type=float, default=4.5,
                    help="seconds of sim time to slew before settling (default 4.5)")
    _physics_flag(sm)
    sm.set_defaults(func=cmd_smoke)


def _add_gaits(sub) -> None:
    gaits = sub.add_parser("gaits", help="the gait library").add_subparsers(dest="gaits_cmd",
                                                                            required=True)
    gl = gaits.add_parser("list", help="print the gait library as a table")
    gl.add_argument("--library", help="library JSON (default: the packaged config/gaits.json)")
    gl.add_argument("--directional", action="store_true",
                    help="the directional library (config/directional_gaits.json): the most "
                         "robust gait to each adjacent face, with its direction on the slope")
    gl.set_defaults(func=cmd_gaits_list)
    gs = gaits.add_parser("search", help="search the directional library and the study set "
                          "for robustness (racing over the campaign's uncertainty)")
    gs.add_argument("--seed", type=int, default=seeds.SEARCH,
                    help=f"seed of the search samples (default {seeds.SEARCH}; the campaign "
                         f"uses {seeds.CAMPAIGN}, the independent evaluation seed + 1)")
    gs.add_argument("--samples", type=int, default=24, help="search samples (default 24)")
    gs.add_argument("--eval-samples", type=int, default=50,
                    help="independent evaluation samples per gait (default 50)")
    gs.add_argument("--screen", type=int, default=128,
                    help="Sobol candidates screened per start face and actuator count (default 128)")
    gs.add_argument("--rungs", help="comma-separated sample counts of the racing rungs "
                                    "(default samples/8, samples/3, samples)")
    gs.add_argument("--start", default="TC-6,TO-5", help="start faces (default TC-6,TO-5)")
    gs.add_argument("--counts", default="3,4,5", help="actuator counts (default 3,4,5)")
    gs.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes (default: the number of cores)")
    gs.add_argument("--engine", choices=("local", "dask"), default="local",
                    help="where the probe trials run: local processes (default) or a Dask "
                         "cluster (a 127.0.0.1 LocalCluster of --workers, or --scheduler); "
                         "the search is the same either way")
    gs.add_argument("--scheduler", help="dask: address of a running scheduler")
    _physics_flag(gs)
    gs.add_argument("--out-dir", default="out/search",
                    help="writes gaits.json, directional_gaits.json, search_log.csv "
                         "(default out/search)")
    gs.set_defaults(func=cmd_gaits_search)


def _add_campaign(sub) -> None:
    from .campaign import CAMPAIGN_SETTINGS

    cp = sub.add_parser("campaign", help="run a sensitivity or robustness campaign")
    cp.add_argument("analysis", choices=("sensitivity", "robustness"))
    cp.add_argument("--config", help="campaign YAML (see tensegrity_eval.campaign)")
    cp.add_argument("--gaits", help="gait ids, e.g. 1,2,10 (default: all)")
    for name in CAMPAIGN_FLAGS:  # the config's fields, from its settings table
        if name != "physics":
            CAMPAIGN_SETTINGS[name].add_argument(cp)
    cp.add_argument("--physics", choices=CAMPAIGN_SETTINGS["physics"].choices + ("both",),
                    help="the twin's physics engine (default: the config's, pybullet); both: "
                         "the campaign on each engine into OUT/<engine>, then compared trial "
                         "by trial (OUT/engines.md: whether each gait's robustness holds on "
                         "both)")
    cp.add_argument("--out", help="output directory (default out/<campaign>)")
    cp.add_argument("--namespace", action="append",
                    help="use the running robot node in this namespace (repeatable) "
                         "instead of starting sim nodes")
    cp.add_argument("--engine", choices=("graph", "local", "dask"), default="graph",
                    help="where the trials run: graph = sim/hw nodes through ROS 2 (default); "
                         "local = the in-process twin on worker processes; dask = the "
                         "in-process twin on a Dask cluster (a 127.0.0.1 LocalCluster of "
                         "--workers, or --scheduler). All give the same trials for the same "
                         "config and seed")
    cp.add_argument("--scheduler", help="dask: address of a running scheduler, e.g. "
                    "tcp://10.0.0.5:8786 (dask-jobqueue, Kubernetes, dask-scheduler)")
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=cmd_campaign)


def _add_convergence(sub) -> None:
    cv = sub.add_parser("convergence",
                        help="time-step convergence: base gaits x samples at dt, dt/2, dt/4")
    cv.add_argument("--config", help="campaign YAML for the samples (default: the packaged one)")
    cv.add_argument("--samples", type=int, help="samples (default: the campaign's, 50)")
    cv.add_argument("--gaits", help="gait ids (default: all; only scale-1.0 base gaits run)")
    cv.add_argument("--dt", default="4,2,1", help="time steps in ms, coarsest first (default 4,2,1)")
    cv.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    cv.add_argument("--physics", choices=("pybullet", "mujoco"), default="pybullet",
                    help="the engine whose step is studied (pybullet: time_step; mujoco: "
                         "mujoco_time_step)")
    cv.add_argument("--out", default="out/convergence", help="output directory")
    cv.add_argument("--no-progress", action="store_true", help="no progress bar")
    cv.add_argument("--report", metavar="DIR",
                    help="only summarise the trials of an earlier run in DIR again")
    cv.set_defaults(func=cmd_convergence)


def _add_study(sub) -> None:
    st = sub.add_parser("study", help="the robustness study: campaign through the ROS graph, "
                        "F1-F3 statistics, uncertainty magnitude, Sobol' indices")
    st.add_argument("--config", help="study YAML (default: the packaged config/study.yaml "
                                     "values; see tensegrity_eval.study)")
    st.add_argument("--samples", type=int, help="samples of the campaign (default 50)")
    st.add_argument("--gaits", help="comma-separated gait ids (default: all 18)")
    st.add_argument("--workers", type=int, help="sim workers / processes (default 2)")
    st.add_argument("--out", default="out/study", help="output directory (default out/study)")
    st.add_argument("--docs", help="also copy the summary files here (make study: docs/study)")
    st.add_argument("--physics", choices=("pybullet", "mujoco", "both"),
                    help="the campaign's engine (default: the config's, pybullet); both: the "
                         "campaign on pybullet and on mujoco, compared trial by trial "
                         "(engines.md); the in-process parts run on the first")
    st.add_argument("--campaign-only", action="store_true",
                    help="the campaign(s) and what is computed from their trials (findings, "
                         "engines, samples needed, examples), not the in-process magnitude "
                         "sweep and Sobol' indices (their files in --docs are left as they are)")
    st.add_argument("--no-progress", action="store_true", help="no progress bars")
    st.set_defaults(func=cmd_study)


def _add_report(sub) -> None:
    rp = sub.add_parser("report", help="rebuild every table and figure from the MCAP logs")
    rp.add_argument("dir")
    rp.set_defaults(func=cmd_report)


def _add_engines(sub) -> None:
    en = sub.add_parser("engines", help="the same campaign on two physics engines, trial by "
                        "trial: success rates, agreement, McNemar, F1-F3 per engine")
    en.add_argument("a", help="campaign directory run with one --physics")
    en.add_argument("b", help="campaign directory of the same plan with the other")
    en.add_argument("--out", default="out/engines", help="where engines.md/.csv go")
    en.add_argument("--threshold", type=float, default=0.8,
                    help="a gait is robust on an engine at this success rate (default 0.8)")
    en.add_argument("--header", help="first paragraph of engines.md (default: the command)")
    en.set_defaults(func=cmd_engines)


def _add_compare(sub) -> None:
    cm = sub.add_parser("compare", help="experiment vs simulation success rates (Fisher test)")
    cm.add_argument("experiment", help="campaign directory of the hardware runs")
    cm.add_argument("simulation", help="campaign directory of the twin runs")
    cm.add_argument("--out", help="where to write compare.md/csv (default: experiment dir)")
    cm.set_defaults(func=cmd_compare)


def _add_replay(sub) -> None:
    rl = sub.add_parser("replay", help="republish a trial's messages with their timing")
    rl.add_argument("file")
    rl.add_argument("--rate", type=float, default=1.0, help="speed factor (0 = no waiting)")
    rl.add_argument("--namespace", default="", help="prefix for relative topic names")
    rl.add_argument("--delay", type=float, default=1.0,
                    help="seconds to wait for subscribers before the first message (default 1)")
    rl.set_defaults(func=cmd_replay)


def _add_render(sub) -> None:
    rd = sub.add_parser("render", help="draw a trial from its MCAP log alone (GIF or MP4)")
    rd.add_argument("file", help="a trial's .mcap file")
    rd.add_argument("--out", required=True, help="trial.gif (or .mp4 with ffmpeg installed)")
    rd.add_argument("--fps", type=int, default=10, help="video frames per second (default 10)")
    rd.add_argument("--speed", type=float, default=2.0,
                    help="trial seconds per video second (default 2)")
    rd.set_defaults(func=cmd_render)


def _add_plan_model(sub) -> None:
    pm = sub.add_parser("plan-model", help="measure the transition model of the directional "
                        "gaits (success, displacement, heading) at several slope directions")
    pm.add_argument("--library", help="directional library (default: the packaged one)")
    pm.add_argument("--directions", default="0,90,180,270",
                    help="slope directions in the robot's frame [deg] (default 0,90,180,270)")
    pm.add_argument("--samples", type=int, default=24, help="samples per direction (default 24)")
    pm.add_argument("--seed", type=int, default=seeds.TRANSITION_MODEL,
                    help=f"sample seed (default {seeds.TRANSITION_MODEL})")
    pm.add_argument("--slope", type=float, default=5.0, help="slope of the ground [deg] (5)")
    pm.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    _physics_flag(pm)
    pm.add_argument("--out", default="transition_model.json")
    pm.set_defaults(func=cmd_plan_model)


def _add_plan(sub) -> None:
    pl = sub.add_parser("plan", help="robustness-weighted gait plan to a goal, and the "
                        "fewest-gaits plan beside it")
    pl.add_argument("--goal", required=True, help="X,Y [m] from the start (x downhill)")
    pl.add_argument("--start-face", default=DEFAULT_START_FACE)
    pl.add_argument("--slope", type=float, help="slope [deg]; must match the model's")
    pl.add_argument("--tolerance", type=float, default=0.10, help="[m] (default 0.1)")
    pl.add_argument("--model", help="transition model JSON (default: the packaged one)")
    pl.add_argument("--budget", type=float, default=60.0,
                    help="[s] wall-clock budget of each search (default 60; inf: none): a "
                    "search that takes longer than 2 s prints its progress and when it will "
                    "give up, and one that runs out ends with the reason")
    pl.set_defaults(func=cmd_plan)


def _add_navigate(sub) -> None:
    nv = sub.add_parser("navigate", help="execute a plan closed-loop on the twin or the robot")
    nv.add_argument("--goal", required=True, help="X,Y [m] from the start (x downhill)")
    nv.add_argument("--backend", default="sim", choices=("sim", "hw"))
    nv.add_argument("--namespace", help="namespace of a running sim_node / hw_node "
                                        "(default: start a sim node)")
    nv.add_argument("--objective", default="robust", choices=("robust", "fewest", "recovery"),
                    help="robust: most likely to run as planned (default); fewest: fewest "
                    "gaits; recovery: fewest expected gaits, pricing where failures end")
    nv.add_argument("--no-replan", action="store_true", help="follow the first plan open loop")
    nv.add_argument("--step-limit", type=int, default=40)
    nv.add_argument("--model", help="transition model JSON (default: the packaged one)")
    nv.add_argument("--out", default="out/navigate", help="MCAP log and ground-track plot")
    nv.add_argument("--physics", choices=("pybullet", "mujoco"), default="pybullet",
                    help="the engine of the sim node this command starts (default pybullet; "
                         "a running node given by --namespace keeps its own)")
    nv.add_argument("--budget", type=float, default=60.0,
                    help="[s] wall-clock budget of each (re-)plan (default 60; inf: none); "
                    "progress of a long search on stderr")
    nv.set_defaults(func=cmd_navigate)


def _add_navigate_study(sub) -> None:
    ns = sub.add_parser("navigate-study", help="goals 1 m downhill, uphill and across under "
                        "sampled parameters: robust vs fewest gaits, with/without re-planning")
    ns.add_argument("--samples", type=int, default=20)
    ns.add_argument("--seed", type=int, default=seeds.NAVIGATION,
                    help=f"sample seed (default {seeds.NAVIGATION})")
    ns.add_argument("--step-limit", type=int, default=40)
    ns.add_argument("--planners", default="robust,fewest,recovery",
                    help="objectives to compare (default robust,fewest,recovery; recovery "
                         "runs with re-planning only)")
    ns.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    _physics_flag(ns)
    ns.add_argument("--model", help="transition model JSON (default: the packaged one)")
    ns.add_argument("--out", default="out/navigation")
    ns.set_defaults(func=cmd_navigate_study)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tensegrity-eval", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    _add_smoke(sub)
    _add_gaits(sub)
    _add_campaign(sub)
    _add_convergence(sub)
    _add_study(sub)
    _add_report(sub)
    _add_compare(sub)
    _add_engines(sub)
    _add_replay(sub)
    _add_render(sub)
    _add_plan_model(sub)
    _add_plan(sub)
    _add_navigate(sub)
    _add_navigate_study(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done, 1 an error (one line), 2 bad usage or input, 3 a campaign
    that did not run every planned trial, 128 + signal (130 SIGINT, 143 SIGTERM) when a
    stop signal ended it: every finished trial is kept and the same command resumes.

    The stop policy of every command and engine (:class:`~tensegrity_msgs_py.stop.
    StopSignals`): the first SIGINT/SIGTERM stops the work (trial threads end, sim
    workers stopped, pool workers killed, temporary directories removed); every later
    one only waits for that clean-up to finish; no traceback."""
    from tensegrity_msgs_py.stop import StopSignals

    args = build_parser().parse_args(argv)
    stop = StopSignals().install()
    try:
        with stop.raising():
            return args.func(args)
    except CliError as e:
        print(f"tensegrity-eval: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tensegrity-eval {args.command}: stopped by {stop.name}; finished trials are "
              "kept: run the same command again to resume", file=sys.stderr)
        return stop.exit_code(130)
    finally:
        if stop.signum is not None:  # on the way out: a late signal must not kill it
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
        else:
            stop.restore()


if __name__ == "__main__":
    sys.exit(main())
