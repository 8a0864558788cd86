"""``tensegrity-eval calibrate-check``'s work: simulation-based calibration on a bank
(:mod:`tensegrity_eval.calibration.validation`), and what a lab reads of it:
``summary.md`` (per hyperparameter the rank histogram's chi-square p, the 90 % interval
coverage, the mean contraction, each against the criteria of docs/calibration.md; the
prediction of the gaits not run), ``robots.csv``, ``predictions.csv`` and ``ranks.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from tensegrity_eval import code_version
from tensegrity_eval.calibration.inference import CalibrationSettings, Model
from tensegrity_eval.calibration.model import HYPERPARAMETERS, UNITS, Prior
from tensegrity_eval.calibration.observations import bank_from_trials
from tensegrity_eval.calibration.run import read_trials, write_csv
from tensegrity_eval.calibration.validation import SbcResult, SbcSettings, run_sbc
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.trial.gait import GaitLibrary

#: A rank histogram is uniform when its chi-square p exceeds this (issue 35).
P_MIN = 0.01
#: A 90 % interval's coverage is right inside this band (issue 35; 200 robots give a
#: binomial sd of 0.021).
COVERAGE_BAND = (0.85, 0.95)


@dataclass(frozen=True)
class CheckResult:
    """A check's result, its verdicts and where it wrote them."""

    sbc: SbcResult
    failed: list[str]
    files: dict[str, Path]
    wall_s: float


def verdicts(result: SbcResult) -> list[str]:
    """The criteria a check fails, one line each (empty: it passes)."""
    out = []
    for name, p, cov in zip(HYPERPARAMETERS, result.chi_square_p(), result.coverage(), strict=True):
        if not p > P_MIN:
            out.append(f"{name}: rank histogram not uniform (chi-square p {p:.3g} <= {P_MIN})")
        if not COVERAGE_BAND[0] <= cov <= COVERAGE_BAND[1]:
            out.append(f"{name}: 90 % interval coverage {cov:.3f} outside "
                       f"[{COVERAGE_BAND[0]}, {COVERAGE_BAND[1]}]")
    return out


def run_check(banks: Sequence[str | Path], out: str | Path, library: GaitLibrary,
              prior_config: str | None, settings: CalibrationSettings, sbc: SbcSettings,
              workers: int = 1, progress: Callable[[int, int], None] | None = None) -> CheckResult:
    """The check on the bank of ``banks`` under the prior of ``prior_config``; its files
    in ``out``."""
    t0 = time.perf_counter()
    prior = Prior(load_config("robustness", prior_config).marginals)
    model = Model(bank_from_trials(read_trials(banks), library), prior, settings)
    result = run_sbc(model, sbc, progress=progress, workers=workers)
    failed = verdicts(result)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"summary": out / "summary.md", "robots": out / "robots.csv",
             "predictions": out / "predictions.csv", "ranks": out / "ranks.png"}
    files["robots"].write_text(write_csv(_robot_rows(result)))
    preds = [{"robot": i, "gait_id": g, "true": p[0], "mean": p[1], "low": p[2], "high": p[3],
              "prior_mean": p[4]} for i, r in enumerate(result.robots)
             for g, p in sorted(r.predictions.items())]
    if preds:
        files["predictions"].write_text(write_csv(preds))
    else:
        del files["predictions"]
    rank_plot(result, files["ranks"])
    wall = time.perf_counter() - t0
    files["summary"].write_text(check_markdown(result, model, failed, wall, prior_config))
    return CheckResult(result, failed, files, wall)


def _robot_rows(result: SbcResult) -> list[dict]:
    rows = []
    for i, r in enumerate(result.robots):
        row: dict = {"robot": i, "ess": r.ess}
        for j, name in enumerate(HYPERPARAMETERS):
            row[f"{name}_truth"] = float(r.truth[j])
            row[f"{name}_pit"] = float(r.pit[j])
            row[f"{name}_covered"] = int(r.covered[j])
            row[f"{name}_contraction"] = float(r.contraction[j])
        rows.append(row)
    return rows


def check_markdown(result: SbcResult, model: Model, failed: Sequence[str], wall: float,
                   prior_config: str | None) -> str:
    s = result.settings
    n_bank = len(model.bank.gait_ids)
    ess = np.array([r.ess for r in result.robots])
    md = ["# Simulation-based calibration of the calibration", "",
          f"At commit {code_version()}: {len(result.robots)} robots drawn from the prior "
          f"({prior_config or 'the shipped robustness config'}), each an experiment of "
          f"{len(result.gaits)} gaits ({', '.join(map(str, result.gaits))}) x {s.repeats} repeats "
          f"simulated from the bank's surrogates ({n_bank} twin trials of "
          f"{len(model.bank.gaits())} gaits) and calibrated with {model.settings.draws} draws "
          f"(effective: median {np.median(ess):.0f}, least {ess.min():.0f}); {wall:.0f} s.", "",
          "## Per hyperparameter", "",
          f"The posterior CDF at the truth (its rank) in {s.bins} bins: uniform if the "
          f"inference is right (chi-square p > {P_MIN}); the 90 % interval's coverage of the "
          f"truth within {COVERAGE_BAND[0]}-{COVERAGE_BAND[1]}; the mean contraction "
          "(1 - posterior / prior variance): near 0, what these experiments cannot determine.", "",
          "| hyperparameter | unit | rank histogram | chi-square p | 90 % coverage | mean contraction | verdict |",
          "|---|---|---|---|---|---|---|"]
    hist, p, cov, con = result.histograms(), result.chi_square_p(), result.coverage(), result.contraction()
    for j, name in enumerate(HYPERPARAMETERS):
        ok = p[j] > P_MIN and COVERAGE_BAND[0] <= cov[j] <= COVERAGE_BAND[1]
        md.append(f"| {name} | {UNITS[name]} | {' '.join(str(int(c)) for c in hist[j])} | "
                  f"{p[j]:.3f} | {cov[j]:.3f} | {con[j]:.2f} | {'ok' if ok else 'FAILS'} |")
    mae, mae_prior, pcov = result.prediction_errors()
    if np.isfinite(mae):
        md += ["", "## The gaits the experiments did not run", "",
               "In this world a robot's true robustness is the surrogates' (the check tests "
               "the inference, not the surrogates' fidelity to the twin):", "",
               f"* mean absolute error of the calibrated robustness: {mae:.3f} (the prior's: "
               f"{mae_prior:.3f}, {mae / mae_prior:.2f} x);",
               f"* its 90 % interval holds the true robustness {pcov:.3f} of the time."]
    md += ["", "## Verdict", ""]
    md += [f"* {f}" for f in failed] if failed else ["Every criterion holds."]
    md += ["", "![rank histograms](ranks.png)", ""]
    return "\n".join(md)


def rank_plot(result: SbcResult, path: Path) -> None:
    """Each hyperparameter's rank histogram, with the band a uniform one stays inside 99 %
    of the time (binomial per bin)."""
    import matplotlib  # matplotlib: only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = result.histograms()
    n, b = len(result.robots), result.settings.bins
    lo, hi = stats.binom.ppf([0.005, 0.995], n, 1.0 / b)
    fig, axes = plt.subplots(1, len(HYPERPARAMETERS), figsize=(2.4 * len(HYPERPARAMETERS), 2.4),
                             sharey=True)
    for ax, name, h in zip(axes, HYPERPARAMETERS, hist, strict=True):
        ax.axhspan(lo, hi, color="0.88")
        ax.axhline(n / b, color="0.5", lw=0.8)
        ax.bar((np.arange(b) + 0.5) / b, h, width=1.0 / b, color="C0", edgecolor="white")
        ax.set_title(name, fontsize=8)
        ax.set_xlabel("posterior CDF at the truth", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0].set_ylabel("robots", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
