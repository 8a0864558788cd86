"""``tensegrity-eval study``: the robustness study (:func:`..study.run_study`)."""
from __future__ import annotations

import sys

from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE

from tensegrity_eval.cli.common import CliError, OldExecutorFlag, gait_list, physics_flag


def add_parser(sub) -> None:
    st = sub.add_parser("study", help="the robustness study: campaign through the ROS graph, "
                        "F1-F3 statistics, uncertainty magnitude, Sobol' indices")
    st.add_argument("--config", help="study YAML (default: the packaged config/study.yaml "
                                     "values; see tensegrity_eval.analysis.study)")
    st.add_argument("--samples", type=int, help="samples of the campaign (default 50)")
    st.add_argument("--gaits", help="comma-separated gait ids (default: all 18)")
    st.add_argument("--workers", type=int, help="sim workers / processes (default 2)")
    st.add_argument("--out", default="out/study", help="output directory (default out/study)")
    st.add_argument("--docs", help="also copy the summary files here (make study: docs/study)")
    physics_flag(st, both=True, default=None,
                 help=f"the campaign's; default: the config's, {DEFAULT_ENGINE}; both: the "
                 f"campaign on {' and on '.join(COMPARED_ENGINES)}, compared trial by trial "
                 "(engines.md); the in-process parts run on the first")
    st.add_argument("--actuation",
                    help="comma-separated actuation designs the campaign runs under, the first "
                         "the primary (default: the config's, shared); e.g. "
                         "shared,per_actuator (docs/parameters.md)")
    st.add_argument("--actuation-correlation", type=float,
                    help="per_actuator: correlation of the actuators' errors (default 0)")
    st.add_argument("--library", help="gait library JSON, or a named one shipped with the "
                                      "package: current (default), v1-nested, rule-none, "
                                      "rule-outcome, rule-design (docs/gaits.md)")
    st.add_argument("--executor", help="where the campaigns run: graph (default: through the "
                                       "ROS graph), local or dask (in-process, the same trials)")
    st.add_argument("--engine", dest="executor", action=OldExecutorFlag,
                    help="the old name of --executor")
    st.add_argument("--campaign-only", action="store_true",
                    help="the campaign(s) and what is computed from their trials (findings, "
                         "engines, samples needed, examples), not the in-process magnitude "
                         "sweep and Sobol' indices (their files in --docs are left as they are)")
    st.add_argument("--f1-directions",
                    help="comma-separated folders of F1-per-direction studies (python -m "
                         "tests.f1_directions): findings.md states F1 per rolling direction "
                         "beside the study set's (make study: docs/study/f1_directions,"
                         "docs/study/f1_scales)")
    st.add_argument("--no-progress", action="store_true", help="no progress bars")
    st.set_defaults(func=run, resumes=True)  # its finished trials are kept


def run(args) -> int:
    from tensegrity_eval.campaigns.config import CampaignConfigError, CampaignError
    from tensegrity_eval.runtime.runner import EvalError
    from tensegrity_eval.logs.errors import LogError
    from tensegrity_eval.analysis.study_config import StudyConfigError, load_study_config
    from tensegrity_eval.analysis.study import run_study

    try:
        cfg = load_study_config(args.config, {"samples": args.samples, "workers": args.workers,
                                              "gaits": gait_list(args.gaits),
                                              "physics": args.physics,
                                              "actuation": (args.actuation.split(",")
                                                            if args.actuation else None),
                                              "actuation_correlation":
                                                  args.actuation_correlation,
                                              "library": args.library,
                                              "executor": args.executor,
                                              "f1_directions": args.f1_directions})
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
            print(f"{r['finding']} {r['statement']} [{r['engine']}, {r['actuation']}]: "
                  f"{r['verdict']}{stats}")
    print("wall: " + ", ".join(f"{k} {v:.0f} s" for k, v in res["wall_s"].items()))
    print("wrote " + ", ".join(str(f) for f in res["files"]))
    if not res["complete"]:
        print(f"tensegrity-eval study: the campaign is INCOMPLETE; "
              f"{res['summary'].text() if res['summary'] else ''}", file=sys.stderr)
        return 3
    return 0
