"""A campaign on the MuJoCo engine (issue 23, item 2): the same trials bit for bit
through the ROS graph (sim nodes started with physics:=mujoco) and in-process on 1 and
2 worker processes; every log says which engine ran it; a resume on another engine is
refused; and two engines' campaigns compare trial by trial (crossengine)."""
from __future__ import annotations

import math

import pytest

from conftest import run_small_campaign
from tensegrity_eval.campaigns.config import CampaignError
from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.analysis.crossengine import CrossEngineError, compare, mcnemar_exact
from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files

pytestmark = [pytest.mark.ros, pytest.mark.slow]

@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mujoco")
    return {key: run_small_campaign(base / "-".join(map(str, key)), *key, physics="mujoco")
            for key in (("graph", 2), ("local", 1), ("local", 2))}


def test_a_mujoco_campaign_is_bit_identical_through_the_graph_and_in_process(runs):
    tables = {k: (out / "results.csv").read_bytes() for k, out in runs.items()}
    assert len(set(tables.values())) == 1, tables
    outcomes = {o.record.outcome for o in load_outcomes(runs[("graph", 2)] / "trials")}
    assert "success" in outcomes  # not a table of failures


def test_every_trial_log_names_the_engine_it_ran_on(runs):
    for out in runs.values():
        for p in trial_files(out / "trials"):
            assert read_trial_metadata(p)[1]["physics"] == "mujoco"


def test_resuming_a_mujoco_campaign_on_pybullet_is_refused(runs, tmp_path):
    import shutil

    out = tmp_path / "resume"
    shutil.copytree(runs[("local", 1)], out)
    with pytest.raises(CampaignError, match="run on physics 'mujoco', not 'pybullet'"):
        run_small_campaign(out, "local", 1, physics="pybullet")


def test_two_engines_compare_trial_by_trial(runs, tmp_path):
    pyb = run_small_campaign(tmp_path / "pybullet", "local", 2, physics="pybullet")
    a = load_outcomes(pyb / "trials")
    b = load_outcomes(runs[("local", 2)] / "trials")
    ea, eb, rows = compare(a, b)
    assert (ea, eb) == ("pybullet", "mujoco") and [r.gait_id for r in rows] == [1, 10]
    for r in rows:
        # the counts add up: every trial counted on both either agrees or differs
        assert 0 <= r.agree <= r.both_counted <= 3
        # a trial that succeeds on one engine only is a disagreement
        assert r.only_a + r.only_b <= r.both_counted - r.agree
        (sa, na), (sb, nb) = r.rate
        assert sa - sb == r.only_a - r.only_b or na != nb or na != r.both_counted
        assert 0.0 <= r.p_mcnemar <= 1.0
    with pytest.raises(CrossEngineError, match="both campaigns ran on mujoco"):
        compare(b, b)


def test_the_exact_mcnemar_test_is_the_binomial_of_the_discordant_pairs():
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 6) == pytest.approx(2 * 0.5 ** 6)
    assert mcnemar_exact(3, 3) == 1.0
    assert math.isclose(mcnemar_exact(1, 9), mcnemar_exact(9, 1))
