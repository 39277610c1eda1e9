"""sin and cos of one angle together, for the compiled engine's plant functions.

Why not the C library's: the plants' derivatives call sin and cos of the same few angles
hundreds of times per MPC step (the swing-up's 40 stages × 2 RK4 substeps × 4 stages), and
glibc's ``sincos`` measured 30 % of the exported C step (about 130 instructions a call, and
a save and restore of the rounding mode). :func:`sincos` reduces the angle once and
evaluates both polynomials in about 40 instructions. It is written once, in numba's subset,
so the numba engine and the C target (:mod:`idmpc.nmpc.ctarget`) compute the same bits.

Accuracy: the reduction x = n·π/2 + r takes π/2 in three parts (Cody and Waite), the first
two of 33 significant bits, so n·part is exact for |n| < 2²⁰; sin and cos of |r| ≤ π/4 are
their Taylor polynomials through r¹⁵ and r¹⁶, whose truncation errors (r¹⁷/17!, r¹⁸/18!)
are under a tenth of an ulp. Tested against the C library within 2 ulp; angles of
magnitude 10⁶ or more, infinities and NaN are passed to the C library.
"""

import math

from idmpc._jit import njit

# π/2 = PIO2_1 + PIO2_2 + PIO2_3 to about 1e-37 (the first two of 33 significant bits,
# so n·PIO2_1 and n·PIO2_2 are exact for |n| < 2²⁰); derived from π's decimal digits with
# exact rational arithmetic (tests/test_trig.py checks the sum)
PIO2_1 = 1.5707963267341256
PIO2_2 = 6.077100506303966e-11
PIO2_3 = 2.0222662487959506e-21
TWO_OVER_PI = 0.6366197723675814
REDUCTION_LIMIT = 1.0e6     # |x| beyond which the exact reduction above no longer holds
TINY = 1.0e-9       # |x| below which x²/2 is under half an ulp of 1
ROUNDER = 6755399441055744.0     # 1.5·2⁵²: t + ROUNDER − ROUNDER is t rounded to an integer

# (-1)^k / (2k+1)! and (-1)^k / (2k)!, k = 1 … 7 and 2 … 8 (the Taylor coefficients, as the
# nearest doubles)
S1, S2, S3, S4 = -0.16666666666666666, 0.008333333333333333, -0.0001984126984126984, 2.7557319223985893e-06
S5, S6, S7 = -2.505210838544172e-08, 1.6059043836821613e-10, -7.647163731819816e-13
C1, C2, C3, C4 = 0.041666666666666664, -0.001388888888888889, 2.48015873015873e-05, -2.755731922398589e-07
C5, C6, C7 = 2.08767569878681e-09, -1.1470745597729725e-11, 4.779477332387385e-14

KERNEL = ("PIO2_1", "PIO2_2", "PIO2_3", "TWO_OVER_PI", "REDUCTION_LIMIT", "TINY", "ROUNDER", "S1", "S2",
          "S3", "S4", "S5", "S6", "S7", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "sincos")


@njit(inline="always")
def sincos(x):
    """(sin x, cos x) of a float, within 2 ulp of the C library's."""
    ax = abs(x)
    if not ax < REDUCTION_LIMIT:      # (NaN and ±inf too)
        return math.sin(x), math.cos(x)
    if ax < TINY:       # sin x = x and cos x = 1 to rounding (and sin(-0) = -0)
        return x, 1.0
    # n = x·2/π rounded to the nearest integer by adding and subtracting 1.5·2⁵², which
    # keeps the conversion to an integer (for the quadrant) off the path to r
    fn = (x * TWO_OVER_PI + ROUNDER) - ROUNDER
    n = int(fn)
    r = ((x - fn * PIO2_1) - fn * PIO2_2) - fn * PIO2_3
    z = r * r
    # the polynomials in z by Estrin's scheme: half the dependent operations of Horner's
    # (the RK4 stages wait on these sines), the same accuracy at |r| ≤ π/4
    z2 = z * z
    z4 = z2 * z2
    ps = (S1 + S2 * z + (S3 + S4 * z) * z2) + z4 * (S5 + S6 * z + S7 * z2)
    pc = (C1 + C2 * z + (C3 + C4 * z) * z2) + z4 * (C5 + C6 * z + C7 * z2)
    s = r + (r * z) * ps
    c = (1.0 - 0.5 * z) + z2 * pc
    q = n % 4
    if q == 0:
        return s, c
    if q == 1:
        return c, -s
    if q == 2:
        return -s, -c
    return -c, s
