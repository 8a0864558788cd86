"""One typed settings table: validation, ROS descriptors, CLI flags, yaml and docs come
from the same Setting."""
from __future__ import annotations

import argparse
import math
from dataclasses import fields

import pytest
import yaml

from tensegrity_msgs_py.settings import Setting, SettingError, Settings

RATE = Setting("publish_rate", 50.0, "state rate", "Hz", 1.0, 1000.0)
STIFF = Setting("tendon_stiffness", 104.0, "stiffness", "N/m", 0.0, 1e5, low_open=True)
SLOPE = Setting("slope", math.radians(5), "slope", "rad", 0.0, math.radians(30),
                display_unit="deg", display_factor=180 / math.pi)


def test_an_integer_is_a_number_where_a_float_is_expected():
    assert RATE.check(200) == 200.0 and isinstance(RATE.check(200), float)


def test_a_bool_is_not_a_number():
    with pytest.raises(SettingError, match="not a number"):
        RATE.check(True)


def test_a_value_out_of_range_names_setting_value_and_range_in_display_units():
    with pytest.raises(SettingError) as e:
        SLOPE.check(1.0)
    assert str(e.value) == ("slope = 57.2958 deg (1 rad) is outside the valid range "
                            "[0, 30] deg = [0, 0.523599] rad")


def test_a_descriptor_in_si_names_the_range_in_the_display_unit_too():
    d = SLOPE.descriptor()
    assert d.description == "slope [rad] (valid [0, 30] deg = [0, 0.523599] rad)"
    (r,) = d.floating_point_range
    assert (r.from_value, r.to_value) == (0.0, math.radians(30))
    assert RATE.descriptor().description == "state rate [Hz]"  # nothing to convert


def test_an_open_bound_excludes_the_bound_itself():
    with pytest.raises(SettingError, match=r"\(0, 100000\] N/m"):
        STIFF.check(0.0)
    assert STIFF.check(1e-9) == 1e-9


def test_text_that_yaml_1_1_left_as_a_string_is_explained():
    with pytest.raises(SettingError, match="1.0e\\+20"):
        RATE.check("1e20")


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "five"])
def test_text_that_is_no_yaml_1_1_exponent_gets_no_exponent_hint(text):
    with pytest.raises(SettingError) as e:
        SLOPE.check(text)
    assert str(e.value) == (f"slope: {text!r} is not a number "
                            "(valid: [0, 30] deg = [0, 0.523599] rad)")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_numbers_are_refused(bad):
    with pytest.raises(SettingError, match="not finite"):
        RATE.check(bad)


def test_an_integer_setting_refuses_a_float_and_a_choice_setting_other_text():
    n = Setting("retries", 3, "resends", "", 0, 10)
    with pytest.raises(SettingError, match="not an integer"):
        n.check(2.0)
    c = Setting("payload_mode", "body", "where the box is", choices=("body", "lumped"))
    with pytest.raises(SettingError, match="use one of body, lumped"):
        c.check("hung")


def test_the_ros_descriptor_carries_unit_range_and_read_only():
    d = Setting("heartbeat_rate", 10.0, "heartbeat", "Hz", 5.0, 100.0, read_only=True).descriptor()
    assert d.read_only and "[Hz]" in d.description
    r = d.floating_point_range[0]
    assert (r.from_value, r.to_value, r.step) == (5.0, 100.0, 0.0)
    i = Setting("retries", 3, "resends", "", 0, 10).descriptor().integer_range[0]
    assert (i.from_value, i.to_value, i.step) == (0, 10, 1)
    assert len(STIFF.descriptor().floating_point_range) == 1  # finite bounds: a ROS range
    unbounded = Setting("operator_timeout", 600.0, "wait", "s", 1.0, math.inf)
    assert len(unbounded.descriptor().floating_point_range) == 0  # ROS ranges are finite


def test_a_command_line_flag_is_checked_by_the_setting_and_absent_means_none():
    ap = argparse.ArgumentParser(exit_on_error=False)
    RATE.add_argument(ap)
    assert ap.parse_args(["--publish-rate", "20"]).publish_rate == 20.0
    assert ap.parse_args([]).publish_rate is None  # a config file's value is kept
    with pytest.raises(argparse.ArgumentError, match="outside the valid range"):
        ap.parse_args(["--publish-rate", "0"])


def test_a_table_refuses_unknown_names_with_the_known_ones():
    with pytest.raises(SettingError, match="known: publish_rate, tendon_stiffness"):
        Settings([RATE, STIFF]).check({"rate": 1.0})


def test_the_generated_yaml_reads_back_as_the_defaults():
    t = Settings([RATE, STIFF, SLOPE])
    assert yaml.safe_load(t.yaml("# header")) == t.defaults()


def test_sim_config_is_its_settings_table():
    from tensegrity_sim.config import SIM_SETTINGS, SimConfig

    c = SimConfig()
    assert [f.name for f in fields(SimConfig)] == list(SIM_SETTINGS)
    assert {f.name: getattr(c, f.name) for f in fields(SimConfig)} == SIM_SETTINGS.defaults()


def test_the_shipped_sim_yaml_holds_the_settings_defaults():
    from pathlib import Path

    from tensegrity_sim.config import NODE_PARAMETERS, SIM_SETTINGS

    root = Path(__file__).resolve().parents[1]
    params = yaml.safe_load((root / "src/tensegrity_sim/config/sim.yaml").read_text())
    values = params["/**"]["ros__parameters"]
    table = SIM_SETTINGS + NODE_PARAMETERS
    assert values and all(table[k].default == v for k, v in values.items())


def test_the_campaign_flags_and_the_config_file_are_the_same_fields():
    from tensegrity_eval.campaigns.config import CAMPAIGN_SETTINGS
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.cli import build_parser

    from tensegrity_eval.cli import CAMPAIGN_FLAGS

    args = build_parser().parse_args(["campaign", "robustness", "--seed", "7",
                                      "--std-factor", "0.2", "--sampler", "random"])
    c = load_config("robustness", None, {k: getattr(args, k) for k in CAMPAIGN_FLAGS})
    assert (c.seed, c.sampler) == (7, "random")
    assert c.marginals["tendon_stiffness"].std == pytest.approx(0.2 * 104.0)
    assert CAMPAIGN_SETTINGS["std_factor"].default == 0.4  # the paper's, when no flag is given
