"""The policy run on its own transition model, without the grid (positions and headings
exact): what it predicts, checked by simulation; and what it does on model robots whose
gait outcomes *persist*, as a sampled twin robot's do.

The policy (and every planner) takes each try of a gait as a fresh draw with the gait's
success rate p. A sampled robot is one fixed parameter set, on which a gait that failed
once fails again. :func:`rollouts` draws the model's outcomes in three ways:

* ``try``: every try a fresh draw (the policy's own assumption: its prediction);
* ``gait``: one uniform u per robot and directional gait, drawn at its first try; the
  gait succeeds wherever ``u < p`` (p at the slope direction of that try), and fails the
  same way everywhere else (a second uniform per gait picks the failure end);
* ``robot``: one u per robot for every gait: a robot that fails a likely gait fails the
  less likely ones too (the five parameters act on all gaits at once; the extreme).

With ``drop_failed`` a gait that left the robot on its face is not tried again from that
face, as :func:`~tensegrity_eval.planning.navigation.navigate` does. A run ends when it
arrives (within the tolerance), at the step limit, where the policy gives up, or on a
state outside the policy's window (counted: a navigation would solve a new window
there).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tensegrity_eval.analysis.stats import wilson_interval
from tensegrity_eval.planning.model import PlannerError, TransitionModel
from tensegrity_eval.planning.planner import State
from tensegrity_eval.planning.policy import Policy

#: how a model robot's gait outcomes are drawn (the module says what each means)
PERSISTENCE = ("try", "gait", "robot")


@dataclass
class Rollouts:
    """Model robots run by a policy: the gaits of the runs that arrived, and how the
    others ended."""

    runs: int
    arrived: list[int] = field(default_factory=list)  #: gaits of each run that arrived
    ended: dict[str, int] = field(default_factory=dict)  #: the others: why -> runs

    @property
    def rate(self) -> float:
        return len(self.arrived) / self.runs if self.runs else math.nan

    def interval(self) -> tuple[float, float]:
        """95 % Wilson interval of the arrival rate."""
        return wilson_interval(len(self.arrived), self.runs)


class _Robot:
    """The uniforms that decide one model robot's outcomes under ``persistence``."""

    def __init__(self, persistence: str, rng: np.random.Generator):
        self.persistence, self.rng = persistence, rng
        self.shared = (rng.random(), rng.random()) if persistence == "robot" else None
        self.per_gait: dict[int, tuple[float, float]] = {}

    def draw(self, gait: int) -> tuple[float, float]:
        """(u deciding success, v picking the failure end) for a try of ``gait``."""
        if self.persistence == "try":
            return self.rng.random(), self.rng.random()
        if self.shared is not None:
            return self.shared
        if gait not in self.per_gait:
            self.per_gait[gait] = (self.rng.random(), self.rng.random())
        return self.per_gait[gait]


def rollouts(pol: Policy, model: TransitionModel, start: State, goal: Sequence[float],
             runs: int, step_limit: int, persistence: str = "try", drop_failed: bool = False,
             seed: int = 0) -> Rollouts:
    """``runs`` model robots from ``start`` to ``goal`` [m] under ``pol``, each at most
    ``step_limit`` gaits, their outcomes drawn by ``persistence`` (:data:`PERSISTENCE`)."""
    if persistence not in PERSISTENCE:
        raise PlannerError(f"persistence {persistence!r}: use one of {', '.join(PERSISTENCE)}")
    rng = np.random.default_rng(seed)
    out = Rollouts(runs)
    tol = pol.planner.tolerance
    for _ in range(runs):
        robot, s = _Robot(persistence, rng), start
        failed: set[tuple[str, int]] = set()
        why = "step limit"
        for k in range(step_limit + 1):
            if math.hypot(s.xy[0] - goal[0], s.xy[1] - goal[1]) <= tol:
                out.arrived.append(k)
                why = ""
                break
            if k == step_limit:
                break
            if pol.index(s) is None:
                why = "left the window"
                break
            gid = pol.action(s, frozenset(failed))
            if gid is None:
                why = "policy gives up"
                break
            t = next(o for o in model.options(s.face, s.heading) if o.source_id == gid)
            u, v = robot.draw(gid)
            if u < t.p:
                face, head, d = t.next_face, t.next_heading, t.displacement
            else:
                face, head, d = _failure_end(t, s, v)
            if face == s.face and drop_failed:
                failed.add((s.face, gid))
            if face not in pol.faces:
                why = "left the window"
                break
            s = State(face, head, (s.xy[0] + float(d[0]), s.xy[1] + float(d[1])))
        if why:
            out.ended[why] = out.ended.get(why, 0) + 1
    return out


def _failure_end(t, s: State, v: float) -> tuple[str, float, np.ndarray]:
    """The failure end of transition ``t`` from ``s`` that uniform ``v`` picks by the
    ends' shares; a gait never seen failing stays put."""
    if not t.failures:
        return s.face, s.heading, np.zeros(2)
    shares = np.cumsum([f.share for f in t.failures])
    f = t.failures[min(int(np.searchsorted(shares, v * shares[-1], side="right")),
                       len(t.failures) - 1)]
    return f.face, f.heading, f.displacement
