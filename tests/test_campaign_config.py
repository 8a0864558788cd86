"""Campaign configs are validated before any trial runs; a bad field is named."""
from __future__ import annotations

import pytest

from tensegrity_eval.campaigns.config import CampaignConfigError
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.campaigns.analyses import plan


def write(tmp_path, text: str):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_defaults_give_the_papers_robustness_campaign():
    c = load_config("robustness")
    # the study set: 15 gaits (no 5-actuator TO->TC gait whose every actuator matters)
    assert c.samples == 50 and len(c.gaits) == len(c.library.gaits) == 15
    assert c.sampler == "lhs-iman-conover"
    assert len(plan(c)) == 750
    assert len({t.trial_id for t in plan(c)}) == 750


def test_sensitivity_plan_runs_each_parameter_at_p10_and_p90_plus_one_design_run():
    c = load_config("sensitivity", overrides={"gaits": [1, 10]})
    trials = plan(c)
    assert len(trials) == 2 * (1 + 5 * 2)
    assert {t.percentile for t in trials} == {10.0, 50.0, 90.0}


@pytest.mark.parametrize("text,field", [
    ("sampels: 10\n", "sampels"),
    ("samples: 0\n", "samples"),
    ("samples: ten\n", "samples"),
    ("sampler: sobol\n", "sampler"),
    ("correlation: [[1, 0], [0, 1]]\n", "correlation"),
    ("correlation: [[1,2,0,0,0],[2,1,0,0,0],[0,0,1,0,0],[0,0,0,1,0],[0,0,0,0,1]]\n", "correlation"),
    ("gaits: [1, 99]\n", "gaits"),
    ("gaits: [1, 1]\n", "gaits"),
    ("gaits: some\n", "gaits"),
    ("percentiles: [10, 90]\n", "percentiles"),
    ("backend: gazebo\n", "backend"),
    ("workers: -1\n", "workers"),
    ("backend: hw\nworkers: 2\n", "workers"),
    ("parameters: {stiffness: {mean: 1}}\n", "parameters"),
    ("parameters: {slope: {std: -1}}\n", "parameters.slope.std"),
    ("parameters: {tendon_stiffness: {mean: .nan}}\n", "parameters.tendon_stiffness.mean"),
    ("library: /nonexistent/gaits.json\n", "library"),
    ("seed: -3\n", "seed"),
    ("std_factor: 0\n", "std_factor"),
    ("campaign: 'my campaign!'\n", "campaign"),
    ("settle_timeout: 0.1\n", "settle_timeout"),
    # strictness: no coercion, no silent last-wins, no laws wider than the valid range
    ('parameters: {tendon_stiffness: {mean: "150"}}\n', "parameters.tendon_stiffness.mean"),
    ("parameters: {tendon_stiffness: {mean: true}}\n", "parameters.tendon_stiffness.mean"),
    ("parameters: {tendon_stiffness: {std: 1e20}}\n", "parameters.tendon_stiffness.std"),
    ("parameters: {tendon_stiffness: {std: 1.0e+20}}\n", "parameters.tendon_stiffness.std"),
    ("parameters: {slope: {distribution: uniform}}\n", "parameters.slope.distribution"),
    ("samples: 3\nsamples: 4\n", "samples"),
    ("percentiles: [10, 50, 50, 90]\n", "percentiles"),
    ("gaits: []\n", "gaits"),
    ("sampler: random\ncorrelation: [[1,0,0,0,0],[0,1,0,0,0],[0,0,1,0.5,0],[0,0,0.5,1,0],"
     "[0,0,0,0,1]]\n", "correlation"),
])
def test_each_invalid_field_is_named(tmp_path, text, field):
    with pytest.raises(CampaignConfigError) as e:
        load_config("robustness", write(tmp_path, text))
    assert f"'{field}'" in str(e.value)


def test_invalid_yaml_is_reported_with_the_file(tmp_path):
    with pytest.raises(CampaignConfigError, match="not valid YAML"):
        load_config("robustness", write(tmp_path, "samples: [1, 2\n"))


def test_a_config_that_is_not_a_mapping_is_rejected(tmp_path):
    with pytest.raises(CampaignConfigError, match="mapping"):
        load_config("robustness", write(tmp_path, "- 1\n- 2\n"))


def test_overrides_from_the_command_line_win(tmp_path):
    c = load_config("robustness", write(tmp_path, "samples: 7\nworkers: 1\n"), {"samples": 3})
    assert c.samples == 3 and c.workers == 1


def test_a_config_that_is_not_utf8_is_a_clear_error(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_bytes(b"samples: 3\n# \xff\xfe\n")
    with pytest.raises(CampaignConfigError, match="not UTF-8"):
        load_config("robustness", path)


def test_an_empty_gait_list_on_the_command_line_is_refused(tmp_path, capsys):
    from tensegrity_eval.cli import main

    assert main(["campaign", "robustness", "--gaits", "", "--out", str(tmp_path)]) == 2
    assert "--gaits is empty" in capsys.readouterr().err


def test_the_hardware_backend_defaults_to_one_robot():
    config = load_config("robustness", overrides={"backend": "hw", "samples": 10})
    assert config.workers == 1
    with pytest.raises(CampaignConfigError, match="'workers'"):
        load_config("robustness", overrides={"backend": "hw", "workers": 2})


def test_workers_zero_means_one_per_core():
    import os

    assert load_config("robustness", overrides={"workers": 0}).workers == len(os.sched_getaffinity(0))
