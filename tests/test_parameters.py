"""Nominal parameters carry the paper's values, SI units and validity ranges."""
from __future__ import annotations

import math

import pytest

from tensegrity_msgs_py import parameters as P


@pytest.mark.parametrize("name,value", [
    ("actuator_rest_length", 0.200), ("actuator_min_length", 0.156),
    ("actuator_max_length", 0.256), ("actuator_speed", 0.014), ("actuator_mass", 0.056),
    ("node_mass", 0.004), ("strut_assembly_mass", 0.065), ("tendon_rest_length", 0.060),
    ("tendon_stiffness", 104.0), ("tendon_mass", 0.001), ("box_mass", 0.1276),
    ("box_size_x", 0.050), ("box_size_y", 0.050), ("box_size_z", 0.060),
])
def test_prototype_values_from_the_paper_in_si(name, value):
    assert P.PROTOTYPE[name].value == pytest.approx(value)


def test_five_uncertain_parameters_in_the_papers_order():
    assert list(P.UNCERTAIN) == ["tendon_stiffness", "initial_prestress",
                                 "equivalent_node_mass", "actuation_factor", "slope"]


def test_design_prestress_follows_from_60_mm_rest_length():
    # k (L_ref - L0) = 104 N/m x (122.474 mm - 60 mm)
    assert P.UNCERTAIN["initial_prestress"].value == pytest.approx(104 * (0.1224745 - 0.060), rel=1e-6)
    assert P.UNCERTAIN["initial_prestress"].value == pytest.approx(6.497, abs=1e-3)


def test_equivalent_node_mass_is_half_a_strut_assembly_plus_half_four_tendons():
    assert P.UNCERTAIN["equivalent_node_mass"].value == pytest.approx(0.0345)


def test_design_slope_is_five_degrees_in_radians():
    p = P.UNCERTAIN["slope"]
    assert p.value == pytest.approx(math.radians(5)) and p.display() == pytest.approx(5.0)


def test_display_units_are_labelled_mm_g_deg():
    assert P.PROTOTYPE["actuator_rest_length"].display_unit == "mm"
    assert P.PROTOTYPE["actuator_rest_length"].display() == pytest.approx(200)
    assert P.PROTOTYPE["box_mass"].display_unit == "g"


def test_out_of_range_value_names_parameter_value_and_range():
    with pytest.raises(P.ParameterError) as e:
        P.validate("actuator_rest_length", 0.300)
    msg = str(e.value)
    assert "actuator_rest_length" in msg and "300" in msg and "[156, 256] mm" in msg


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected(bad):
    with pytest.raises(P.ParameterError, match="not finite"):
        P.validate("tendon_stiffness", bad)


def test_open_lower_bound_rejects_zero_stiffness():
    with pytest.raises(P.ParameterError, match=r"\(0, 100000\]"):
        P.validate("tendon_stiffness", 0.0)


def test_non_numbers_are_rejected_with_the_range():
    with pytest.raises(P.ParameterError, match="not a number"):
        P.validate("slope", "steep")


def test_unknown_parameter_lists_the_known_ones():
    with pytest.raises(P.ParameterError, match="initial_prestress"):
        P.get("prestress")


def test_valid_value_comes_back_as_float():
    assert P.validate("slope", 0) == 0.0 and isinstance(P.validate("slope", 0), float)
