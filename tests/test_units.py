"""flightval.units: the one definition of every conversion gives the values math and numpy give."""

import math

import numpy as np

from flightval.units import (
    FPS_TO_MPS,
    FT_TO_M,
    INCH_TO_M,
    LB_TO_KG,
    degrees,
    exact_degrees,
    inches_from_m,
    lbs_from_kg,
    radians,
)

VALUES = np.random.default_rng(20).uniform(-400.0, 400.0, 20000)


def test_degrees_and_radians_are_bit_for_bit_maths_and_numpys():
    assert all(degrees(float(v)) == math.degrees(v) and radians(float(v)) == math.radians(v) for v in VALUES)
    np.testing.assert_array_equal(degrees(VALUES), np.degrees(VALUES))
    np.testing.assert_array_equal(radians(VALUES), np.radians(VALUES))


def test_exact_degrees_read_back_to_the_same_radians():
    angles = radians(VALUES)
    assert all(radians(exact_degrees(float(r))) == r for r in angles)
    # the plain conversion does not, for a good share of values: why exact_degrees exists
    assert sum(radians(degrees(float(r))) != r for r in angles) > len(angles) // 20


def test_jsbsim_units_are_the_international_ones():
    assert FT_TO_M == 0.3048 and FPS_TO_MPS == FT_TO_M and INCH_TO_M == 0.3048 / 12.0
    assert LB_TO_KG == 0.45359237 and lbs_from_kg(LB_TO_KG) == 1.0
    assert inches_from_m(INCH_TO_M) == 1.0 and abs(inches_from_m(1.0) - 1.0 / 0.0254) < 1e-12
