"""KKT residuals of a QP solution, for tests and for reporting solution quality."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["kkt_residuals"]


def kkt_residuals(P, q, A, l, u, z, dual) -> dict[str, float]:
    """Residuals of min ½zᵀPz + qᵀz s.t. l ≤ Az ≤ u at (z, dual) (OSQP sign convention).

    P is the full symmetric matrix. Returns the infinity norms of stationarity
    P z + q + Aᵀ y, primal infeasibility, dual sign violation and complementarity.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        The full symmetric Hessian.
    q : ndarray, shape (n,)
        The linear term.
    A : ndarray or sparse, shape (p, n)
        The constraint matrix.
    l, u : ndarray, shape (p,)
        The bounds.
    z : ndarray, shape (n,)
        The primal point.
    dual : ndarray, shape (p,)
        The multipliers.

    Returns
    -------
    dict
        "stationarity", "primal", "sign", "complementarity" (∞-norms).
    """
    P = sp.csr_matrix(P)
    A = sp.csr_matrix(A)
    Az = A @ z
    stationarity = P @ z + q + A.T @ dual
    primal = np.maximum(np.maximum(l - Az, Az - u), 0.0)
    # y ≥ 0 where the upper bound binds, ≤ 0 where the lower one does
    y_pos, y_neg = np.maximum(dual, 0.0), np.minimum(dual, 0.0)
    finite_u = np.isfinite(u)
    finite_l = np.isfinite(l)
    comp = np.concatenate([
        y_pos[finite_u] * (u[finite_u] - Az[finite_u]),
        -y_neg[finite_l] * (Az[finite_l] - l[finite_l]),
    ])
    sign = np.concatenate([y_pos[~finite_u], -y_neg[~finite_l]])
    norm = lambda v: float(np.max(np.abs(v))) if v.size else 0.0  # noqa: E731
    return {"stationarity": norm(stationarity), "primal": norm(primal),
            "dual_sign": norm(sign), "complementarity": norm(comp)}
