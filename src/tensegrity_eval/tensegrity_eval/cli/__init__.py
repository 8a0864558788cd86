"""``tensegrity-eval``: the evaluation command line.

Sub-commands:

* ``campaign {sensitivity,robustness}`` -- run a campaign through the ROS graph (or, with
  ``--executor local|dask``, on in-process twins: the same trials), log every trial to
  MCAP, write the report (docs/campaign.md);
* ``report DIR`` -- rebuild every table and figure from a campaign's MCAP logs (each log
  validated; bad ones are moved to trials/corrupt/);
* ``compare EXPERIMENT SIMULATION`` -- hardware vs twin success rates (Fisher test);
* ``calibrate EXPERIMENT... --bank BANK...`` -- the robot's own uncertainty from its
  repeated trials and the calibrated robustness of every gait (docs/calibration.md);
* ``calibrate-check --bank BANK...`` -- simulation-based calibration of that inference:
  rank histograms and interval coverage on robots drawn from the prior;
* ``replay FILE`` -- republish a trial's messages with their timing;
* ``render FILE --out trial.gif`` -- draw a trial from its log alone (robot in 3-D,
  touching face, actuator lengths over time);
* ``plan`` / ``plan-model`` / ``navigate`` / ``navigate-study`` / ``navigate-compare`` --
  long-distance rolling (docs/navigation.md);
* ``gaits list`` / ``gaits search`` -- the gait library, and its search in the twin;
* ``study`` -- the robustness campaign of the study set through the ROS graph, the
  paper's findings F1-F3 tested with statistics, robustness vs uncertainty magnitude,
  Sobol' indices vs the tornado ranking, and the samples a user needs (docs/study/);
* ``model-form --gait N`` -- how much of a gait's robustness is the model: friction,
  rolling resistance, contact softness and the mass model one at a time next to the five
  parameters, Sobol' total indices with ``--sobol`` (docs/parameters.md);
* ``convergence`` -- time-step convergence of trial outcomes (docs/simulation.md);
* ``smoke`` -- a short run of the embedded PyBullet twin: settle on a start face at
  design parameters, extend/shorten some actuators, return them to 200 mm, and print
  which face the robot rests on after each phase and how far the centroid travelled.
"""
from __future__ import annotations

import argparse
import signal
import sys

from tensegrity_eval.cli import (calibrate, calibrate_check, campaign, compare, convergence, engines,
                                gaits, model_form, navigate, navigate_compare, navigate_study, plan, plan_model, render,
                                replay, report, smoke, study)
from tensegrity_eval.cli.campaign import CAMPAIGN_FLAGS
from tensegrity_eval.cli.common import CliError

__all__ = ["CAMPAIGN_FLAGS", "COMMANDS", "CliError", "build_parser", "main"]

#: The command modules, in the order ``--help`` lists them: each has ``add_parser(sub)``
#: (its arguments; ``set_defaults(func=run)``, ``resumes=True`` for one whose finished
#: trials a stop signal leaves for the same command to resume -- a campaign, a study) and
#: ``run(args) -> exit status``. A new command is a module here and one entry below.
COMMANDS = (smoke, gaits, campaign, convergence, study, model_form, report, compare, calibrate,
            calibrate_check, engines, replay, render, plan_model, plan, navigate, navigate_study,
            navigate_compare)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tensegrity-eval", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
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
        print(f"tensegrity-eval {args.command}: stopped by {stop.name}; "
              + ("finished trials are kept: run the same command again to resume"
                 if getattr(args, "resumes", False) else
                 "it does not resume: the same command starts it again"), file=sys.stderr)
        return stop.exit_code(130)
    finally:
        if stop.signum is not None:  # on the way out: a late signal must not kill it
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
        else:
            stop.restore()

