"""Least-squares identification of multivariable ARX and FIR models (matrix polynomials).

    y(t) + A₁ y(t−1) + … + A_na y(t−na) = Σ_j Σ_{k<nb_ij} b_ij,k u_j(t − nk_ij − k) + e(t)

with A_k ny × ny and, for each output i and input j, nb_ij coefficients after a delay of
nk_ij samples (na = 0 is FIR). Every output's equation shares the past outputs and is
linear in its own coefficients, so θ̂ is least squares per output row; the rows' errors are
correlated through Λ, which gives the cross-covariances of the estimate
cov(θ̂_i, θ̂_j) = Λ_ij (Φᵢᵀ Φᵢ)⁻¹ Φᵢᵀ Φⱼ (Φⱼᵀ Φⱼ)⁻¹ (exact for the least-squares estimate
with white e).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lstsq

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.models.innovations import InnovationsModel

__all__ = ["ARXEstimate", "arx_mimo"]


@dataclass(frozen=True, eq=False)
class ARXEstimate:
    """A multivariable ARX estimate.

    Attributes
    ----------
    A : ndarray, shape (na, ny, ny)
        A₁ … A_na.
    b : dict
        (i, j) → coefficients of u_j in output i's equation, shape (nb_ij,).
    nk : ndarray, shape (ny, nu)
        Delays [samples].
    theta : ndarray, shape (d,)
        Every coefficient, output row by output row (A's row i, then b_i1, b_i2 …).
    covariance : ndarray, shape (d, d)
    noise_covariance : ndarray, shape (ny, ny)
    names : tuple of str
    Ts : float
    input_names, output_names : tuple of str
    """

    A: np.ndarray
    b: dict
    nk: np.ndarray
    theta: np.ndarray
    covariance: np.ndarray
    noise_covariance: np.ndarray
    names: tuple
    Ts: float
    input_names: tuple
    output_names: tuple

    @property
    def std(self) -> np.ndarray:
        """Standard errors of θ̂."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def model(self) -> InnovationsModel:
        """The estimate as an innovations state-space model (a non-minimal realization whose
        state holds the past outputs and inputs; its predictor is the ARX equation itself)."""
        na, ny = self.A.shape[0], self.A.shape[1]
        nu = self.nk.shape[1]
        lag = max((self.nk[i, j] + self.b[i, j].size - 1 for i in range(ny) for j in range(nu)
                   if self.b[i, j].size), default=0)
        # coefficient of u(t − k), k = 0 … lag, as ny × nu matrices
        Bk = np.zeros((lag + 1, ny, nu))
        for (i, j), coef in self.b.items():
            for k, c in enumerate(coef):
                Bk[self.nk[i, j] + k, i, j] = c
        n = na * ny + lag * nu
        C = np.zeros((ny, n))
        for k in range(na):
            C[:, k * ny:(k + 1) * ny] = -self.A[k]
        for k in range(1, lag + 1):
            C[:, na * ny + (k - 1) * nu:na * ny + k * nu] = Bk[k]
        D = Bk[0]
        A = np.zeros((n, n))
        B = np.zeros((n, nu))
        K = np.zeros((n, ny))
        if na:
            A[:ny] = C
            B[:ny] = D
            K[:ny] = np.eye(ny)
            A[ny:na * ny, :(na - 1) * ny] = np.eye((na - 1) * ny)
        if lag:
            B[na * ny:na * ny + nu] = np.eye(nu)
            A[na * ny + nu:, na * ny:n - nu] = np.eye((lag - 1) * nu)
        return InnovationsModel(A, B, C, D, K=K if na else None, Ts=self.Ts,
                                noise_covariance=self.noise_covariance,
                                input_names=self.input_names, output_names=self.output_names)

    def to_dict(self) -> dict:
        """The estimate as JSON-ready data.

        Returns
        -------
        dict
            Orders, θ̂, covariance and fit, JSON-ready.
        """
        return {"method": "least squares (ARX)", "na": int(self.A.shape[0]),
                "nb": [[int(self.b[i, j].size) for j in range(self.nk.shape[1])]
                       for i in range(self.A.shape[1])],
                "nk": self.nk.tolist(), "A": self.A.tolist(),
                "names": list(self.names), "theta": self.theta.tolist(), "std": self.std.tolist(),
                "noise_covariance": self.noise_covariance.tolist()}


def _orders(value, name: str, ny: int, nu: int, minimum: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim == 0:
        arr = np.full((ny, nu), arr)
    if arr.shape != (ny, nu):
        raise DimensionError(f"{name} must be one number or an {ny} × {nu} table (output × input), got "
                             f"shape {arr.shape}", field=name)
    if not np.issubdtype(arr.dtype, np.integer) and not np.all(arr == np.round(arr)):
        raise InputError(f"{name} must hold whole numbers of samples, got {value!r}", field=name)
    arr = arr.astype(int)
    if arr.min() < minimum:
        raise InputError(f"{name} must be ≥ {minimum}, got {value!r}", field=name)
    return arr


def arx_mimo(data: IOData, na: int, nb, nk=1) -> ARXEstimate:
    """Least-squares estimate of a multivariable ARX (na ≥ 1) or FIR (na = 0) model.

    Parameters
    ----------
    data : IOData
        nu inputs, ny outputs; each experiment's first samples (the longest lag) start
        the regression, no transient is invented across experiment boundaries.
    na : int
        Order of the output polynomial (0 for FIR).
    nb : int or array_like, shape (ny, nu)
        Number of coefficients per output–input pair (0 leaves the input out).
    nk : int or array_like, shape (ny, nu)
        Delay per pair [samples] (0 is a direct feedthrough).

    Returns
    -------
    ARXEstimate

    Raises
    ------
    InputError
        Orders that do not fit the channels, too few samples, a regressor the data do not
        excite (named).
    """
    if not isinstance(data, IOData):
        raise InputError(f"arx_mimo takes an IOData record, got {type(data).__name__}", field="data")
    ny, nu = data.ny, data.nu
    na = _checks.integer(na, "na", minimum=0)
    nb = _orders(nb, "nb", ny, nu, 0)
    nk = _orders(nk, "nk", ny, nu, 0)
    lag = max(na, int((nk + nb - 1)[nb > 0].max(initial=0)))
    rows, targets = [[] for _ in range(ny)], [[] for _ in range(ny)]
    for exp in data.experiments():
        Y, U = exp.Y, exp.U
        N = Y.shape[0]
        if N <= lag + 1:
            raise InputError(f"an experiment of {N} samples is shorter than the longest lag {lag}",
                             field="data")
        t = np.arange(lag, N)
        past_y = [-Y[t - k] for k in range(1, na + 1)]           # each (T, ny)
        for i in range(ny):
            cols = [p for p in past_y]
            for j in range(nu):
                cols += [U[t - nk[i, j] - k, j][:, None] for k in range(nb[i, j])]
            rows[i].append(np.hstack(cols) if cols else np.zeros((t.size, 0)))
            targets[i].append(Y[t, i])
    Phi = [np.vstack(r) for r in rows]
    Yt = [np.concatenate(v) for v in targets]
    names, thetas, resid = [], [], []
    for i in range(ny):
        if Phi[i].shape[1] == 0:
            raise InputError(f"output {data.output_names[i]!r} has no regressor (na = 0 and nb = 0)",
                             field="nb")
        if Phi[i].shape[0] <= Phi[i].shape[1]:
            raise InputError(f"{Phi[i].shape[0]} samples cannot determine the {Phi[i].shape[1]} "
                             f"coefficients of output {data.output_names[i]!r}", field="data")
        labels = [f"a{k}[{i + 1},{c + 1}]" for k in range(1, na + 1) for c in range(ny)]
        labels += [f"b[{i + 1},{j + 1}]({nk[i, j] + k})" for j in range(nu) for k in range(nb[i, j])]
        _identifiable(Phi[i], labels)
        th = lstsq(Phi[i], Yt[i])[0]
        thetas.append(th)
        resid.append(Yt[i] - Phi[i] @ th)
        names += labels
    E = np.column_stack(resid)
    T = E.shape[0]
    lam = E.T @ E / (T - np.mean([p.shape[1] for p in Phi]))
    lam = 0.5 * (lam + lam.T)
    cov = _row_covariance(Phi, lam)
    A = np.zeros((na, ny, ny))
    b = {}
    for i, th in enumerate(thetas):
        for k in range(na):
            A[k, i] = th[k * ny:(k + 1) * ny]
        pos = na * ny
        for j in range(nu):
            b[i, j] = th[pos:pos + nb[i, j]].copy()
            pos += nb[i, j]
    return ARXEstimate(A, b, nk, np.concatenate(thetas), cov, lam, tuple(names), data.Ts,
                       data.input_names, data.output_names)


def _identifiable(Phi: np.ndarray, labels) -> None:
    scale = np.linalg.norm(Phi, axis=0)
    if np.any(scale == 0):
        raise InputError(f"regressor {labels[int(np.flatnonzero(scale == 0)[0])]!r} is zero on these data: "
                         "that input is not excited (or its delay leaves no samples)", field="u")
    s = np.linalg.svd(Phi / scale, compute_uv=False)
    if s[-1] <= 1e-10 * s[0]:
        raise InputError(f"the regressors are linearly dependent (condition {s[0] / s[-1]:.2g}): the data "
                         "do not excite every coefficient (a constant or repeated input channel, or "
                         "orders too high); lower the orders or excite the inputs independently",
                         field="u")


def _row_covariance(Phi: list, lam: np.ndarray) -> np.ndarray:
    """cov of the stacked per-row least-squares estimates with correlated row errors."""
    G = [np.linalg.pinv(P) for P in Phi]       # (ΦᵢᵀΦᵢ)⁻¹Φᵢᵀ
    sizes = [P.shape[1] for P in Phi]
    off = np.concatenate([[0], np.cumsum(sizes)])
    cov = np.zeros((off[-1], off[-1]))
    for i in range(len(Phi)):
        for j in range(len(Phi)):
            cov[off[i]:off[i + 1], off[j]:off[j + 1]] = lam[i, j] * G[i] @ G[j].T
    return 0.5 * (cov + cov.T)
