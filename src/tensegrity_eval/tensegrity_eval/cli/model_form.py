"""``tensegrity-eval model-form``: how much of a gait's robustness is the robot and how
much is the model -- one-at-a-time low/high of the twin's model-form factors next to the
five parameters, and optionally their Sobol' total indices
(:func:`..analysis.study.model_form_tornado`, :func:`..analysis.study.model_form_sobol`;
docs/parameters.md "Model-form factors")."""
from __future__ import annotations

import json
import sys
import time

from tensegrity_eval.campaigns import seeds


def add_parser(sub) -> None:
    from tensegrity_eval.campaigns.sampling import ANALYSIS_FACTORS

    every = ",".join(ANALYSIS_FACTORS)
    mf = sub.add_parser("model-form", help="model-form sensitivity of one gait: friction, "
                        "rolling resistance, contact softness, mass model, engine next to the five "
                        "parameters (tornado; Sobol' total indices with --sobol)")
    mf.add_argument("--gait", type=int, required=True, help="gait id of the packaged library")
    mf.add_argument("--samples", type=int, default=8,
                    help="campaign samples each one-at-a-time setting runs on (default 8)")
    mf.add_argument("--seed", type=int, default=seeds.CAMPAIGN,
                    help=f"sample seed (default {seeds.CAMPAIGN}, the campaign's)")
    mf.add_argument("--factors", default=every, help=f"model-form factors (default {every})")
    mf.add_argument("--config", metavar="FILE",
                    help="campaign config YAML whose model_form mapping gives the marginals "
                         "of the factors it names, as a campaign draws them (e.g. "
                         "rolling_friction: {distribution: loguniform, low: 0.0005, high: "
                         "0.003}); the others keep their defaults")
    mf.add_argument("--sobol", type=int, default=0, metavar="N",
                    help="also Sobol' indices over the five and the factors, base sample N "
                         "(a power of 2 >= 16; N x (d + 2) trials); 0 = no (default)")
    mf.add_argument("--groups", type=int, default=0, metavar="N",
                    help="also Sobol' indices of three groups -- the robot (the five), the "
                         "model (the factors but the engine), the engine -- base sample N "
                         "(a power of 2 >= 16; N x 5 trials): how much of the robustness "
                         "is the robot; 0 = no (default)")
    mf.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    mf.add_argument("--out", default="out/model-form", help="output directory")
    mf.add_argument("--no-progress", action="store_true", help="no progress bar")
    mf.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from tensegrity_eval import code_version
    from tensegrity_eval.analysis.sensitivity import factor_marginals, run_model_form
    from tensegrity_eval.analysis.study_config import StudyConfigError
    from tensegrity_eval.analysis.study_report import group_markdown, model_form_markdown
    from tensegrity_eval.campaigns.config import CampaignConfigError
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.sampling import ANALYSIS_FACTORS
    from tensegrity_eval.trial.gait import GaitLibrary, default_library_path
    from tensegrity_eval.trial.probe import uncertainty_samples

    def bad(msg: str) -> int:
        print(f"tensegrity-eval model-form: {msg}", file=sys.stderr)
        return 2

    factors = [f for f in args.factors.split(",") if f]
    unknown = [f for f in factors if f not in ANALYSIS_FACTORS]
    if unknown or len(set(factors)) != len(factors):
        return bad(f"--factors {args.factors!r}: distinct names of {', '.join(ANALYSIS_FACTORS)}")
    if args.samples < 1 or args.workers < 1:
        return bad("--samples and --workers must be >= 1")
    for flag, n in (("--sobol", args.sobol), ("--groups", args.groups)):
        if n and (n < 16 or n & (n - 1)):
            return bad(f"{flag} {n}: SALib's Sobol' design needs a power of 2 >= 16")
    lib = GaitLibrary.load(default_library_path())
    gaits = {g.gait_id: g for g in lib.gaits}
    if args.gait not in gaits:
        return bad(f"--gait {args.gait}: no such gait in {default_library_path()}")
    gait = gaits[args.gait]
    marginals = {}
    if args.config:
        try:
            marginals = dict(load_config("robustness", args.config).model_form)
            factor_marginals(factors, marginals)
        except (CampaignConfigError, StudyConfigError) as e:
            return bad(f"--config {args.config}: {e}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    samples = uncertainty_samples(args.seed, args.samples)
    t0 = time.perf_counter()
    try:
        tor, sob, grp = run_model_form(gait, samples, factors, marginals, args.workers,
                                       sobol=args.sobol, groups=args.groups,
                                       progress=not args.no_progress)
    except StudyConfigError as e:
        return bad(str(e))
    wall = time.perf_counter() - t0
    header = (f"Produced by `tensegrity-eval model-form --gait {args.gait} --samples "
              f"{args.samples} --seed {args.seed} --factors {','.join(factors)}"
              f"{f' --config {args.config}' if args.config else ''}"
              f"{f' --sobol {args.sobol}' if args.sobol else ''}"
              f"{f' --groups {args.groups}' if args.groups else ''}` at commit {code_version()}, "
              f"{wall:.0f} s wall with {args.workers} worker(s)"
              + (f"; marginals from the config: {'; '.join(m.text() for m in marginals.values())}"
                 if marginals else "") + ".\n\n")
    text = header + model_form_markdown(tor, sob) + ("\n" + group_markdown(grp) if grp else "")
    (out / "model_form.md").write_text("# Model-form sensitivity\n\n" + text)
    (out / "model_form.json").write_text(json.dumps({"tornado": tor, "sobol": sob,
                                                     "groups": grp}, indent=1))
    print(text, end="")
    print(f"written: {out / 'model_form.md'}, {out / 'model_form.json'}")
    return 0
