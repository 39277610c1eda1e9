"""Exact derivatives of a zero-order-hold sampling and of a user's matrix function.

* ∂(A_d, B_d) from ∂(A_c, B_c) by Van Loan's block exponential: with
  M = [[A_c, B_c], [0, 0]] Ts, the upper-right block of exp([[M, ∂M], [0, M]]) is ∂ exp(M).
* ∂f(θ)/∂θ_i of a matrix function written in plain numpy arithmetic, by complex step
  (exact to rounding: no subtraction, no step-size trade-off).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from idmpc.errors import InputTypeError

__all__ = ["COMPLEX_STEP", "complex_step_jacobians", "zoh_with_derivatives"]

#: The complex step (relative to max(1, |θ_i|)).
COMPLEX_STEP = 1e-30


def zoh_with_derivatives(A, B, dAB, Ts: float):
    """ZOH sampling of (A_c, B_c) and of its derivatives.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    dAB : list of tuple
        Per parameter, (∂A_c, ∂B_c).
    Ts : float
        Sampling period [s].

    Returns
    -------
    Ad, Bd : ndarray
        e^{A Ts} and ∫₀^Ts e^{A s} ds B.
    derivs : list of tuple
        Per parameter, (∂A_d, ∂B_d).
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    M *= Ts
    E = expm(M)
    out = []
    for dA, dB in dAB:
        dM = np.zeros((n + m, n + m))
        dM[:n, :n], dM[:n, n:] = dA, dB
        dM *= Ts
        big = np.block([[M, dM], [np.zeros_like(M), M]])
        dE = expm(big)[: n + m, n + m:]
        out.append((dE[:n, :n], dE[:n, n:]))
    return E[:n, :n], E[:n, n:], out


def complex_step_jacobians(function: Callable, theta: np.ndarray, shapes) -> list[tuple[np.ndarray, ...]]:
    """∂f/∂θ_i of ``f(theta) -> (M₁, M₂, …)`` by complex step, one tuple per parameter.

    Parameters
    ----------
    function : callable
        Returns a tuple of matrices; must accept a complex ``theta`` (plain numpy
        arithmetic: no ``float()``, ``abs()`` or ``np.real``).
    theta : ndarray, shape (d,)
    shapes : tuple of tuple
        The shape of each returned matrix.

    Returns
    -------
    list of tuple of ndarray

    Raises
    ------
    InputTypeError
        When ``function`` drops the imaginary part (it cannot be differentiated exactly).
    """
    hint = ("the model function must accept a complex theta (write it with plain numpy arithmetic: "
            "no float(), abs() or np.real) so that idmpc can differentiate it exactly")
    out = []
    for i in range(theta.size):
        th = theta.astype(complex)
        h = COMPLEX_STEP * max(1.0, abs(theta[i]))
        th[i] += 1j * h
        try:
            with warnings.catch_warnings():
                # float(complex) only warns and drops the imaginary part: make it an error.
                warnings.simplefilter("error", np.exceptions.ComplexWarning)
                mats = function(th)
        except (TypeError, np.exceptions.ComplexWarning) as exc:
            raise InputTypeError(f"{hint}: {exc}") from exc
        if not any(np.iscomplexobj(m) for m in mats):
            raise InputTypeError(f"{hint}: it returned real matrices for a complex theta")
        out.append(tuple(np.reshape(np.imag(np.asarray(m, dtype=complex)), s) / h
                         for m, s in zip(mats, shapes, strict=True)))
    return out
