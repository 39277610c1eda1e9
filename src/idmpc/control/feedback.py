"""A fixed, known LTI feedback for closed-loop experiments: u = r − C(q) y."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from idmpc import _checks
from idmpc.errors import InputError

__all__ = ["LinearFeedback"]


@dataclass(frozen=True, eq=False)
class LinearFeedback:
    """C(q) = num(q⁻¹) / den(q⁻¹) in the loop u = r − C(q) y.

    Parameters
    ----------
    num, den : array_like
        Coefficients in powers of q⁻¹ (den[0] ≠ 0). A P controller is
        ``LinearFeedback([K], [1])``.
    """

    num: np.ndarray
    den: np.ndarray = (1.0,)

    def __post_init__(self):
        num = _checks.vector(np.atleast_1d(self.num), "num", min_length=1)
        den = _checks.vector(np.atleast_1d(self.den), "den", min_length=1)
        if den[0] == 0:
            raise InputError("den[0] must be nonzero (a causal controller)")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    def freqresp(self, omega) -> np.ndarray:
        """C(e^{iω}), shape (n_omega,)."""
        z1 = np.exp(-1j * np.asarray(omega, dtype=float))
        return P.polyval(z1, self.num) / P.polyval(z1, self.den)
