"""What the commands share: the user-error class, the common flags and the parsers of
the values several commands take (gait lists, goals, budgets, transition models)."""
from __future__ import annotations

import argparse
import sys


class CliError(Exception):
    """A user error on the command line."""


_DEFAULT = object()


def physics_flag(parser, both: bool = False, help: str | None = None,
                 default: object = _DEFAULT) -> None:
    """``--physics``: the twin's engine (one of tensegrity_sim.registry's, read when the
    parser is built: a registered engine is a choice); ``both`` runs the command on each of
    the two compared engines and compares them. ``help`` replaces the flag's text after
    "the twin's physics engine"; ``default`` (the registry's default engine) may be None
    (the command then takes its config's)."""
    from tensegrity_sim.registry import COMPARED_ENGINES, DEFAULT_ENGINE, ENGINE_NAMES

    choices = tuple(ENGINE_NAMES) + (("both",) if both else ())
    default = DEFAULT_ENGINE if default is _DEFAULT else default
    text = help or (f"default {DEFAULT_ENGINE}; docs/simulation.md"
                    + (f"; both: run on {' and '.join(COMPARED_ENGINES)} and compare them "
                       "trial by trial" if both else ""))
    parser.add_argument("--physics", choices=choices, default=default,
                        help=f"the twin's physics engine ({text})")


class OldExecutorFlag(argparse.Action):
    """``--engine``: the old name of ``--executor``, taken and said to be old (on stderr,
    once): the physics engine is ``--physics``."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: --engine is the old name of --executor (where the trials run; "
              "the physics engine is --physics): taken as --executor " + str(values),
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def executor_flag(parser, in_process_only: bool = False, what: str = "the trials") -> None:
    """``--executor``: where ``what`` run (tensegrity_eval.runtime.executors.EXECUTORS;
    ``in_process_only``: the in-process ones), the first the default; ``--engine`` is kept
    as its alias and says so."""
    from tensegrity_eval.runtime.executors import EXECUTORS

    choices = tuple(e for e in EXECUTORS if EXECUTORS[e].in_process or not in_process_only)
    default = choices[0]
    parser.add_argument("--executor", choices=choices, default=default,
                        help=f"where {what} run: " + "; ".join(
                            f"{EXECUTORS[e].name} = {EXECUTORS[e].description}"
                            + (" (default)" if e == default else "") for e in choices)
                        + ". All give the same trials for the same config and seed")
    parser.add_argument("--engine", dest="executor", choices=choices, action=OldExecutorFlag,
                        help="the old name of --executor")


def physics_suffix(physics: str) -> str:
    """`` --physics NAME`` for a command line that reproduces a run, "" on the default
    engine (a recorded command names the engine only where it is not the default)."""
    from tensegrity_sim.registry import DEFAULT_ENGINE

    return "" if physics == DEFAULT_ENGINE else f" --physics {physics}"


def gait_list(text: str | None) -> list[int] | None:
    """``--gaits 1,2,10`` -> [1, 2, 10]; None (not given) -> None: all gaits."""
    if text is None:
        return None
    if not text.strip():
        raise CliError("--gaits is empty: give gait ids like 1,2,10 (or leave it out for all)")
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--gaits {text!r}: give gait ids like 1,2,10") from None


def goal(text: str) -> tuple[float, float]:
    """``--goal X,Y`` [m] -> (X, Y)."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"--goal {text!r}: give X,Y in metres, e.g. 1.0,0.0") from None
    return x, y


def model(path: str | None):
    """The transition model at ``path`` (None: the packaged one)."""
    from tensegrity_eval.nodes.navigator_node import default_model_path
    from tensegrity_eval.planning.model import TransitionModel

    return TransitionModel.load(path or default_model_path())


def budget(seconds: float) -> float:
    """``--budget`` [s]: > 0, inf for none."""
    import math

    if not (seconds > 0):  # NaN too
        raise CliError(f"--budget {seconds:g} s: give a time in seconds > 0 (or inf)")
    return math.inf if math.isinf(seconds) else float(seconds)


def planning_progress(p) -> None:
    """A search that takes a while says where it stands, on stderr (planner.SearchProgress)."""
    print(p.line(), file=sys.stderr, flush=True)
