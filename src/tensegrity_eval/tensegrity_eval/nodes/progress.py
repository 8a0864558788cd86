"""A campaign's progress as ROS topics and a cancel service on the eval node -- the nearest
ROS-native form of a campaign *action* with the interfaces a pip install has.

A ``ros2 action`` needs an action type (``.action``: goal, result, feedback), and none
of the installed interface wheels defines one that fits (action_msgs holds only the
protocol's own messages; example_interfaces, test_msgs and tf2_msgs have no pip wheel),
while a new one needs rosidl code generation and a C build that the pip-only toolchain
does not do. So the eval node offers the action's three parts separately:

* feedback: ``~/progress`` (``std_msgs/String``, JSON, latched): ``done``/``total``
  trials (those found on disk when it resumed included), ``successes``, ``failures``,
  ``infeasible``, ``rejected``, ``eta_s`` (this run's pace), ``state``
  (``running`` / ``done`` / ``stopped``);
* result: ``~/result`` (``std_msgs/String``, latched): the end-of-run summary text, the
  same the node prints; for a campaign cancelled (or stopped by a signal), that it was
  and what was done (:func:`stopped_text`);
* cancel: ``~/cancel`` (``std_srvs/Trigger``): stops the campaign exactly as Ctrl-C does
  (the node signals itself SIGINT): every finished trial's log is kept and the same
  command resumes; the node exits 130.

The goal is the node's parameters (``ros2 run ... eval_node --ros-args -p ...``, or the
campaign launch's arguments). The counting is a functional core (:class:`Progress`).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from tensegrity_msgs_py.interfaces import TrialOutcome

PROGRESS_TOPIC = "~/progress"
RESULT_TOPIC = "~/result"
CANCEL_SERVICE = "~/cancel"


@dataclass
class Progress:
    """Counts of a campaign run: ``total`` planned trials, ``before`` of them already on
    disk (``successes_before`` of those successful). Times in wall seconds."""

    total: int
    before: int = 0
    successes_before: int = 0
    started: float = field(default_factory=time.monotonic)
    outcomes: dict[str, int] = field(default_factory=dict)
    state: str = "running"

    @property
    def done(self) -> int:
        return self.before + sum(self.outcomes.values())

    def add(self, outcome: str) -> None:
        """One more finished trial (``outcome``: success, failure, infeasible, ...)."""
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds left at this run's pace (None before its first trial)."""
        ran = sum(self.outcomes.values())
        if ran == 0:
            return None
        elapsed = (time.monotonic() if now is None else now) - self.started
        return max(0.0, elapsed / ran * (self.total - self.done))

    def as_dict(self, now: float | None = None) -> dict:
        eta = self.eta_s(now)
        return {"state": self.state, "done": self.done, "total": self.total,
                "successes": self.successes_before + self.outcomes.get("success", 0),
                **{k: v for k, v in sorted(self.outcomes.items()) if k != TrialOutcome.SUCCESS},
                "eta_s": None if eta is None else round(eta, 1)}


def progress_at_start(total_ids: Iterable[str], trials_dir: Path,
                      read_record: Callable) -> Progress:
    """The progress of a campaign about to (re)start: the planned trials already logged
    in ``trials_dir`` count as done (their records read for the successes)."""
    ids = set(total_ids)
    before = successes = 0
    for p in sorted(Path(trials_dir).glob("*.mcap")) if Path(trials_dir).is_dir() else ():
        if p.stem not in ids:
            continue
        try:
            rec = read_record(p)
        except Exception:  # noqa: BLE001 - a bad file runs again; the campaign reports it
            continue
        before += 1
        successes += bool(rec.success)
    return Progress(total=len(ids), before=before, successes_before=successes)


def to_json(progress: Progress) -> str:
    return json.dumps(progress.as_dict())


def stopped_text(progress: Progress, why: str, hint: str) -> str:
    """``~/result`` of a campaign that did not finish: ``why`` (``cancelled through
    ~/cancel``, ``stopped by SIGTERM``) and what was done, from the progress counts (a
    stopped campaign has no summary: its running trials were cut short)."""
    ran = sum(progress.outcomes.values())
    now = ", ".join(f"{v} {k}" for k, v in sorted(progress.outcomes.items())) or "none"
    successes = progress.as_dict()["successes"]
    return "\n".join([
        f"campaign {why}: {progress.done} of {progress.total} planned trials logged "
        f"({progress.before} found on disk when it started, {ran} run now: {now}); "
        f"{successes} success(es) in all",
        f"INCOMPLETE: {progress.total - progress.done} planned trial(s) did not run; every "
        f"finished trial is kept: {hint} to resume"])
