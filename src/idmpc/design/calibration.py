"""A realized experiment scaled to meet its requirement exactly.

A designed spectrum or segment mix promises information in expectation or under an additive
model; the signal actually played has its own. Every design realizes a signal, computes the
information of those very samples, and scales the amplitude to the least factor c whose
information still meets the requirement R (N I(c) ⪰ R): never less information than
promised, and no power spent beyond it.
"""

from __future__ import annotations

import numpy as np

from idmpc.errors import SolverError

__all__ = ["least_amplitude"]


def least_amplitude(information, requirement, margin, *, guess: float = 1.0, steps: int = 40,
                    largest: float = 1e4):
    """The least amplitude factor c whose information meets the requirement (bisection on log c).

    Parameters
    ----------
    information : callable
        c ↦ the information matrix (d, d) of the signal scaled by c (quadratic in c for a
        linear plant; nearly so for a plant near its operating point).
    requirement : ndarray, shape (d, d)
    margin : callable
        (information, requirement) ↦ λ_min(R^{-1/2} I R^{-1/2}) − 1 (≥ 0: met).
    guess : float
        Where to start the bracket (the small-signal estimate 1/√(1 + margin) of a signal
        whose margin is known).
    steps : int
        Bisection steps (each halves log of the bracket's ratio).
    largest : float
        The largest factor tried before the signal is declared useless.

    Returns
    -------
    c : float
    info : ndarray, shape (d, d)
        The information at c.
    m : float
        Its margin (≥ 0, small).

    Raises
    ------
    SolverError
        No factor up to ``largest`` × guess meets the requirement (the signal does not excite a
        required direction).
    """
    hi = float(guess)
    info_hi = information(hi)
    while margin(info_hi, requirement) < 0:
        hi *= 2.0
        if hi > largest * guess:
            raise SolverError("the realized signal gives almost no information along a required "
                              "direction: scaling it cannot meet the requirement", field="design")
        info_hi = information(hi)
    lo = hi / 2.0
    for _ in range(60):                    # a lower end that falls short
        info_lo = information(lo)
        if margin(info_lo, requirement) < 0:
            break
        hi, info_hi, lo = lo, info_lo, lo / 2.0
    for _ in range(steps):
        mid = float(np.sqrt(lo * hi))
        info = information(mid)
        if margin(info, requirement) >= 0:
            hi, info_hi = mid, info
        else:
            lo = mid
    return hi, info_hi, margin(info_hi, requirement)
