"""``tensegrity-eval calibrate``'s work: read the experiment's and the bank's trials, fit
the bank's surrogates, compute the posterior and write what a lab reads
(docs/calibration.md): ``summary.md`` (the hyperparameters, the calibrated robustness of
every gait beside the prior's, the fit of each gait's surrogate, the sample sizes),
``hyperparameters.csv``, ``robustness.csv``, ``corner.png`` and ``calibrated.yaml`` (a
campaign config of the posterior's robots).
"""
from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from tensegrity_msgs_py.interfaces import RobotKind

from tensegrity_eval import code_version
from tensegrity_eval.calibration.inference import (CalibrationSettings, Experiment, Model, Posterior,
                                                   calibrate, calibrated_robustness, suggest)
from tensegrity_eval.calibration.model import HYPERPARAMETERS, UNITS, CalibrationError, Prior
from tensegrity_eval.calibration.observations import bank_from_trials, experiment_from_trials
from tensegrity_eval.calibration.support import (OUTSIDE_LIMIT, Outside, extension_config, outside,
                                                 predictive_parameters)
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.sampling import PARAMETER_NAMES
from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.trial.gait import GaitLibrary


@dataclass(frozen=True)
class CalibrationResult:
    """What a calibration found and where it wrote it."""

    posterior: Posterior
    hyperparameters: list[dict]
    robustness: list[dict]
    files: dict[str, Path]
    trials: int
    wall_s: float
    #: the gaits whose bank the calibrated robot's trials leave (extend.yaml extends it)
    outside: list[Outside] = field(default_factory=list)


def read_trials(folders: Sequence[str | Path]):
    """Every valid trial of ``folders`` (each a campaign folder or its ``trials/``); a
    damaged log is a CalibrationError naming it."""
    out = []
    for f in folders:
        d = Path(f)
        d = d / "trials" if (d / "trials").is_dir() else d
        if not d.is_dir():
            raise CalibrationError(f"{f}: no trials folder")
        try:
            out += load_outcomes(d, bad=None)
        except LogError as e:
            raise CalibrationError(f"{f}: {e}") from None
    return out


def face_sensing(experiment: Sequence, bank: Sequence) -> tuple[str, str | None]:
    """(the bank's face sensor, a warning for the summary or None). The bank's trials
    must name their faces one way (a mixed bank is a CalibrationError); an experiment on
    the twin must name them as the bank does; a robot's trials name them by the robot's
    own sensing (its IMU, or its operator), so a bank by contact is flagged: it calls a
    sagging soft robot infeasible where an IMU names its start face (docs/calibration.md,
    "Which face the robot senses")."""
    def sensors(trials) -> set[str]:
        return {t.extra.get("face_sensor", "contact") for t in trials
                if t.record.backend == RobotKind.SIM}

    in_bank = sensors(bank)
    if len(in_bank) > 1:
        raise CalibrationError(f"the bank's trials name their faces by {' and '.join(sorted(in_bank))}: "
                               "one bank, one face sensor (run them as separate banks' campaigns "
                               "with the same face_sensor)")
    sensor = next(iter(in_bank), "contact")
    on_twin = sensors(experiment) - {sensor}
    if on_twin:
        raise CalibrationError(f"the experiment's twin trials name their faces by "
                               f"{', '.join(sorted(on_twin))}, the bank's by {sensor}: the "
                               "likelihood would compare two sensors (run the bank with the "
                               "experiment's face_sensor)")
    robot = [t for t in experiment if t.record.backend != RobotKind.SIM]
    if robot and sensor == "contact":
        return sensor, (f"**The bank names faces by contact, the robot's {len(robot)} trials by "
                        "its own sensing.** A robot with an IMU names a sagging soft robot's "
                        "start face where contact names none (and calls it infeasible): on "
                        "such a robot run the bank with `face_sensor: imu` "
                        "(docs/calibration.md, \"Which face the robot senses\").")
    return sensor, None


def posterior_config(posterior: Posterior, library: str, prior_config: str | None) -> dict:
    """A campaign config whose samples are the posterior's robots
    (:func:`~.support.predictive_parameters`)."""
    cfg = {"campaign": "calibrated", "library": library, "sampler": "lhs-iman-conover",
           "parameters": predictive_parameters(posterior)}
    if prior_config:
        cfg["# prior"] = prior_config
    return cfg


def run_calibration(experiments: Sequence[str | Path], banks: Sequence[str | Path], out: str | Path,
                    library: GaitLibrary, library_name: str, prior_config: str | None = None,
                    settings: CalibrationSettings | None = None,
                    suggest_repeats: int = 0) -> CalibrationResult:
    """Calibrate on the trials of ``experiments`` with the bank of ``banks``; write the
    files into ``out``."""
    t0 = time.perf_counter()
    settings = settings or CalibrationSettings()
    prior = Prior(load_config("robustness", prior_config).marginals)
    exp_trials, bank_trials = read_trials(experiments), read_trials(banks)
    sensor, sensing = face_sensing(exp_trials, bank_trials)
    experiment, left_out = experiment_from_trials(exp_trials, library)
    bank = bank_from_trials(bank_trials, library)
    model = Model(bank, prior, settings)
    posterior = calibrate(model, experiment)
    rows = posterior.summary()
    rob = calibrated_robustness(model, posterior, [g.gait_id for g in library.gaits
                                                   if g.gait_id in bank.gaits()])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"summary": out / "summary.md", "hyperparameters": out / "hyperparameters.csv",
             "robustness": out / "robustness.csv", "calibrated": out / "calibrated.yaml",
             "corner": out / "corner.png"}
    advice = suggest(model, posterior, suggest_repeats) if suggest_repeats else []
    if advice:
        files["suggest"] = out / "suggest.csv"
        files["suggest"].write_text(write_csv(advice))
    files["hyperparameters"].write_text(write_csv(rows))
    files["robustness"].write_text(write_csv(rob))
    cfg = posterior_config(posterior, library_name, prior_config)
    if sensor != "contact":  # a local bank names its faces as the first one did
        cfg["face_sensor"] = sensor
    prior_line = cfg.pop("# prior", None)
    files["calibrated"].write_text(
        "# A campaign config of the calibrated robot (tensegrity-eval calibrate"
        + (f", prior {prior_line}" if prior_line else "") + "): run it with\n"
        "#   tensegrity-eval campaign robustness --config calibrated.yaml\n"
        + yaml.safe_dump(cfg, sort_keys=False))
    corner_plot(posterior, files["corner"])
    leaving = [o for o in outside(model, posterior, [r["gait_id"] for r in rob])
               if o.share > OUTSIDE_LIMIT]
    if leaving:
        files["extend"] = out / "extend.yaml"
        files["extend"].write_text(
            "# The bank does not cover the calibrated robot on these gaits (tensegrity-eval "
            "calibrate,\n# summary.md): run\n#   tensegrity-eval campaign robustness --config "
            "extend.yaml --out BANK2\n# and calibrate again with --bank BANK... BANK2\n"
            + yaml.safe_dump(extension_config(posterior, [o.gait_id for o in leaving],
                                              library_name), sort_keys=False))
    wall = time.perf_counter() - t0
    files["summary"].write_text(summary_markdown(rows, rob, model, experiment, posterior,
                                                 left_out, wall, advice, leaving, sensing))
    return CalibrationResult(posterior, rows, rob, files, len(experiment.gait_ids), wall, leaving)


#: A gait's calibrated robot standing on its start face in fewer placements than this
#: (mean share): its robustness is flagged as extrapolated in summary.md.
RARELY_STANDS = 0.05


def write_csv(rows: Sequence[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    return buf.getvalue()


def summary_markdown(rows, rob, model: Model, experiment: Experiment, posterior: Posterior,
                     left_out: dict[str, int], wall: float, advice: Sequence[dict] = (),
                     leaving: Sequence[Outside] = (), sensing: str | None = None) -> str:
    counts = experiment.counts()
    md = ["# Calibration", "",
          f"At commit {code_version()}: {len(experiment.gait_ids)} trials of "
          f"{len(counts)} gait(s) ({', '.join(f'gait {g}: {sum(c.values())}' for g, c in sorted(counts.items()))})"
          + (f"; left out: {', '.join(f'{n} {k}' for k, n in sorted(left_out.items()))}" if left_out else "")
          + f"; bank {len(model.bank.gait_ids)} twin trials of {len(model.bank.gaits())} gaits; "
          f"{len(posterior.thetas)} draws of theta (effective {posterior.ess:.0f}); {wall:.1f} s.",
          *(["", f"**The posterior sample is thin** (effective {posterior.ess:.0f} of "
               f"{len(posterior.thetas)} draws): its intervals are rough; run again with more "
               "`--draws`."] if posterior.ess < 200 else []),
          *(["", f"**The bank does not cover the calibrated robot** on gait(s) "
               f"{', '.join(str(o.gait_id) for o in leaving)}: "
               + "; ".join(f"gait {o.gait_id}: {100 * o.share:.0f} % of its trials outside the "
                           f"bank, most in {max(o.by_parameter, key=o.by_parameter.__getitem__)}"
                           for o in leaving)
               + f" (limit {100 * OUTSIDE_LIMIT:.0f} %). Their figures are extrapolated, "
               "not trusted: extend the bank with `tensegrity-eval campaign robustness "
               "--config extend.yaml --out BANK2` and calibrate again with both banks."]
             if leaving else []),
          *(["", sensing] if sensing else []),
          "", "## The robot (90 % credible intervals, SI)", "",
          "| hyperparameter | unit | median | 90 % interval | prior median | prior 90 % | contraction |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['name']} | {UNITS[r['name']]} | {r['median']:.4g} | [{r['low']:.4g}, "
                  f"{r['high']:.4g}] | {r['prior_median']:.4g} | [{r['prior_low']:.4g}, "
                  f"{r['prior_high']:.4g}] | {r['contraction']:.2f} |")
    md += ["", "## Calibrated robustness of every gait (posterior predictive, from the bank)", "",
           "| gait | calibrated | 90 % interval | prior | prior 90 % | stands on start face "
           "(90 %) | prior | trials run |", "|---|---|---|---|---|---|---|---|"]
    for r in rob:
        n = sum(counts.get(r["gait_id"], {}).values())
        rare = " (rarely stands: extrapolated)" if r["stands"] < RARELY_STANDS else ""
        md.append(f"| {r['gait_id']} | {r['mean']:.2f}{rare} | [{r['low']:.2f}, {r['high']:.2f}] | "
                  f"{r['prior_mean']:.2f} | [{r['prior_low']:.2f}, {r['prior_high']:.2f}] | "
                  f"{r['stands']:.2f} [{r['stands_low']:.2f}, {r['stands_high']:.2f}] | "
                  f"{r['prior_stands']:.2f} | {n} |")
    md += ["", "The robustness is a campaign's: the success rate of the trials that stand on "
           "the gait's start face (its counted trials); the share that stands beside it "
           "(an infeasible trial is an observation of the robot too). Where the robot "
           f"stands in under {100 * RARELY_STANDS:.0f} % of its placements the rate rests on "
           "the surrogate's extrapolation. The interval carries the robot's uncertainty and "
           f"the surrogates' own error ({model.settings.replicates} bootstrap replicates of "
           "them: wide where the bank is thin), not a bias every replicate shares: where the "
           "bank is thin near this robot, a second round narrows it -- run `calibrated.yaml` "
           "as a campaign (a local bank) and calibrate again with both banks "
           "(docs/calibration.md, \"The second round\").",
           "", "## The bank's surrogates (held-out log loss; the class frequencies' beside it)", "",
           "| gait | bank trials | classes | log loss | frequencies' | coordinates | penalty |",
           "|---|---|---|---|---|---|---|"]
    for g in sorted(model.surrogates):
        s = model.surrogates[g]
        coords = ("log of " + ", ".join(PARAMETER_NAMES[c] for c in s.classes.log_columns)
                  if s.classes.log_columns else "raw")
        md.append(f"| {g} | {int(np.sum(model.bank.gait_ids == g))} | {', '.join(s.labels)} | "
                  f"{s.held_out_log_loss:.3f} | {s.base_log_loss:.3f} | {coords} | "
                  f"{s.classes.penalty:g} |")
    if advice:
        md += ["", f"## What to run next ({advice[0]['repeats']} more repeats of one gait)", "",
               "The summed variance of every gait's calibrated robustness expected after those "
               f"trials (now {advice[0]['variance_now']:.4f}), from the posterior predictive:", "",
               "| gait | expected summed variance after |", "|---|---|"]
        md += [f"| {a['gait_id']} | {a['expected_variance_after']:.4f} |" for a in advice[:5]]
    md += ["", "![corner](corner.png)", ""]
    return "\n".join(md)


def corner_plot(posterior: Posterior, path: Path, n: int = 2000) -> None:
    """The posterior's pairwise scatter and marginal histograms, prior draws in grey."""
    import matplotlib  # matplotlib: only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    post, prior = posterior.resample(n, rng), posterior.prior_thetas[:n]
    k = len(HYPERPARAMETERS)
    fig, axes = plt.subplots(k, k, figsize=(2 * k, 2 * k))
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(prior[:, i], bins=30, color="0.8", density=True)
                ax.hist(post[:, i], bins=30, color="C0", alpha=0.8, density=True)
            else:
                ax.scatter(prior[:, j], prior[:, i], s=1, color="0.85")
                ax.scatter(post[:, j], post[:, i], s=1, color="C0")
            if i == k - 1:
                ax.set_xlabel(HYPERPARAMETERS[j], fontsize=7)
            if j == 0 and i > 0:
                ax.set_ylabel(HYPERPARAMETERS[i], fontsize=7)
            ax.tick_params(labelsize=5)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
