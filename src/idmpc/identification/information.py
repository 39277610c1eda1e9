"""Per-sample Fisher information of a linear model, affine in the input spectrum.

theory §3: with F_u = H₀⁻¹ ∂G/∂θ and F_e = H₀⁻¹ ∂H/∂θ (columns of transfer
functions evaluated at θ₀),

    I(Φ_u) = (1/2π) ∫ Re{F_u F_u*} Φ_u(ω) dω + λ₀ (1/2π) ∫ Re{F_e F_e*} dω,

so that √N (θ̂ − θ₀) → N(0, λ₀ I⁻¹). One implementation serves every model that
has ``freqresp`` and ``sensitivity`` (polynomial, state-space grey box).

The integrals of these rational, 2π-periodic integrands are computed with the
periodic trapezoidal rule on a uniform grid, which converges geometrically; the
grid is doubled until two successive values agree to ``rtol``. A sensitivity with
a pole on the unit circle (an integrator in G) makes the integral infinite for a
spectrum with Φ_u(0) > 0: that is detected and reported, not returned as a
large number.

Also here: the closed forms used as independent cross-checks — FIR
(Toeplitz of R_u, thesis (4.21)) and ARX (E φφᵀ from the stationary covariance
of the joint process, thesis (4.34)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov, toeplitz

from idmpc import _checks
from idmpc.errors import InputTypeError, StabilityError
from idmpc.models.feedback import as_feedback
from idmpc.models.interop import as_model
from idmpc.spectra import AutoregressiveSpectrum, LineSpectrum, MovingAverageSpectrum

__all__ = [
    "InformationBasis",
    "arx_information",
    "fir_information",
    "information_basis",
    "information_matrix",
    "line_information_basis",
]

_N_START = 256
_N_MAX = 2**20


def _filters(model, omega: np.ndarray, controller=None) -> tuple[np.ndarray, np.ndarray]:
    """The filters from the excitation and from e to ψ, shapes (n_omega, d).

    Open loop: F_u = H₀⁻¹ ∂G/∂θ (from u) and F_e = H₀⁻¹ ∂H/∂θ (from e).
    Closed loop u = r − C(q) y with S₀ = 1/(1 + G₀C): u = S₀ r − C S₀ H₀ e, so
    ψ = F_u S₀ r + (F_e − F_u C S₀ H₀) e.
    """
    g0, h0 = model.freqresp(omega)
    dG, dH = model.sensitivity(omega)
    Fu, Fe = dG / h0[:, None], dH / h0[:, None]
    if controller is None:
        return Fu, Fe
    c = controller.freqresp(omega)
    S = 1.0 / (1.0 + g0 * c)
    return Fu * S[:, None], Fe - Fu * (c * S * h0)[:, None]


def _outer_re(F: np.ndarray) -> np.ndarray:
    """Re{F F*} per frequency, shape (n_omega, d, d)."""
    return np.real(F[:, :, None] * np.conj(F[:, None, :]))


def _half_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points ω_j = 2πj/n, j = 0…n/2, and weights such that Σ w_j f(ω_j) is the
    periodic trapezoidal rule for (1/2π)∫_{−π}^{π} f dω of an even function f."""
    omega = 2.0 * np.pi * np.arange(n // 2 + 1) / n
    w = np.full(omega.shape, 2.0 / n)
    w[0] = w[-1] = 1.0 / n
    return omega, w


def converged_integral(integrand, *, rtol: float, what: str) -> np.ndarray:
    """(1/2π)∫ integrand(ω) dω for an even, periodic, array-valued integrand.

    The trapezoidal rule on a doubling grid (spectrally accurate for periodic integrands),
    until two successive grids agree to ``rtol``.

    Parameters
    ----------
    integrand : callable
        ω (ndarray, shape (n,)) ↦ values, shape (n, …).
    rtol : float
        Relative tolerance between successive grids.
    what : str
        The quantity, for the error message when it does not converge.

    Returns
    -------
    ndarray
        The integral, the shape of one integrand value.
    """

    n = _N_START
    prev = None
    while True:
        omega, w = _half_grid(n)
        vals = integrand(omega)
        if not np.all(np.isfinite(vals)):
            raise StabilityError(
                f"{what}: the integrand is not finite on the unit circle (a pole of the "
                "sensitivity at a grid frequency, e.g. an integrator at ω = 0)"
            )
        cur = np.tensordot(w, vals, axes=(0, 0))
        if prev is not None:
            scale = max(np.max(np.abs(cur)), np.finfo(float).tiny)
            if np.max(np.abs(cur - prev)) <= rtol * scale:
                return cur
        if n >= _N_MAX:
            raise StabilityError(
                f"{what}: the frequency integral does not converge (grid of {n} points): the "
                "sensitivity has a pole on or very near the unit circle. For a model with an "
                "integrator, the stationary information is infinite unless Φu vanishes at ω = 0; "
                "use a LineSpectrum away from ω = 0 or a spectrum with a zero at DC."
            )
        prev = cur
        n *= 2


@dataclass(frozen=True, eq=False)
class InformationBasis:
    """I(c) = noise + Σ_k c_k terms[k]: the information, affine in spectrum parameters.

    Attributes
    ----------
    noise : ndarray, shape (d, d)
        I_0, the noise-driven part λ₀ (1/2π)∫ Re{F_e F_e*} dω.
    terms : ndarray, shape (K, d, d)
        I_k, the information per unit of the k-th spectrum parameter.
    kind : str
        "moving_average" (c = R_u(0…M−1)) or "lines" (c = line powers a_j).
    frequencies : ndarray or None
        The line frequencies for kind "lines".
    """

    noise: np.ndarray
    terms: np.ndarray
    kind: str
    frequencies: np.ndarray | None = None

    def evaluate(self, c) -> np.ndarray:
        """I(c), shape (d, d).

        Parameters
        ----------
        c : array_like
            The spectrum family's parameters.

        Returns
        -------
        ndarray, shape (d, d)
            I(c) = I_noise + Σ_k c_k I_k.
        """
        c = _checks.vector(c, "c", length=self.terms.shape[0])
        return self.noise + np.tensordot(c, self.terms, axes=(0, 0))


def _noise_part(model, lambda0: float, rtol: float, controller=None) -> np.ndarray:
    d = model.n_params
    probe = _filters(model, np.array([0.3, 1.1]), controller)[1]
    if not np.any(probe):
        # H does not depend on θ (FIR, OE, grey box) in open loop: no noise information.
        return np.zeros((d, d))
    return lambda0 * converged_integral(
        lambda om: _outer_re(_filters(model, om, controller)[1]), rtol=rtol, what="noise information"
    )


def _coerce(model, controller):
    """python-control / scipy systems as idmpc models and feedbacks (one rule for all)."""
    return as_model(model), as_feedback(controller)


def information_basis(model, lambda0: float, order: int, *, rtol: float = 1e-12,
                      controller=None) -> InformationBasis:
    """Basis for the finite-correlation (MA / partial-correlation) parametrization.

    Φ_u(ω) = c₀ + 2 Σ_{k=1}^{M−1} c_k cos kω, so
    I_k = (1/2π)∫ Re{F_u F_u*} b_k(ω) dω with b₀ = 1, b_k = 2 cos kω.

    Parameters
    ----------
    model : model object (see :mod:`idmpc.models`), evaluated at its ``theta``.
    lambda0 : float
        Noise variance λ₀.
    order : int
        M, the number of correlation coefficients.
    controller : object with ``freqresp(omega)``, optional
        A fixed LTI feedback u = r − C(q) y (closed-loop experiment); the spectrum
        is then that of the reference r.
    rtol : float
        Relative tolerance of the adaptive quadrature.

    Returns
    -------
    InformationBasis
        I(c) = noise + Σ c_k terms[k], per sample.
    """
    model, controller = _coerce(model, controller)
    lambda0 = _checks.positive(lambda0, "lambda0")
    order = _checks.integer(order, "order", minimum=1)
    k = np.arange(order)

    def integrand(om):
        S = _outer_re(_filters(model, om, controller)[0])  # (n, d, d)
        basis = np.where(k == 0, 1.0, 2.0) * np.cos(np.multiply.outer(om, k))  # (n, M)
        return basis[:, :, None, None] * S[:, None, :, :]

    terms = converged_integral(integrand, rtol=rtol, what="input information")
    return InformationBasis(_noise_part(model, lambda0, rtol, controller), terms, "moving_average")


def line_information_basis(model, lambda0: float, frequencies, *, rtol: float = 1e-12,
                           controller=None) -> InformationBasis:
    """Basis for a line spectrum on the grid ``frequencies`` [rad/sample].

    A line of power a_j at ω_j contributes a_j Re{F_u(ω_j) F_u(ω_j)*}.

    Parameters
    ----------
    model : idmpc model
        At its θ.
    lambda0 : float
        Noise variance λ₀.
    frequencies : array_like
        The line grid ω_j [rad/sample].
    rtol : float
        Relative tolerance of the noise part's quadrature.
    controller : LinearFeedback, optional
        Closed-loop experiment u = r − C(q) y (the lines are then the reference's).

    Returns
    -------
    InformationBasis
        I(a) = noise + Σ a_j terms[j], per sample, one term per line.
    """
    model, controller = _coerce(model, controller)
    lambda0 = _checks.positive(lambda0, "lambda0")
    w = LineSpectrum(frequencies, np.zeros(np.size(frequencies))).frequencies
    terms = _outer_re(_filters(model, w, controller)[0])
    if not np.all(np.isfinite(terms)):
        bad = w[~np.all(np.isfinite(terms), axis=(1, 2))]
        raise StabilityError(
            f"the sensitivity has a pole at line frequencies {bad} rad/sample (an integrator "
            "at ω = 0?): remove those lines"
        )
    return InformationBasis(_noise_part(model, lambda0, rtol, controller), terms, "lines", w)


def information_matrix(model, spectrum, lambda0: float, *, rtol: float = 1e-12,
                       controller=None) -> np.ndarray:
    """Per-sample information I(Φ_u) of ``model`` at its θ for an input ``spectrum``.

    Parameters
    ----------
    model : model object (see :mod:`idmpc.models`).
    spectrum : MovingAverageSpectrum, AutoregressiveSpectrum or LineSpectrum
    lambda0 : float
        Noise variance λ₀.

    controller : object with ``freqresp(omega)``, optional
        Closed-loop experiment u = r − C(q) y; ``spectrum`` is then Φ_r.
    rtol : float
        Relative tolerance of the adaptive quadrature.

    Returns
    -------
    ndarray, shape (d, d)
        I such that cov(θ̂) ≈ λ₀ (N I)⁻¹.

    Examples
    --------
    >>> I = idmpc.information_matrix(idmpc.fir([1.0, 0.5]), idmpc.white_spectrum(2.0), lambda0=0.5)
    >>> np.round(I, 12)   # white input of power 2: I = 2·identity, cov θ̂ ≈ λ₀ (N I)⁻¹
    array([[2., 0.],
           [0., 2.]])
    """
    model, controller = _coerce(model, controller)
    if isinstance(spectrum, MovingAverageSpectrum):
        return information_basis(model, lambda0, spectrum.order, rtol=rtol,
                                 controller=controller).evaluate(spectrum.correlations)
    if isinstance(spectrum, LineSpectrum):
        basis = line_information_basis(model, lambda0, spectrum.frequencies, rtol=rtol,
                                       controller=controller)
        return basis.evaluate(spectrum.powers)
    if isinstance(spectrum, AutoregressiveSpectrum):
        lambda0 = _checks.positive(lambda0, "lambda0")
        part = converged_integral(
            lambda om: _outer_re(_filters(model, om, controller)[0])
            * spectrum.density(om)[:, None, None],
            rtol=rtol, what="input information",
        )
        return part + _noise_part(model, lambda0, rtol, controller)
    raise InputTypeError(
        "spectrum must be a MovingAverageSpectrum, AutoregressiveSpectrum or LineSpectrum, "
        f"got {type(spectrum).__name__}"
    )


# --------------------------------------------------------------- closed forms
def fir_information(correlations, nb: int) -> np.ndarray:
    """FIR closed form I = Toeplitz(R_u(0), …, R_u(nb−1)) (thesis (4.21) is 2I).

    Parameters
    ----------
    correlations : array_like
        R_u(0), R_u(1), … (at least nb values; missing lags are zero).
    nb : int
        Number of FIR coefficients.

    Returns
    -------
    ndarray, shape (nb, nb)
        The per-sample information (cov θ̂ ≈ λ₀ (N I)⁻¹).
    """
    r = _checks.vector(correlations, "correlations", min_length=1)
    col = np.zeros(nb)
    col[: min(nb, r.size)] = r[:nb]
    return toeplitz(col)


def arx_information(a, b, lambda0: float, input_filter, *, nk: int = 1) -> np.ndarray:
    """ARX closed form I = E φφᵀ, φ(t) = [−y(t−1)…−y(t−na), u(t−nk)…u(t−nk−nb+1)].

    The input is u = h(q) w with w white of unit variance (so Φ_u = |h(e^{iω})|²);
    A y = B u + e. The joint process [y, u, w] lags form a state X with
    X(t+1) = F X(t) + G [w(t), e(t)]ᵀ, whose stationary covariance solves the
    discrete Lyapunov equation P = F P Fᵀ + G Σ Gᵀ; φ is a selection of X.
    This is independent of the frequency-domain :func:`information_matrix`.

    Parameters
    ----------
    a, b : array_like
        A(q) = 1 + a₁q⁻¹ + … and B(q) coefficients.
    lambda0 : float
        Noise variance λ₀.
    input_filter : array_like
        h of u = h(q) w (FIR coefficients in powers of q⁻¹).
    nk : int
        Input delay [samples].

    Returns
    -------
    ndarray, shape (na + nb, na + nb)
        I = E φφᵀ.
    """
    a = _checks.vector(np.atleast_1d(a), "a")
    b = _checks.vector(np.atleast_1d(b), "b", min_length=1)
    h = _checks.vector(np.atleast_1d(input_filter), "input_filter", min_length=1)
    lambda0 = _checks.positive(lambda0, "lambda0")
    nk = _checks.integer(nk, "nk", minimum=1)
    na, nb, m = a.size, b.size, h.size - 1
    ny, nu, nw = max(na, 1), nb + nk - 1, max(m, 1)
    n = ny + nu + nw
    iy, iu, iw = 0, ny, ny + nu
    # u(t) = h0 w(t) + Σ_{j≥1} h_j w(t−j)  -> row over X(t) plus direct w(t) term
    u_row = np.zeros(n)
    u_row[iw : iw + m] = h[1:]
    # y(t) = −Σ a_i y(t−i) + Σ_k b_k u(t−nk−k+1) + e(t)
    y_row = np.zeros(n)
    y_row[iy : iy + na] = -a
    for k in range(nb):
        y_row[iu + nk + k - 1] += b[k]
    F = np.zeros((n, n))
    G = np.zeros((n, 2))
    F[iy] = y_row
    G[iy, 1] = 1.0
    F[iy + 1 : iy + ny, iy : iy + ny - 1] = np.eye(ny - 1)
    F[iu] = u_row
    G[iu, 0] = h[0]
    F[iu + 1 : iu + nu, iu : iu + nu - 1] = np.eye(nu - 1)
    G[iw, 0] = 1.0
    F[iw + 1 : iw + nw, iw : iw + nw - 1] = np.eye(nw - 1)
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1.0:
        raise StabilityError("arx_information: A(q) is not stable, the process is not stationary")
    P = solve_discrete_lyapunov(F, G @ np.diag([1.0, lambda0]) @ G.T)
    S = np.zeros((na + nb, n))
    S[:na, iy : iy + na] = -np.eye(na)
    for k in range(nb):
        S[na + k, iu + nk + k - 1] = 1.0
    return S @ P @ S.T
