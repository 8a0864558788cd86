"""The report of a hardware campaign works for any number of repeats (issue 21, item 2).

A hardware campaign samples no parameters: its "samples" are repeats of each gait on
the robot. The sampling section read the sampled parameters of every robustness trial
and crashed (``KeyError: 'tendon_stiffness'``) once a campaign had 3 or more repeats --
the README's own hardware campaign (``--samples 10``) always did, and so did ``report``.
"""
from __future__ import annotations

from pathlib import Path

from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.plans import trial_extra
from tensegrity_eval.cli import main as cli
from tensegrity_eval.logs.mcaplog import TrialLog
from tensegrity_eval.analysis.report import sampling_section
from tensegrity_eval.campaigns.analyses import write_report
from tensegrity_msgs_py import interfaces as I
from tensegrity_msgs_py.interfaces import TrialRecord
from tensegrity_eval.campaigns.plans import LoggedTrial


def _hardware_trials(trials: Path, repeats: int) -> list[LoggedTrial]:
    """Logs of a hardware campaign as run_trial writes them (records of the plan's
    repeats, a state message each), without a robot."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    config = load_config("robustness", overrides={"backend": "hw", "gaits": [1, 10],
                                                  "samples": repeats})
    out = []
    for k, spec in enumerate(plan(config)):
        g = spec.gait
        record = TrialRecord(campaign=config.campaign, trial_id=spec.trial_id,
                             gait_id=g.gait_id, start_face=g.start_face,
                             expected_face=g.expected_face,
                             final_face=g.expected_face if k % 2 else g.start_face,
                             parameters=spec.parameters, seed=config.seed,
                             outcome="success" if k % 2 else "failure", travel=0.1,
                             duration=10.0, sim_duration=10.0, backend="hw")
        extra = {**trial_extra(spec, config.analysis), "engine": "graph"}
        with TrialLog(trials / f"{spec.trial_id}.mcap") as log:
            log.write("/robot/" + I.ACTUATOR_STATE_TOPIC, "sensor_msgs/msg/JointState",
                      I.STATE_QOS, serialize_message(JointState()), k + 1)
            path = log.commit(record, extra)
        out.append(LoggedTrial(record, extra, path))
    return out


def test_the_sampling_section_of_a_hardware_campaign_says_nothing_was_sampled(tmp_path):
    outcomes = _hardware_trials(tmp_path / "trials", repeats=10)
    text = sampling_section(outcomes)
    assert "Hardware campaign (20 trial(s) on the robot): no parameter was sampled" in text
    assert "gait 1: 10, gait 10: 10" in text
    assert "Achieved rank correlation" not in text


def test_a_hardware_campaign_of_three_repeats_gets_its_report(tmp_path):
    outcomes = _hardware_trials(tmp_path / "trials", repeats=3)
    files = write_report(outcomes, tmp_path, title="robustness")
    report = files["report"].read_text()
    assert "no parameter was sampled" in report and "gait 1: 3, gait 10: 3" in report


def test_report_rebuilds_a_hardware_campaigns_report_from_its_logs(tmp_path, capsys):
    _hardware_trials(tmp_path / "trials", repeats=10)
    assert cli(["report", str(tmp_path)]) == 0
    assert "20 trials; report:" in capsys.readouterr().out
    assert "no parameter was sampled" in (tmp_path / "report.md").read_text()
