"""The output power a matrix input spectrum causes, affine in its correlations.

For y = G(q) u with Φu(ω) = Σ_{|k|≤M} R_k e^{−ikω} (R_{−k} = R_kᵀ), output i's power is

    E y_i² = (1/2π) ∫ [G Φu Gᴴ]_ii dω = Σ_k Σ_ab (R_k)_ab c_i[k, a, b],
    c_i[0, a, b] = (1/2π) ∫ Re G_ia conj(G_ib) dω,   c_i[k, a, b] = (1/π) ∫ Re G_ia conj(G_ib) e^{−ikω} dω,

a linear function of the correlations: a bound on it is a linear constraint of the
moving-average design (how far the experiment may move each output from its operating
point, the levels of a tank that must not overflow).
"""

from __future__ import annotations

import numpy as np

from idmpc import _checks

__all__ = ["output_power_coefficients"]


def output_power_coefficients(structure, order: int, *, grid: int = 1024) -> np.ndarray:
    """c[k, a, b, i]: the share of (R_k)_ab in output i's power (see the module docstring).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox or InnovationsModel
        At θ₀ (``matrices()``), or the model itself.
    order : int
        M, the spectrum's largest lag.
    grid : int
        Quadrature frequencies over [0, 2π) (≥ 4 (M + 1)); exact for M < grid / 2 up to the
        aliasing of G's impulse response beyond grid samples.

    Returns
    -------
    ndarray, shape (M + 1, nu, nu, ny)
    """
    M = _checks.integer(order, "order", minimum=0)
    n = _checks.integer(grid, "grid", minimum=4 * (M + 1))
    model = structure.matrices() if hasattr(structure, "matrices") else structure
    G, _ = model.freqresp(2 * np.pi * np.arange(n) / n)             # (n, ny, nu)
    P = np.einsum("wia,wib->wabi", G, G.conj())                     # G_ia conj(G_ib)
    F = np.fft.fft(P, axis=0) / n                                   # (1/n) Σ e^{−ikω} P
    c = np.empty((M + 1, *P.shape[1:]))
    c[0] = F[0].real
    for k in range(1, M + 1):
        # R_k e^{−ikω} pairs (R_k)_ab with P_ab; R_kᵀ e^{+ikω} pairs it with P_ba at +k
        c[k] = F[k].real + np.swapaxes(F[-k], 0, 1).real
    return c
