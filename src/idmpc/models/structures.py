"""The named structures of the polynomial family: FIR, ARX, OE, ARMAX and Box–Jenkins,
each a :class:`~idmpc.models.polynomial.PolynomialModel` with some polynomials fixed to 1."""

from __future__ import annotations

import numpy as np

from idmpc import _checks
from idmpc.models.polynomial import PolynomialModel

__all__ = ["armax", "arx", "box_jenkins", "fir", "output_error"]


def _coeffs(x, name: str, *, min_length: int = 0) -> np.ndarray:
    return _checks.vector(np.atleast_1d(x), name, min_length=min_length)


def fir(b, *, nk: int = 1) -> PolynomialModel:
    """FIR model y = (b₁q⁻ⁿᵏ + … + b_nb q⁻⁽ⁿᵏ⁺ⁿᵇ⁻¹⁾) u + e.

    Parameters
    ----------
    b : array_like
        b₁ … b_nb (at least one).
    nk : int
        Input delay in samples (B starts at q⁻ⁿᵏ).

    Returns
    -------
    PolynomialModel
        Structure "fir", θ = (b₁ … b_nb).

    Examples
    --------
    >>> m = idmpc.fir([0.5, 0.3, 0.2])
    >>> m.names
    ('b1', 'b2', 'b3')
    """
    b = _coeffs(b, "b", min_length=1)
    return PolynomialModel(b, nb=b.size, nk=nk, structure="fir")


def arx(a, b, *, nk: int = 1) -> PolynomialModel:
    """ARX model A y = B u + e with A = 1 + a₁q⁻¹ + … (theory §3).

    Parameters
    ----------
    a : array_like
        a₁ … a_na of A = 1 + a₁q⁻¹ + ….
    b : array_like
        b₁ … b_nb of B (at least one).
    nk : int
        Input delay in samples (B starts at q⁻ⁿᵏ).

    Returns
    -------
    PolynomialModel
        Structure "arx", θ = (a₁ … a_na, b₁ … b_nb).

    Examples
    --------
    >>> idmpc.arx([-0.5], [1.0]).names   # y(t) − 0.5 y(t−1) = u(t−1) + e(t)
    ('a1', 'b1')
    """
    a, b = _coeffs(a, "a"), _coeffs(b, "b", min_length=1)
    return PolynomialModel(np.concatenate((a, b)), na=a.size, nb=b.size, nk=nk, structure="arx")


def output_error(b, f, *, nk: int = 1, integrators: int = 0) -> PolynomialModel:
    """Output-error model y = (B/F) u + e, or y = B/(F (1 − q⁻¹)^integrators) u + e with
    known integrators (not parameters).

    Parameters
    ----------
    b : array_like
        b₁ … b_nb of B.
    f : array_like
        f₁ … f_nf of F = 1 + f₁q⁻¹ + ….
    nk : int
        Input delay in samples.
    integrators : int
        Known poles at z = 1 (not parameters).

    Returns
    -------
    PolynomialModel
        Structure "oe", θ = (b, f).

    Examples
    --------
    >>> idmpc.output_error([1.0], [-0.7]).names   # y = q⁻¹/(1 − 0.7 q⁻¹) u + e
    ('b1', 'f1')
    """
    b, f = _coeffs(b, "b", min_length=1), _coeffs(f, "f")
    return PolynomialModel(np.concatenate((b, f)), nb=b.size, nf=f.size, nk=nk, structure="oe",
                           integrators=integrators)


def armax(a, b, c, *, nk: int = 1) -> PolynomialModel:
    """ARMAX model A y = B u + C e.

    Parameters
    ----------
    a : array_like
        a₁ … a_na of A = 1 + a₁q⁻¹ + ….
    b : array_like
        b₁ … b_nb of B (at least one).
    c : array_like
        c₁ … c_nc of C = 1 + c₁q⁻¹ + … (minimum phase for a stable predictor).
    nk : int
        Input delay in samples.

    Returns
    -------
    PolynomialModel
        Structure "armax", θ = (a, b, c).
    """
    a, b, c = _coeffs(a, "a"), _coeffs(b, "b", min_length=1), _coeffs(c, "c")
    return PolynomialModel(
        np.concatenate((a, b, c)), na=a.size, nb=b.size, nc=c.size, nk=nk, structure="armax"
    )


def box_jenkins(b, c, d, f, *, nk: int = 1) -> PolynomialModel:
    """Box–Jenkins model y = (B/F) u + (C/D) e.

    Parameters
    ----------
    b : array_like
        b₁ … b_nb of B.
    c, d : array_like
        The noise model's C and D (monic, without their leading 1).
    f : array_like
        f₁ … f_nf of F (monic, without its leading 1).
    nk : int
        Input delay in samples.

    Returns
    -------
    PolynomialModel
        Structure "bj", θ = (b, c, d, f).
    """
    b, c = _coeffs(b, "b", min_length=1), _coeffs(c, "c")
    d, f = _coeffs(d, "d"), _coeffs(f, "f")
    return PolynomialModel(
        np.concatenate((b, c, d, f)), nb=b.size, nc=c.size, nd=d.size, nf=f.size, nk=nk,
        structure="bj",
    )
