"""One trial, the sequence every study runs: configure, reset, execute.

:func:`run_trial` is the only place that sequence is written. The campaigns (every
engine), the gait search's probes, the transition model's responses, the convergence
study and the navigation study's steps all call it with the executor settings of the
campaign they serve (:class:`~.executor.ExecutorSettings`, taken from the campaign
config), so a gait is searched, modelled and evaluated alike. What a caller adds around
it is its own: the campaign logs and records the trial, the search measures a margin
(through its backend), the model a displacement and a heading (``ready`` and the state
at the end).

Outcomes: those of :class:`~.executor.TrialResult` (success, failure, timeout, rejected,
aborted) and ``infeasible`` -- the sampled robot cannot stand on the start face, a
property of the sample, never counted. ``rejected`` here: the backend refused the
configuration. ``aborted``: a fault of the run (its reason begins with the fault class,
:func:`~.backend.fault_reason`), never a result.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from tensegrity_eval.trial.backend import Backend, BackendError, LinkLost, NotStanding, RobotFault, fault_reason
from tensegrity_eval.trial.executor import ExecutorSettings, GaitExecutor, TrialResult
from tensegrity_eval.trial.gait import Gait


@dataclass(frozen=True)
class Trial:
    """What one trial runs: ``gait`` after configuring the backend with ``values`` (the
    sample's parameters in SI units, the start face, the actuation design) and placing
    the robot on the start face. ``values`` None: the robot as it stands, neither
    configured nor placed (a step of a navigation run)."""

    gait: Gait
    values: Mapping[str, Any] | None


def run_trial(trial: Trial, backend: Backend, settings: ExecutorSettings,
              ready: Callable[[], None] | None = None) -> TrialResult:
    """Configure ``backend`` with ``trial.values``, place the robot (reset) and run the
    gait with ``settings``; ``ready()`` is called once the robot stands on its start face,
    before the gait starts. Never raises for what the robot or the sample does: a
    refused configuration is ``rejected``, a start face not held ``infeasible``, a lost
    link (a diverged twin included) or a fault of the robot during the reset
    ``aborted``."""
    if trial.values is not None:
        try:
            backend.configure(trial.values)
        except LinkLost as e:
            return TrialResult("aborted", fault_reason(e), "unknown")
        except BackendError as e:
            return TrialResult("rejected", str(e), "none")
        try:
            backend.reset()
        except NotStanding as e:
            # the sampled robot cannot stand on the start face: the sample is infeasible,
            # which says nothing about the gait
            return TrialResult("infeasible", f"start face not held: {e}", "none")
        except LinkLost as e:
            return TrialResult("aborted", fault_reason(e), "unknown")
        except BackendError as e:  # not the sample's doing: a fault of the run
            return TrialResult("aborted", fault_reason(RobotFault(str(e))), "unknown")
    if ready is not None:
        ready()
    return GaitExecutor(backend, settings).run(trial.gait)
