"""Trial records as flat string maps (MCAP metadata, DiagnosticStatus values).

Pure Python, no ROS import: the offline core (campaign, trial logs, report) reads and
writes trial records through this module without loading any message package.
Floats are written with ``repr`` (the shortest string that round-trips exactly), so the
conversion is lossless.
"""
from __future__ import annotations

from typing import Mapping

from .interfaces import InterfaceError, TrialRecord

_TRIAL_STR = ("campaign", "trial_id", "start_face", "expected_face", "final_face", "outcome",
              "reason", "code_version", "backend")
_TRIAL_FLOAT = ("travel", "duration", "sim_duration")
_PARAM_PREFIX = "param."


def format_float(x: float) -> str:
    """``repr`` of the float: the shortest text that reads back as the same number."""
    return repr(float(x))


def parse_float(key: str, s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise InterfaceError(f"value of {key!r} is not a number: {s!r}") from None


def trial_to_metadata(rec: TrialRecord) -> dict[str, str]:
    """Flat string map (MCAP metadata, DiagnosticStatus values)."""
    d = {k: str(getattr(rec, k)) for k in _TRIAL_STR}
    d.update({k: format_float(getattr(rec, k)) for k in _TRIAL_FLOAT})
    d["gait_id"] = str(int(rec.gait_id))
    d["seed"] = str(int(rec.seed))
    d.update({_PARAM_PREFIX + k: format_float(v) for k, v in rec.parameters.items()})
    return d


def trial_from_metadata(d: Mapping[str, str]) -> TrialRecord:
    missing = [k for k in (*_TRIAL_STR, *_TRIAL_FLOAT, "gait_id", "seed") if k not in d]
    if missing:
        raise InterfaceError(f"trial record lacks {', '.join(missing)}")
    try:
        gait_id, seed = int(d["gait_id"]), int(d["seed"])
    except ValueError:
        raise InterfaceError("trial record gait_id and seed must be integers") from None
    # field by field (each with its type): _TRIAL_STR, then _TRIAL_FLOAT; keep in step
    return TrialRecord(
        campaign=d["campaign"], trial_id=d["trial_id"], start_face=d["start_face"],
        expected_face=d["expected_face"], final_face=d["final_face"], outcome=d["outcome"],
        reason=d["reason"], code_version=d["code_version"], backend=d["backend"],
        travel=parse_float("travel", d["travel"]),
        duration=parse_float("duration", d["duration"]),
        sim_duration=parse_float("sim_duration", d["sim_duration"]),
        gait_id=gait_id, seed=seed,
        parameters={k[len(_PARAM_PREFIX):]: parse_float(k, v) for k, v in d.items()
                    if k.startswith(_PARAM_PREFIX)})
