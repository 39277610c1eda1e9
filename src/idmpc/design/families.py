"""Spectrum families for input design (theory §4) and their affine maps.

Each family parametrizes the input (or, in closed loop, reference) spectrum by
a vector c with which the information matrix and the powers are affine:

    I(c) = I₀ + Σ_k c_k I_k,   P_u(c) = p₀ + Σ_k c_k p_k,   P_y(c) = y₀ + Σ_k c_k y_k.

* :class:`PartialCorrelation` — c = R(0…M−1), positivity Toeplitz(c) ⪰ 0 (then c
  extends to a spectrum); exact for FIR models with M ≥ nb, whose information
  depends on the first nb correlations only.
* :class:`MovingAverage` — Φ(ω) = c₀ + 2 Σ c_k cos kω ≥ 0 for all ω, exactly, by the
  trace parametrization c_k = Σ_i Q_{i,i+k}, Q ⪰ 0 (Fejér–Riesz; equivalent to KYP).
* :class:`Multisine` — line powers a_j ≥ 0 on a frequency grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import toeplitz

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.identification.information import (
    converged_integral,
    information_basis,
    line_information_basis,
)

__all__ = ["AffineMaps", "FlatMultisine", "MovingAverage", "Multisine", "PartialCorrelation", "affine_maps"]


@dataclass(frozen=True)
class PartialCorrelation:
    """Partial correlation sequence R(0…M−1) (FIR models only).

    Parameters
    ----------
    order : int
        M, the number of correlations R(0) … R(M−1) (nb for an FIR model of nb coefficients).
    name : str
        The family's name in reports.
    """

    order: int
    name: str = "partial_correlation"

    def __post_init__(self):
        _checks.integer(self.order, "order", minimum=1)

    @property
    def size(self) -> int:
        return self.order

    def sdp_positivity(self, scaled, sigma: float) -> list:
        """A valid correlation sequence: its Toeplitz matrix is PSD.

        Parameters
        ----------
        scaled : cvxpy Variable, shape (K,)
            The scaled spectrum parameters c̃ = c/σ.
        sigma : float
            The scale σ.

        Returns
        -------
        list
            cvxpy constraints.
        """
        import cvxpy as cp  # lazy: cvxpy loads only when a design is built

        K = scaled.shape[0]
        Tflat = np.array([toeplitz(np.eye(K)[k]).ravel() for k in range(K)]).T
        Top = cp.reshape(Tflat @ scaled, (K, K), order="C")
        return [0.5 * (Top + Top.T) >> 0]


@dataclass(frozen=True)
class MovingAverage:
    """Finite (MA) spectrum of order M: Φ(ω) = c₀ + 2 Σ_{k=1}^{M−1} c_k cos kω ≥ 0.

    Parameters
    ----------
    order : int
        M, the number of coefficients c₀ … c_{M−1}.
    name : str
        The family's name in reports.
    """

    order: int
    name: str = "moving_average"

    def __post_init__(self):
        _checks.integer(self.order, "order", minimum=1)

    @property
    def size(self) -> int:
        return self.order

    def sdp_positivity(self, scaled, sigma: float) -> list:
        """Φ(ω) ≥ 0 exactly by the trace parametrization: c_k = Σ_i Q[i, i+k], Q ⪰ 0.

        Parameters
        ----------
        scaled : cvxpy Variable, shape (K,)
            The scaled spectrum parameters c̃ = c/σ.
        sigma : float
            The scale σ.

        Returns
        -------
        list
            cvxpy constraints.
        """
        import cvxpy as cp  # lazy: cvxpy loads only when a design is built

        K = scaled.shape[0]
        Q = cp.Variable((K, K), PSD=True, name="Q")
        L = np.zeros((K, K * K))
        for k in range(K):
            for i in range(K - k):
                L[k, i + (i + k) * K] = 1.0  # column-major index of Q[i, i+k]
        return [scaled == L @ cp.vec(Q, order="F")]


@dataclass(frozen=True, eq=False)
class Multisine:
    """Line spectrum on the grid ``frequencies`` [rad/sample] (a multisine).

    Use :meth:`grid` for the DFT grid of a period P, so the realized multisine
    is exactly periodic and its power exact.

    Parameters
    ----------
    frequencies : array_like, shape (K,)
        The line frequencies ω_j in (0, π] [rad/sample].
    period : int, optional
        P when the lines are on the DFT grid 2πk/P (the realized signal is then exactly periodic).
    name : str
        The family's name in reports.
    """

    frequencies: np.ndarray
    period: int | None = None
    name: str = "multisine"

    def __post_init__(self):
        object.__setattr__(self, "frequencies", _checks.frequencies(self.frequencies))

    @classmethod
    def grid(cls, period: int, *, band=(0.0, 1.0), include_dc: bool = True) -> Multisine:
        """All DFT frequencies 2πk/P, k = 0 … ⌊P/2⌋, inside ``band`` (fractions of Nyquist).

        Parameters
        ----------
        period : int
            P [samples], ≥ 2.
        band : (float, float)
            The band as fractions of Nyquist.
        include_dc : bool
            Keep ω = 0.

        Returns
        -------
        Multisine
            The lines of the grid (no powers yet).
        """
        P = _checks.integer(period, "period", minimum=2)
        k = np.arange(0 if include_dc else 1, P // 2 + 1)
        frac = k / (P / 2.0)
        k = k[(frac >= band[0] - 1e-12) & (frac <= band[1] + 1e-12)]
        if k.size == 0:
            raise InputError(f"band {band} holds no frequency 2πk/{P}")
        return cls(2 * np.pi * k / P, period=P)

    @property
    def size(self) -> int:
        return int(self.frequencies.size)

    @property
    def order(self) -> int:
        return self.size

    def sdp_positivity(self, scaled, sigma: float) -> list:
        """Non-negative line powers.

        Parameters
        ----------
        scaled : cvxpy Variable, shape (K,)
            The scaled spectrum parameters c̃ = c/σ.
        sigma : float
            The scale σ.

        Returns
        -------
        list
            cvxpy constraints.
        """
        return [scaled >= 0]


@dataclass(frozen=True, eq=False)
class FlatMultisine(Multisine):
    """Equal power on every line of a grid: the "white" reference of a line family
    (one parameter, the total power). Used where white noise itself is not an
    option, e.g. a plant with an integrator, whose stationary information from a
    spectrum with power at ω = 0 is infinite."""

    name: str = "flat_multisine"

    @property
    def size(self) -> int:
        return 1

    def shares(self) -> np.ndarray:
        """Fraction of the power on each line: a flat two-sided spectrum puts half as much
        on the lines at 0 and π (one bin each) as on the others (a ± pair of bins)."""
        w = self.frequencies
        s = np.where((w == 0) | np.isclose(w, np.pi), 1.0, 2.0)
        return s / s.sum()


@dataclass(frozen=True, eq=False)
class AffineMaps:
    """The affine maps of a family for one model and experiment.

    Attributes
    ----------
    info0 : (d, d), info : (K, d, d)
        I(c) = info0 + Σ c_k info[k].
    input0, input_k : float, (K,)
        Input power P_u(c).
    output0, output_k : float, (K,)
        Output power P_y(c).
    reference_k : (K,)
        Reference power (closed loop) — equal to the designed power.
    density : callable or None
        ω ↦ (n_omega, K) matrix with Φ(ω) = density(ω) @ c (MA, partial correlation).
    """

    info0: np.ndarray
    info: np.ndarray
    input0: float
    input_k: np.ndarray
    output0: float
    output_k: np.ndarray
    reference_k: np.ndarray
    kind: str


def ma_basis(omega, M):
    """Φ(ω) = Σ_k c_k B_k(ω) of an MA spectrum: B = [1, 2 cos ω, …, 2 cos (M−1)ω].

    Parameters
    ----------
    omega : array_like, shape (n,)
        Frequencies [rad/sample].
    M : int
        The MA order (number of correlation lags).

    Returns
    -------
    ndarray, shape (n, M)
    """
    k = np.arange(M)
    return np.where(k == 0, 1.0, 2.0) * np.cos(np.multiply.outer(omega, k))


def _weights(model, omega, controller):
    """|S₀|², |G₀S₀|² (reference → u, y) and λ₀-free noise weights |CS₀H₀|², |S₀H₀|²."""
    g0, h0 = model.freqresp(omega)
    if controller is None:
        one = np.ones_like(omega)
        return one, np.abs(g0) ** 2, 0.0 * one, np.abs(h0) ** 2
    c = controller.freqresp(omega)
    S = 1.0 / (1.0 + g0 * c)
    return np.abs(S) ** 2, np.abs(g0 * S) ** 2, np.abs(c * S * h0) ** 2, np.abs(S * h0) ** 2


def affine_maps(model, lambda0: float, family, *, controller=None, rtol: float = 1e-12) -> AffineMaps:
    """The affine maps (information, input and output power) of ``family``.

    Parameters
    ----------
    model : model
        At θ₀.
    lambda0 : float
        Noise variance λ₀.
    family : PartialCorrelation, MovingAverage or Multisine
        The spectrum family.
    controller : LinearFeedback, optional
        A closed-loop experiment's feedback.
    rtol : float
        Tolerance of the frequency integrals.

    Returns
    -------
    AffineMaps
    """
    noise_u = lambda0 * converged_integral(
        lambda om: _weights(model, om, controller)[2], rtol=rtol, what="input power (noise part)")
    noise_y = lambda0 * converged_integral(
        lambda om: _weights(model, om, controller)[3], rtol=rtol, what="output power (noise part)")
    if isinstance(family, Multisine):
        basis = line_information_basis(model, lambda0, family.frequencies, rtol=rtol,
                                       controller=controller)
        wu, wy, _, _ = _weights(model, family.frequencies, controller)
        if isinstance(family, FlatMultisine):  # c = total power, spread as white noise would
            share = family.shares()
            return AffineMaps(basis.noise, np.tensordot(share, basis.terms, axes=(0, 0))[None],
                              float(noise_u), np.array([share @ wu]), float(noise_y),
                              np.array([share @ wy]), np.ones(1), "lines")
        return AffineMaps(basis.noise, basis.terms, float(noise_u), wu, float(noise_y), wy,
                          np.ones(family.size), "lines")
    if isinstance(family, PartialCorrelation) and getattr(model, "structure", None) != "fir":
        raise InputError(
            "the partial correlation family is exact only for FIR models (their information "
            "depends on R(0…nb−1) alone); use MovingAverage(order) or Multisine for "
            f"a {getattr(model, 'structure', type(model).__name__)} model"
        )
    M = family.order
    basis = information_basis(model, lambda0, M, rtol=rtol, controller=controller)

    def powers(om):
        wu, wy, _, _ = _weights(model, om, controller)
        B = ma_basis(om, M)
        return np.stack([wu[:, None] * B, wy[:, None] * B], axis=1)  # (n, 2, M)

    pw = converged_integral(powers, rtol=rtol, what="input/output power")
    ref = np.zeros(M)
    ref[0] = 1.0
    return AffineMaps(basis.noise, basis.terms, float(noise_u), pw[0], float(noise_y), pw[1], ref,
                      "moving_average")
