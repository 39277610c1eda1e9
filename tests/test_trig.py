"""The compiled engine's sin and cos (idmpc.nmpc.trig) against the C library and against
exact arithmetic: its reduction constants sum to π/2, and both functions stay within
2 ulp of libm (which is within 1 ulp of the true values) over the angles a plant meets
and far beyond."""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmpc.nmpc import trig

# π to 80 decimal digits (independent of the module's constants)
PI = Fraction("3.14159265358979323846264338327950288419716939937510582097494459230781640628620899")

sincos = getattr(trig.sincos, "py_func", trig.sincos)


def _ulps(got: float, want: float) -> float:
    return abs(got - want) / math.ulp(max(abs(want), 1e-300))


def test_reduction_constants_are_pi_over_two_in_exact_parts():
    p1, p2, p3 = (Fraction(v) for v in (trig.PIO2_1, trig.PIO2_2, trig.PIO2_3))
    assert abs(p1 + p2 + p3 - PI / 2) < Fraction(1, 2**120)
    # the first two parts have at most 33 significant bits: n·part is exact for |n| < 2^20
    for p in (p1, p2):
        mantissa, _ = math.frexp(float(p))
        assert (Fraction(mantissa) * 2**33).denominator == 1
    assert trig.REDUCTION_LIMIT * float(2 / PI) < 2**20


def test_taylor_coefficients_are_the_nearest_doubles():
    sines = [trig.S1, trig.S2, trig.S3, trig.S4, trig.S5, trig.S6, trig.S7]
    cosines = [trig.C1, trig.C2, trig.C3, trig.C4, trig.C5, trig.C6, trig.C7]
    for k, c in enumerate(sines, start=1):
        assert c == float(Fraction((-1) ** k, math.factorial(2 * k + 1)))
    for k, c in enumerate(cosines, start=2):
        assert c == float(Fraction((-1) ** k, math.factorial(2 * k)))


def test_within_two_ulp_of_libm_on_a_dense_grid_and_at_the_quadrant_edges():
    rng = np.random.default_rng(7)
    xs = np.concatenate([np.linspace(-20.0, 20.0, 40001), rng.uniform(-1e3, 1e3, 20000),
                         np.arange(-2000, 2001) * (math.pi / 4),       # the reduction's edges
                         np.arange(-2000, 2001) * (math.pi / 2)])     # sin or cos ≈ 0 there
    worst = 0.0
    exact = 0
    for x in xs.tolist():
        s, c = sincos(x)
        es, ec = _ulps(s, math.sin(x)), _ulps(c, math.cos(x))
        worst = max(worst, es, ec)
        exact += (es == 0) + (ec == 0)
    assert worst <= 2.0
    assert exact / (2 * xs.size) > 0.6      # most results are libm's own bits


@settings(max_examples=500, deadline=None)
@given(st.floats(-trig.REDUCTION_LIMIT * 1.5, trig.REDUCTION_LIMIT * 1.5, allow_nan=False))
def test_any_angle_within_two_ulp(x):
    s, c = sincos(x)
    assert _ulps(s, math.sin(x)) <= 2.0
    assert _ulps(c, math.cos(x)) <= 2.0


@pytest.mark.parametrize("x", [0.0, -0.0, 1e-300, -5e-324, 1e6, -1e6, 1e300])
def test_special_angles(x):
    s, c = sincos(x)
    assert s == math.sin(x) or _ulps(s, math.sin(x)) <= 2.0
    assert math.copysign(1.0, s) == math.copysign(1.0, math.sin(x))
    assert _ulps(c, math.cos(x)) <= 2.0


def test_nan_passes_through():
    s, c = sincos(math.nan)
    assert math.isnan(s) and math.isnan(c)
