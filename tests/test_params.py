"""The 7 parameters in one place: the paper's values, validation messages, bounds and scaling."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from handover_tutorial import params as P


def test_paper_initial_policy_values():
    assert P.NAMES == ("stiffness_rot", "stiffness_x", "stiffness_y", "stiffness_z", "finger_slope", "d_min", "d_max")
    np.testing.assert_array_equal(P.INITIAL_MEAN, [2.75, 275, 450, 275, 2.5, 200, 600])
    np.testing.assert_array_equal(np.diag(P.INITIAL_COV), [0.5**2, 50**2, 75**2, 50**2, 0.5**2, 50**2, 150**2])
    assert np.all(P.LOWER < P.INITIAL_MEAN) and np.all(P.INITIAL_MEAN < P.UPPER)


def test_si_conversion_only_at_the_edge():
    si = P.to_si(P.INITIAL_MEAN)
    assert si["d_min"] == pytest.approx(0.2) and si["d_max"] == pytest.approx(0.6)
    assert si["stiffness_y"] == 450.0


@pytest.mark.parametrize(
    "override, words",
    [
        ({"stiffness_x": -5.0}, ["stiffness_x", "-5", "(0, 5000]"]),
        ({"stiffness_rot": 0.0}, ["stiffness_rot", "0"]),
        ({"d_min": 500.0, "d_max": 400.0}, ["d_min = 500", "d_max = 400"]),
        ({"finger_slope": float("nan")}, ["finger_slope", "nan", "[0, 50] counts/N"]),
        ({"stiffness_x": None}, ["stiffness_x = None is not a number", "(0, 5000] N/m"]),
        ({"stiffness_x": "abc"}, ["stiffness_x = 'abc' is not a number", "(0, 5000] N/m"]),
    ],
)
def test_validation_names_the_value_and_the_range(override, words):
    with pytest.raises(ValueError) as error:
        P.validate(P.as_array(override))
    for word in words:
        assert word in str(error.value)


def test_unknown_parameter_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown parameter 'stiffnes_y'.*stiffness_y"):
        P.as_array({"stiffnes_y": 1.0})
    with pytest.raises(ValueError, match="NAME=VALUE"):
        P.parse_assignment("stiffness_y")
    assert P.parse_assignment("d_max = 700") == ("d_max", 700.0)


@pytest.mark.parametrize("speed", [0.0, 0.09, 1.01, 1.5, float("nan"), -1.0, None, "0.5", True])
def test_speed_outside_the_context_range(speed):
    with pytest.raises(ValueError, match=r"\[0.1, 1.0\] m/s"):
        P.validate_speed(speed)


@given(st.lists(st.floats(-1e4, 1e4), min_size=7, max_size=7))
def test_clipped_samples_are_safe_and_valid(values):
    omega = P.clip_to_bounds(np.array(values))
    assert np.all(omega >= P.LOWER) and np.all(omega <= P.UPPER)
    P.validate(omega)  # d_min < d_max always holds after clipping


def test_unit_box_maps_bounds_to_0_and_1():
    np.testing.assert_allclose(P.unit_box(P.LOWER), 0.0)
    np.testing.assert_allclose(P.unit_box(P.UPPER), 1.0)


def test_clipping_and_scaling_name_a_vector_of_the_wrong_length_or_with_nan():
    for f in (P.clip_to_bounds, P.unit_box):
        with pytest.raises(ValueError, match=r"omega must have 7 values per vector .*got shape \(6,\)"):
            f(np.ones(6))
        with pytest.raises(ValueError, match="omega contains NaN"):
            f(np.full(7, np.nan))
