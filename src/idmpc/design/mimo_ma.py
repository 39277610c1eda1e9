"""The least-power moving-average matrix spectrum for several inputs, and its realization.

A spectrum Φu(ω) = Σ_{|k|≤M} R_k e^{−ikω} (R_{−k} = R_kᵀ) is nonnegative at every frequency
exactly when R_k = Σ_i Q[i, i + k] (blocks of nu × nu) for some Q ⪰ 0 of size (M + 1) nu —
the matrix form of the trace parametrization (Φ = Γᴴ Q Γ with Γ = [I; e^{−iω} I; …]), so
positivity is exact, not sampled on a grid. With Q as the variable,

    minimize  tr R_0   s.t.  N Ī(R) ⪰ R_req,   Q ⪰ 0,   (R_0)_cc ≤ p_c,

Ī affine in the R_k (:func:`~idmpc.identification.mimo_information.mimo_information_basis`).
The realization is exact too: with Q = L Lᵀ (L's blocks L_j, nu × r), the signal
u(t) = Σ_j L_j w(t + j) of white w (unit covariance) has correlations Σ_j L_j L_{j+k}ᵀ = R_k.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from idmpc import _checks
from idmpc.design.mimo_multisine import check_requirement, requirement_margin
from idmpc.errors import DimensionError, SolverError
from idmpc.identification.mimo_information import mimo_information_basis
from idmpc.status import Status, from_cvxpy

__all__ = ["MIMOMADesign", "design_mimo_ma", "realize_mimo_ma"]


@dataclass(frozen=True, eq=False)
class MIMOMADesign:
    """A designed moving-average matrix spectrum.

    Attributes
    ----------
    correlations : ndarray, shape (M + 1, nu, nu)
        R_0 … R_M (R_k = E u(t + k) u(t)ᵀ).
    gram : ndarray, shape ((M + 1) nu, (M + 1) nu)
        Q ⪰ 0 with R_k = Σ_i Q[i, i + k]: the positivity certificate.
    total_power : float
        tr R_0.
    information : ndarray, shape (d, d)
        N Ī of the design.
    requirement : ndarray, shape (d, d)
    margin : float
        Smallest eigenvalue of R_req^{-1/2} N Ī R_req^{-1/2} minus 1.
    status : Status
    """

    correlations: np.ndarray
    gram: np.ndarray
    total_power: float
    information: np.ndarray
    requirement: np.ndarray
    margin: float
    status: Status

    @property
    def order(self) -> int:
        """M, the largest lag."""
        return self.correlations.shape[0] - 1

    def spectrum(self, omega) -> np.ndarray:
        """Φu(e^{iω}), shape (n_ω, nu, nu), Hermitian PSD."""
        w = np.asarray(omega, dtype=float).reshape(-1)
        R = self.correlations
        out = np.broadcast_to(R[0].astype(complex), (w.size, *R[0].shape)).copy()
        for k in range(1, R.shape[0]):
            e = np.exp(-1j * k * w)[:, None, None]
            out += R[k] * e + R[k].T * e.conj()
        return out


def _gram_blocks(Q, M: int, nu: int):
    """R_k = Σ_i Q[i, i + k] (blocks) as cvxpy expressions."""
    def block(i, j):
        return Q[i * nu:(i + 1) * nu, j * nu:(j + 1) * nu]
    return [sum(block(i, i + k) for i in range(M + 1 - k)) for k in range(M + 1)]


def design_mimo_ma(structure, N: int, order: int, requirement, *, channel_power=None,
                   noise_covariance=None, grid: int = 1024, solver: str = "CLARABEL") -> MIMOMADesign:
    """The least total power moving-average spectrum whose information meets the requirement.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀, with Λ (or pass ``noise_covariance``).
    N : int
        Experiment length [samples].
    order : int
        M, the largest correlation lag.
    requirement : array_like, shape (d, d)
        R_req, symmetric PSD: N Ī ⪰ R_req.
    channel_power : array_like, shape (nu,), optional
        Bounds on each input's power (R_0)_cc.
    noise_covariance : array_like, shape (ny, ny), optional
    grid : int
        Quadrature frequencies of the information (see ``mimo_information_basis``).
    solver : str

    Returns
    -------
    MIMOMADesign

    Raises
    ------
    SolverError
        Infeasible or failed, with the solver's status.
    """
    N = _checks.integer(N, "N", minimum=1)
    M = _checks.integer(order, "order", minimum=0)
    basis = mimo_information_basis(structure, M, grid=grid, noise_covariance=noise_covariance)
    C, noise = basis.coefficients, basis.noise
    nu, d = C.shape[1], C.shape[3]
    R = check_requirement(requirement, d)
    # scaling as in the multisine design: θ by a flat unit-power input's information, power by s
    flat = N * np.einsum("aaij->ij", C[0])
    D = 1.0 / np.sqrt(np.maximum(np.diag(flat + N * noise), 1e-300))
    DD = np.outer(D, D)
    s = max(np.linalg.eigvalsh(R * DD)[-1], 1e-300) / max(np.linalg.eigvalsh(flat * DD)[-1], 1e-300)
    Q = cp.Variable(((M + 1) * nu, (M + 1) * nu), PSD=True)
    Rk = _gram_blocks(Q, M, nu)
    flatC = (C * DD).reshape(M + 1, nu * nu, d * d)
    terms = [cp.reshape(Rk[k], (nu * nu,), order="C") @ flatC[k] for k in range(M + 1)]
    info = cp.reshape(N * ((noise * DD).reshape(-1) + s * sum(terms)), (d, d), order="C")
    cons = [0.5 * (info + info.T) >> R * DD]
    if channel_power is not None:
        bound = np.asarray(channel_power, dtype=float).reshape(-1)
        if bound.shape != (nu,) or np.any(bound <= 0):
            raise DimensionError(f"channel_power must be {nu} positive bounds, got {channel_power!r}",
                                 field="channel_power")
        cons.append(cp.diag(Rk[0]) <= bound / s)
    prob = cp.Problem(cp.Minimize(cp.trace(Rk[0])), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise SolverError(f"the moving-average design failed in {solver}: {exc}", field="solver") from None
    status = from_cvxpy(prob.status)
    if status not in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE) or Q.value is None:
        raise SolverError(f"the moving-average design is {prob.status}", field="requirement")
    vals, vecs = np.linalg.eigh(0.5 * (Q.value + Q.value.T))
    gram = s * (vecs * np.maximum(vals, 0.0)) @ vecs.T             # exactly PSD
    corr = np.array([sum(gram[i * nu:(i + 1) * nu, (i + k) * nu:(i + k + 1) * nu] for i in range(M + 1 - k))
                     for k in range(M + 1)])
    achieved = N * basis.information(corr)
    return MIMOMADesign(corr, gram, float(np.trace(corr[0])), achieved, R, requirement_margin(achieved, R),
                        status)


def realize_mimo_ma(design: MIMOMADesign, n: int, *, seed=None) -> np.ndarray:
    """A signal with the designed spectrum exactly (in expectation): u(t) = Σ_j L_j w(t + j).

    Parameters
    ----------
    design : MIMOMADesign
    n : int
        Samples.
    seed : int, optional
        Of the white noise w (reproducible).

    Returns
    -------
    ndarray, shape (n, nu)
    """
    n = _checks.integer(n, "n", minimum=1)
    M = design.order
    nu = design.correlations.shape[1]
    vals, vecs = np.linalg.eigh(design.gram)
    keep = vals > 1e-12 * max(vals.max(), 1e-300)
    L = vecs[:, keep] * np.sqrt(vals[keep])                      # Q = L Lᵀ, ((M+1) nu, r)
    w = _checks.rng(_checks.seed(seed)).standard_normal((n + M, L.shape[1]))
    return sum(w[j:j + n] @ L[j * nu:(j + 1) * nu].T for j in range(M + 1))
