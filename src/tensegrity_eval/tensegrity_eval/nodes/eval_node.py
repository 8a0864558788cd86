"""ROS 2 evaluation node: runs a campaign against sim nodes (or the hardware node).

``ros2 run tensegrity_eval eval_node --ros-args -p analysis:=robustness -p workers:=2``

Parameters (:func:`eval_parameters`, declared with descriptors, read-only: read at
start): ``analysis`` (a campaign kind of :data:`tensegrity_eval.campaigns.analyses.ANALYSES`), ``config`` (YAML
path, optional), ``out`` (output directory), ``workers`` (parallel sim nodes),
``namespaces`` (robots to use; empty = start ``workers`` sim nodes in namespaces
/tensegrity_w0.. itself), ``samples`` (overrides the config when > 0), ``gaits`` (ids;
empty = config). The
campaign runs on this node, so ``ros2 param list /eval_node`` shows them meanwhile.
Running sim nodes given in ``namespaces`` are switched to the campaign's stepping mode
for the campaign; every parameter it changed on them is set back afterwards.

The node only wires ROS: the campaign, the executor and the logs are plain modules, and
the graph orchestration (sim workers, backends, the campaign run) is :mod:`.graph`.
"""
from __future__ import annotations

import os
import signal
import sys
import typing
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml
from rclpy.node import Node

from tensegrity_msgs_py.interfaces import OPERATOR_QOS
from tensegrity_msgs_py.node_params import usage, wants_help
from tensegrity_msgs_py.settings import Setting, Settings
from tensegrity_msgs_py.stop import init_rclpy, shutdown_rclpy

from tensegrity_eval.campaigns.analyses import ANALYSES, plan
from tensegrity_eval.campaigns.campaign import warn_unstable
from tensegrity_eval.campaigns.config import CAMPAIGN_SETTINGS
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.logs.mcaplog import read_trial_record
from tensegrity_eval.nodes.progress import (CANCEL_SERVICE, PROGRESS_TOPIC, RESULT_TOPIC,
                                            progress_at_start, stopped_text, to_json)
from tensegrity_eval.runtime.graph import run_campaign


def eval_parameters() -> tuple[Setting, ...]:
    """The eval node's parameters (all read when it starts: read-only); ``analysis``
    offers the campaign kinds registered in :data:`tensegrity_eval.campaigns.analyses.ANALYSES`."""
    return (
        Setting("analysis", "robustness", "the campaign to run", choices=tuple(ANALYSES),
                read_only=True),
        Setting("config", "", "campaign YAML file ('' = the defaults, "
                "tensegrity_eval/config/campaign.yaml)", read_only=True),
        Setting("out", "", "output directory (trials/, report.md; '' = out/<campaign name>); "
                "an interrupted campaign resumes there", read_only=True),
        replace(CAMPAIGN_SETTINGS["workers"], doc="parallel sim nodes this node starts (when "
                "namespaces is empty; 0 = one per core)", read_only=True),
        replace(CAMPAIGN_SETTINGS["samples"], default=0, low=0, doc="robustness: samples of "
                "the uncertain parameters (0 = the config's)", read_only=True),
        Setting("gaits", [0], "gait ids to run ([0] = the config's)", read_only=True),
        Setting("namespaces", [""], "namespaces of running sim or hw nodes to use ([''] = "
                "start workers sim nodes)", read_only=True),
    )


def __getattr__(name: str) -> Any:
    """``EVAL_PARAMETERS``: :func:`eval_parameters` as the registry stands now."""
    if name == "EVAL_PARAMETERS":
        return eval_parameters()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class LaunchArgumentError(ValueError):
    """A launch argument's text that is not a value of its parameter's type."""


def parse_launch_argument(name: str, text: str, kind: Any) -> Any:
    """A launch argument (text) as the eval_node parameter's value of type ``kind``
    (``str``, ``int``, ``List[int]``, ``List[str]``). A list is written as a YAML list
    (``'[1, 10]'``) or comma-separated (``1,10``, ``/w0,/w1``); an empty text is the
    empty list. Raises :class:`LaunchArgumentError` naming the argument and the forms."""
    text = str(text).strip()
    if typing.get_origin(kind) is list:
        (item,) = typing.get_args(kind)
        if text.startswith("["):
            try:
                raw = yaml.safe_load(text)
            except yaml.YAMLError:
                raw = None
            if not isinstance(raw, list):
                raise LaunchArgumentError(f"{name}:={text!r} is not a list (write 1,10 or "
                                          "'[1, 10]')")
        else:
            raw = [t.strip() for t in text.split(",")] if text else []
        if not raw:  # nothing given: the parameter's default ([0] / ['']: the config's)
            return list(next(p.default for p in eval_parameters() if p.name == name))
        try:
            return [_item(t, item) for t in raw]
        except ValueError:
            what = "integers" if item is int else "names"
            raise LaunchArgumentError(f"{name}:={text!r} is not a list of {what} (write "
                                      + ("1,10 or '[1, 10]')" if item is int else
                                         "/w0,/w1 or \"['/w0', '/w1']\")")) from None
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise LaunchArgumentError(f"{name}:={text!r} is not an integer") from None
    return text


def _item(value: Any, kind: type) -> Any:
    if kind is int:
        if isinstance(value, bool) or isinstance(value, float):
            raise ValueError(value)
        return int(value)
    return "" if value is None else str(value)


def settings_markdown() -> str:
    """The docs table of the eval node's parameters."""
    return Settings(eval_parameters()).markdown()


class EvalNode(Node):
    """Declares the campaign parameters; :func:`main` runs the campaign they describe."""

    def __init__(self):
        super().__init__("eval_node")
        for p in eval_parameters():
            self.declare_parameter(p.name, p.default, p.descriptor())

    def progress_interface(self, config, out: str) -> "ProgressInterface":
        """``~/progress``, ``~/result`` and ``~/cancel`` for the campaign about to run."""
        return ProgressInterface(self, config, out)

    def settings(self) -> dict[str, Any]:
        g = self.get_parameter
        gaits = [int(i) for i in g("gaits").value if int(i) > 0]
        return {"analysis": g("analysis").value, "config": g("config").value or None,
                "out": g("out").value, "namespaces": [n for n in g("namespaces").value if n],
                "overrides": {"workers": int(g("workers").value),
                              "samples": int(g("samples").value) or None,
                              "gaits": gaits or None}}


class ProgressInterface:
    """The campaign's feedback, result and cancel on the eval node
    (:mod:`tensegrity_eval.nodes.progress`: why not an action)."""

    def __init__(self, node: Node, config, out: str):
        from std_msgs.msg import String
        from std_srvs.srv import Trigger


        self._String = String
        self.cancelled = False  #: a ``~/cancel`` request stopped the campaign
        latched = OPERATOR_QOS.to_rclpy()  # reliable, transient_local, depth 1
        self._pub = node.create_publisher(String, PROGRESS_TOPIC, latched)
        self._result = node.create_publisher(String, RESULT_TOPIC, latched)
        node.create_service(Trigger, CANCEL_SERVICE, self._on_cancel)
        ids = {s.trial_id for s in plan(config)}
        self._trials = Path(out) / "trials"
        self.progress = progress_at_start(ids, self._trials, read_trial_record)
        #: the planned trials counted so far: on disk at the start, reported since
        self._ids = ids
        self._counted = {p.stem for p in self._trials.glob("*.mcap") if p.stem in ids} \
            if self._trials.is_dir() else set()
        self._publish()

    def _publish(self) -> None:
        self._pub.publish(self._String(data=to_json(self.progress)))

    def trial(self, outcome) -> None:
        if outcome.path is not None:  # an aborted trial runs again: not done
            self._counted.add(outcome.record.trial_id)
            self.progress.add(outcome.record.outcome)
            self._publish()

    def finish(self, summary) -> None:
        self.progress.state = "done" if summary.complete else "incomplete"
        self._publish()
        self._publish_result(summary.text("run eval_node again with the same parameters"))

    def stopped(self, signal_name: str) -> None:
        """The campaign was cancelled (``~/cancel``) or stopped by ``signal_name``:
        ``~/result`` says so and what was done, as :meth:`finish` does for a finished one."""
        self.progress.state = "stopped"
        self._count_unreported()
        self._publish()
        why = "cancelled through ~/cancel" if self.cancelled else f"stopped by {signal_name}"
        self._publish_result(stopped_text(self.progress, why,
                                          "start eval_node again with the same parameters"))

    def _count_unreported(self) -> None:
        """Count the trials whose logs were committed as the campaign stopped, before
        their outcome reached :meth:`trial` (a trial in flight when ~/cancel came): the
        result says what is on disk, not only what was reported."""
        for p in sorted(self._trials.glob("*.mcap")) if self._trials.is_dir() else ():
            if p.stem in self._ids and p.stem not in self._counted:
                try:
                    record = read_trial_record(p)
                except Exception:  # noqa: BLE001 - a bad file runs again on resume
                    continue
                self._counted.add(p.stem)
                self.progress.add(record.outcome)

    def _publish_result(self, text: str) -> None:
        from rclpy.duration import Duration

        self._result.publish(self._String(data=text))
        # the node is destroyed next: let the subscribers present have it first
        self._result.wait_for_all_acked(Duration(seconds=2.0))

    def _on_cancel(self, request, response):
        self.cancelled = True
        self.progress.state = "stopped"
        self._publish()
        # exactly the Ctrl-C path: finished trials kept, the campaign resumes
        os.kill(os.getpid(), signal.SIGINT)
        response.success = True
        response.message = ("stopping the campaign: every finished trial is kept; start "
                            "eval_node again with the same parameters to resume")
        return response


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 complete, 3 trials missing (see the summary), 2 bad parameters or
    an error, 128 + signal (130 SIGINT, 143 SIGTERM) interrupted: the trials logged so far
    are kept and the campaign resumes when started again with the same parameters. Any
    number of SIGINT/SIGTERM: the first stops the campaign (its trial threads end, the
    sim workers it started are stopped), the others are ignored until the clean-up is done.
    ``--help``/``-h`` (before ``--ros-args``) prints the parameters and exits 0 before
    rclpy is initialised: no node, no campaign, nothing written."""
    args = argv if argv is not None else sys.argv
    if wants_help(args):
        print(usage("eval_node", __doc__.split("\n\n", 1)[0], eval_parameters()))
        return 0
    stop = init_rclpy(args)
    node = None
    report: ProgressInterface | None = None
    try:
        with stop.raising():
            node = EvalNode()
            s = node.settings()
            config = load_config(s["analysis"], s["config"], s["overrides"])
            summary: list = []
            out = s["out"] or f"out/{config.campaign}"
            report = node.progress_interface(config, out)
            warn_unstable(config, node.get_logger().warning)
            # on the eval node itself: `ros2 param list /eval_node` shows what it runs
            _, files = run_campaign(config, out, s["namespaces"], summary=summary, node=node,
                                    on_trial=report.trial)
        report.finish(summary[0])
        print(summary[0].text("run eval_node again with the same parameters"))
        print(f"report: {files['report']}")
        return 0 if summary[0].complete else 3
    except KeyboardInterrupt:
        why = signal.Signals(stop.signum).name if stop.signum is not None else "interrupt"
        if report is not None:  # those waiting on ~/result learn it ended, and how far
            report.stopped(why)
        print(f"eval_node: stopped by {why}; start it again with the same parameters to "
            "resume the campaign", file=sys.stderr)
        return stop.exit_code(130)
    except Exception as e:  # noqa: BLE001 - a clear message, not a traceback, for users
        print(f"eval_node: {e}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        shutdown_rclpy(stop)


if __name__ == "__main__":
    sys.exit(main())
