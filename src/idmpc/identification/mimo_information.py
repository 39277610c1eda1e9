"""The information a multivariable experiment gives, affine in the input's matrix spectrum.

For an innovations model with Λ = L Lᵀ, the one-step predictor's gradient is
ψ(t) = H⁻¹(q) (∂G(q) u(t) + ∂H(q) e(t)) and the average information per sample of an open-
loop experiment (theory §3 with several channels) is

    Ī_ij = (1/2π) ∫ Re tr[W_i(ω) Φu(ω) W_j(ω)ᴴ] dω + Ī_ij^noise,    W_i = L⁻¹ H⁻¹ ∂_iG,

    Ī_ij^noise = (1/2π) ∫ Re tr[V_i(ω) V_j(ω)ᴴ] dω,    V_i = L⁻¹ H⁻¹ ∂_iH L,

so N samples give N Ī. With tr[W_i Φ W_jᴴ] = tr[Φ (W_jᴴ W_i)] the input part is linear in the
entries of Φu: for a moving-average spectrum Φu(ω) = Σ_{|k|≤M} R_k e^{−ikω} (R_{−k} = R_kᵀ)
each entry (R_k)_ab multiplies a fixed d × d matrix, the Fourier coefficient of
[W_jᴴ W_i]_ba (:func:`mimo_information_basis`); for a line spectrum (a multisine with one
Hermitian PSD matrix P_k per frequency) the integral is a sum (:func:`line_information`).
The integrals are evaluated on a uniform frequency grid (the trapezoid rule, exponentially
accurate for the rational integrands here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.models.innovations import frequency_sensitivities
from idmpc.models.state_filter import predictor_sensitivities

__all__ = ["MIMOInformationBasis", "line_information", "mimo_information_basis", "sample_information",
           "whitened"]


def whitened(structure, omega, noise_covariance=None):
    """The whitened sensitivities the information is built from.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
    omega : array_like, shape (n_ω,)
        Frequencies [rad/sample].
    noise_covariance : array_like, shape (ny, ny), optional
        Λ, when the structure's model carries none.

    Returns
    -------
    W : ndarray, shape (n_ω, ny, nu, d)
        L⁻¹ H⁻¹ ∂G (Λ = L Lᵀ).
    V : ndarray, shape (n_ω, ny, ny, d)
        L⁻¹ H⁻¹ ∂H L.
    """
    m = structure.matrices()
    if noise_covariance is not None:
        m = m.with_noise(m.K, noise_covariance)          # checked there: symmetric, PSD
    if m.noise_covariance is None:
        raise InputError("the information needs the noise covariance Λ: give the model one "
                         "(model.with_noise(K, Λ)) or pass noise_covariance=", field="noise_covariance")
    try:
        L = np.linalg.cholesky(m.noise_covariance)
    except np.linalg.LinAlgError:
        raise InputError("noise_covariance Λ must be positive definite: an output measured without noise "
                         "would be known exactly", field="noise_covariance") from None
    Li = np.linalg.inv(L)
    _, H = m.freqresp(omega)
    dG, dH = frequency_sensitivities(structure, omega)
    Hi = np.linalg.inv(H)                                   # (n_ω, ny, ny)
    W = np.einsum("ab,wbc,wcud->wadu", Li, Hi, dG).transpose(0, 1, 3, 2)      # (n_ω, ny, nu, d)
    V = np.einsum("ab,wbc,wcud,ue->waed", Li, Hi, dH, L)                       # (n_ω, ny, ny, d)
    return W, V


@dataclass(frozen=True, eq=False)
class MIMOInformationBasis:
    """Ī(Φu) = noise + Σ_{k=0}^{M} Σ_ab (R_k)_ab coefficients[k, a, b] (per sample).

    Attributes
    ----------
    noise : ndarray, shape (d, d)
        The noise's share Ī^noise (zero for output error).
    coefficients : ndarray, shape (M + 1, nu, nu, d, d)
        The matrix each correlation entry multiplies; for k ≥ 1 it already holds the
        R_{−k} = R_kᵀ half of the spectrum.
    """

    noise: np.ndarray
    coefficients: np.ndarray

    @property
    def order(self) -> int:
        """M, the largest lag."""
        return self.coefficients.shape[0] - 1

    def information(self, correlations) -> np.ndarray:
        """Ī for correlations R_0 … R_M.

        Parameters
        ----------
        correlations : array_like, shape (M + 1, nu, nu)
            R_k = E u(t + k) u(t)ᵀ (R_0 symmetric).

        Returns
        -------
        ndarray, shape (d, d)
            Per sample; N samples give N times it.
        """
        R = np.asarray(correlations, dtype=float)
        if R.shape != self.coefficients.shape[:3]:
            raise DimensionError(f"correlations must have shape {self.coefficients.shape[:3]}, got {R.shape}",
                                 field="correlations")
        return self.noise + np.einsum("kab,kabij->ij", R, self.coefficients)


def mimo_information_basis(structure, order: int, *, grid: int = 1024,
                           noise_covariance=None) -> MIMOInformationBasis:
    """The affine map from a moving-average matrix spectrum's correlations to Ī.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀ (``matrices()`` with Λ, ``derivatives()``).
    order : int
        M, the spectrum's largest lag.
    grid : int
        Frequencies of the quadrature over [0, 2π) (a power of two; ≥ 4 (M + 1)).
    noise_covariance : array_like, shape (ny, ny), optional
        Λ, when the structure's model does not carry one.

    Returns
    -------
    MIMOInformationBasis
    """
    M = _checks.integer(order, "order", minimum=0)
    n = _checks.integer(grid, "grid", minimum=4 * (M + 1))
    omega = 2 * np.pi * np.arange(n) / n
    W, V = whitened(structure, omega, noise_covariance)
    # G_ij(ω) = W_jᴴ W_i (nu × nu); the entry (R_k)_ab pairs with [G_ij]_ba e^{−ikω}
    G = np.einsum("wyaj,wybi->wbaij", W.conj(), W)            # [w, b, a, i, j] = (W_jᴴ W_i)_ab … transposed
    # Fourier coefficients c_k = (1/n) Σ_ω e^{−ikω} G(ω) for k = −M … M
    F = np.fft.fft(G, axis=0) / n                              # F[k] = (1/n) Σ e^{−i 2π k l / n} G_l
    coef = np.empty((M + 1, *G.shape[1:]))
    coef[0] = F[0].real
    for k in range(1, M + 1):
        # R_k e^{−ikω} and R_kᵀ e^{+ikω}: the second pairs (R_k)_ab with [G]_ab at e^{+ikω}
        coef[k] = F[k].real + np.swapaxes(F[-k], 0, 1).real
    coef = 0.5 * (coef + np.swapaxes(coef, 3, 4))              # Ī is symmetric
    noise = np.einsum("wyed,wyef->df", V.conj(), V).real / n
    return MIMOInformationBasis(0.5 * (noise + noise.T), coef)


def sample_information(structure, u, *, noise_covariance=None, grid: int = 1024) -> np.ndarray:
    """The information of one given input record: Σ_t ψ_u(t) Λ⁻¹ ψ_u(t)ᵀ + N Ī^noise.

    ψ_u = ∂ŷ/∂θ at θ₀ driven by this u (the plant and the predictor started at rest, as the
    record is), so the number holds for this very signal over its N samples — transient
    included — not for its spectrum's expectation; the noise's share (zero for output error)
    is its stationary value.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀, with Λ (or pass ``noise_covariance``).
    u : array_like, shape (N, nu)
    noise_covariance : array_like, shape (ny, ny), optional
    grid : int
        Quadrature frequencies of the noise's share.

    Returns
    -------
    ndarray, shape (d, d)
    """
    m = structure.matrices()
    if noise_covariance is not None:
        m = m.with_noise(m.K, noise_covariance)
    if m.noise_covariance is None:
        raise InputError("the structure carries no noise covariance Λ: pass noise_covariance=",
                         field="noise_covariance")
    u = np.asarray(u, dtype=float).reshape(-1, m.nu)
    y = m.with_noise(None, m.noise_covariance).simulate(u)    # noise-free: ψ's share of u alone
    _, dy = predictor_sensitivities(m, structure.derivatives(), y, u)
    W = np.linalg.cholesky(np.linalg.inv(m.noise_covariance))
    z = np.einsum("ji,tjd->tid", W, dy).reshape(-1, dy.shape[2])
    info = z.T @ z
    noise = mimo_information_basis(structure, 0, grid=grid, noise_covariance=noise_covariance).noise
    return 0.5 * (info + info.T) + u.shape[0] * noise


def line_information(structure, frequencies, powers, *, grid: int = 1024,
                     noise_covariance=None) -> np.ndarray:
    """Ī for a multisine with matrix line powers (and the noise's share).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
    frequencies : array_like, shape (L,)
        Line frequencies ω_k in (0, π) [rad/sample].
    powers : array_like, shape (L, nu, nu)
        Hermitian PSD P_k: the line's share of the input covariance is Re P_k (a real
        signal u(t) = Re Σ_k c_k e^{iω_k t} with P_k = c_k c_kᴴ / 2).
    grid : int
        Frequencies of the noise integral.
    noise_covariance : array_like, shape (ny, ny), optional

    Returns
    -------
    ndarray, shape (d, d)
        Per sample.
    """
    w = np.asarray(frequencies, dtype=float).reshape(-1)
    P = np.asarray(powers, dtype=complex)
    if P.ndim != 3 or P.shape[0] != w.size or P.shape[1] != P.shape[2]:
        raise DimensionError(f"powers must have shape ({w.size}, nu, nu), got {P.shape}", field="powers")
    if np.any((w <= 0) | (w >= np.pi)):
        raise InputError("line frequencies must lie in (0, π) rad/sample", field="frequencies")
    W, _ = whitened(structure, w, noise_covariance)
    # a real line at ±ω_k: P_k at +ω_k and its conjugate at −ω_k, tr[W P Wᴴ] summed
    info = np.einsum("kyai,kab,kybj->ij", W, P, W.conj()).real
    base = mimo_information_basis(structure, 0, grid=grid, noise_covariance=noise_covariance)
    return base.noise + 0.5 * (info + info.T)
