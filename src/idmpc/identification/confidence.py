"""The χ² quantile of a confidence ellipsoid: χ²_α(d) over all d parameters (the thesis) or
χ²_α(rank V''_app) over the directions an application sees (theory §2)."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from idmpc.errors import InputError

__all__ = ["DOF_CHOICES", "chi2_quantile", "numerical_rank"]

#: The χ² degrees-of-freedom rules.
DOF_CHOICES = ("full", "rank")


def numerical_rank(H: np.ndarray, tol: float = 1e-6) -> int:
    """The rank of a PSD matrix judged on its diagonally scaled form (unit-free).

    Parameters
    ----------
    H : ndarray, shape (d, d)
        A symmetric PSD matrix.
    tol : float
        Eigenvalues above ``tol`` × the largest count.

    Returns
    -------
    int
    """
    # 1e-6 relative: an estimated V''_app carries numerical noise of about that size in
    # the directions the application ignores (a rank-one static-gain requirement, say)
    # judged on D H D with D = diag(H)^(-1/2): the rank must not depend on the parameters'
    # units (a plant's J = 4.6e-3 kg m² beside Jr = 2.5e-5 kg m² spreads the eigenvalues of H
    # over 11 decades while every direction matters to the application)
    dg = np.sqrt(np.maximum(np.diag(H), 0.0))
    keep = dg > 0
    if not np.any(keep):
        return 0
    Hs = H[np.ix_(keep, keep)] / np.outer(dg[keep], dg[keep])
    w = np.linalg.eigvalsh(0.5 * (Hs + Hs.T))
    return int(np.sum(w > tol * max(w[-1], 1e-300)))


def chi2_quantile(alpha: float, dof: str, H: np.ndarray) -> tuple[float, int]:
    """χ²_α(d) for dof="full" (the thesis) or χ²_α(rank V'') for dof="rank" (theory §2).

    Parameters
    ----------
    alpha : float
        The confidence level α ∈ (0, 1).
    dof : {"full", "rank"}
        The degrees-of-freedom rule.
    H : ndarray, shape (d, d)
        V''_app (its size, or its rank).

    Returns
    -------
    quantile : float
        χ²_α(k).
    k : int
        The degrees of freedom used.
    """
    if dof not in DOF_CHOICES:
        raise InputError(f"dof must be 'full' or 'rank', got {dof!r}")
    k = H.shape[0] if dof == "full" else max(numerical_rank(H), 1)
    return float(chi2.ppf(alpha, k)), k
