"""Exact state recursions x(t+1) = A x(t) + drive(t), free of loops over time.

The one-step predictor of an innovations model and its parameter sensitivities are all
recursions of this form with known drives (the predictor's is B̄ u + K y; a sensitivity's
is ∂Ā x̂ + ∂B̄ u + ∂K y). :func:`state_filter` runs any number of them at once: in the
complex Schur basis A = Z T Zᴴ the recursion decouples into first-order filters solved by
back substitution (one ``scipy.signal.lfilter`` call per state over all columns), which
stays accurate for repeated or clustered poles, unlike a transfer-function conversion.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import schur
from scipy.signal import lfilter

__all__ = ["predictor_sensitivities", "predictor_states", "state_filter"]


def state_filter(A, drive, x0=None) -> np.ndarray:
    """States of x(t+1) = A x(t) + drive(t) for t = 0 … N−1.

    Parameters
    ----------
    A : array_like, shape (n, n)
    drive : array_like, shape (N, n) or (N, n, k)
        The forcing of each sample (k recursions sharing A: one per column).
    x0 : array_like, shape (n,) or (n, k), optional
        The initial states x(0); zero by default.

    Returns
    -------
    ndarray, shape of ``drive``
        x(0), x(1), …, x(N−1) (x(N) is not returned).
    """
    A = np.asarray(A, dtype=float)
    drive = np.asarray(drive, dtype=float)
    N, n = drive.shape[:2]
    flat = drive.reshape(N, n, -1)
    k = flat.shape[2]
    start = np.zeros((n, k)) if x0 is None else np.broadcast_to(
        np.asarray(x0, dtype=float).reshape(n, -1), (n, k))
    if n == 0:
        return np.zeros_like(drive)
    T, Z = schur(A, output="complex")
    # state-major layout (n, N, k): every basis change is one matrix product
    X = np.ascontiguousarray(flat.transpose(1, 0, 2)).reshape(n, -1)
    Zh = Z.conj().T
    w = np.empty(X.shape, dtype=complex)     # complex @ real is not a BLAS product: split it
    w.real, w.imag = Zh.real @ X, Zh.imag @ X
    w = w.reshape(n, N, k)
    z0 = Zh @ start
    z = np.zeros((n, N, k), dtype=complex)
    for i in range(n - 1, -1, -1):
        inp = w[i] + np.tensordot(T[i, i + 1:], z[i + 1:], axes=1) if i < n - 1 else w[i]
        # out(t) = T_ii out(t−1) + inp(t−1), out(0) = z0: lfilter's state carries z0
        z[i], _ = lfilter([0.0, 1.0], [1.0, -T[i, i]], inp, axis=0, zi=z0[i][None, :])
    x = np.real(Z @ z.reshape(n, -1)).reshape(n, N, k).transpose(1, 0, 2)
    return x.reshape(drive.shape)


def predictor_states(model, y, u, x0=None):
    """x̂(t | t−1) of the one-step predictor, and its matrices.

    Parameters
    ----------
    model : InnovationsModel
    y : ndarray, shape (N, ny)
    u : ndarray, shape (N, nu)
    x0 : ndarray, shape (n,), optional

    Returns
    -------
    x : ndarray, shape (N, n)
    K : ndarray, shape (n, ny)
        The innovations gain (zeros for output error).
    Abar : ndarray, shape (n, n)
        A − K C, the predictor's dynamics.
    """
    K = model.K if model.K is not None else np.zeros((model.A.shape[0], model.C.shape[0]))
    Abar = model.A - K @ model.C
    x = state_filter(Abar, u @ (model.B - K @ model.D).T + y @ K.T, x0)
    return x, K, Abar


def predictor_sensitivities(model, derivatives, y, u, x0=None, dx0=None):
    """One-step predictions of an innovations model, and their derivatives.

    x̂(t+1) = (A − K C) x̂(t) + (B − K D) u(t) + K y(t),  ŷ(t) = C x̂(t) + D u(t).

    Parameters
    ----------
    model : InnovationsModel
        (A, B, C, D, K) at θ; K None is output error (the simulation).
    derivatives : list of tuple
        Per parameter, (∂A, ∂B, ∂C, ∂D, ∂K) (∂K None or zeros when K is fixed).
    y : ndarray, shape (N, ny)
    u : ndarray, shape (N, nu)
    x0 : ndarray, shape (n,), optional
        x̂(0); zero by default.
    dx0 : ndarray, shape (n, p), optional
        ∂x̂(0)/∂(p further parameters), e.g. the identity when x̂(0) is estimated.

    Returns
    -------
    yhat : ndarray, shape (N, ny)
    dyhat : ndarray, shape (N, ny, d + p)
        ∂ŷ/∂θ_i for the d model parameters, then the p initial-state columns.
    """
    C, D = model.C, model.D
    n = model.A.shape[0]
    x, K, Abar = predictor_states(model, y, u, x0)
    yhat = x @ C.T + u @ D.T
    cols = []
    for dA, dB, dC, dD, dK in derivatives:
        dK = np.zeros_like(K) if dK is None else dK
        dAbar = dA - dK @ C - K @ dC
        dBbar = dB - dK @ D - K @ dD
        cols.append(x @ dAbar.T + u @ dBbar.T + y @ dK.T)
    d = len(cols)
    p = 0 if dx0 is None else dx0.shape[1]
    dyhat = np.zeros((yhat.shape[0], yhat.shape[1], d + p))
    if d or p:
        drive = np.zeros((x.shape[0], n, d + p))
        if d:
            drive[:, :, :d] = np.stack(cols, axis=2)
        start = np.zeros((n, d + p))
        if p:
            start[:, d:] = dx0
        S = state_filter(Abar, drive, start)     # ∂x̂/∂θ, (N, n, d + p)
        dyhat = np.tensordot(S, C, axes=([1], [1])).transpose(0, 2, 1)
        for i, (_, _, dC, dD, _) in enumerate(derivatives):
            dyhat[:, :, i] += x @ dC.T + u @ dD.T
    return yhat, dyhat
