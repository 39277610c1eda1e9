"""Subspace identification of multivariable state-space models (CVA-weighted N4SID).

What practitioners run first on a new rig: no initial guess, the order read from the
singular values, the initial state estimated. The steps:

1. Block Hankel matrices of past inputs/outputs Wp = [Up; Yp] and future Uf, Yf (``horizon``
   block rows each) and the LQ factorization of [Uf; Wp; Yf].
2. The future outputs' part explained by the past once the future inputs are removed
   (the oblique projection, L₃₂ of the LQ factor), weighted by the future outputs'
   conditional covariance to the power −½ (canonical variate analysis: its singular values
   are the canonical correlations between past and future, 1 for a noise-free state
   direction, about √(horizon·ny / N) for noise). The order is where they fall off: the
   largest ratio σ_k / σ_{k+1} among k ≤ ``max_order``, unless given.
3. A and C from the shift invariance of the extended observability matrix Γ.
4. B, D, the innovations gain K and the initial state x₀ by one linear least-squares fit
   given (A, C): the innovations are first estimated by a long VARX predictor (order
   ``horizon``), after which y(t) − ê(t) = C Aᵗ x₀ + Σ C A^{t−k−1} (B u(k) + K ê(k)) + D u(t)
   is linear in (x₀, B, D, K). A K whose predictor A − K C is unstable is replaced by the
   stable spectral factor (:func:`stable_gain`). Λ is the covariance of the final model's
   one-step prediction errors.

The model is the start of :func:`idmpc.identification.pem_ss.pem_ss`, which refines it to
the prediction-error (maximum-likelihood) estimate with its covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lstsq, qr, solve_discrete_are, sqrtm, svd

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.models.innovations import InnovationsModel
from idmpc.models.state_filter import state_filter

__all__ = ["SubspaceResult", "n4sid", "stable_gain"]


@dataclass(frozen=True, eq=False)
class SubspaceResult:
    """A subspace estimate.

    Attributes
    ----------
    model : InnovationsModel
        (A, B, C, D, K) with Λ (``noise_covariance``).
    x0 : ndarray, shape (n,)
        Estimated initial state of the (first) experiment.
    singular_values : ndarray
        The weighted singular values (canonical correlations), descending.
    order : int
        The order used.
    suggested_order : int
        The order the singular values suggest (the largest log gap up to ``max_order``).
    horizon : int
        Block rows of the past and the future.
    """

    model: InnovationsModel
    x0: np.ndarray
    singular_values: np.ndarray
    order: int
    suggested_order: int
    horizon: int

    def to_dict(self) -> dict:
        """The estimate as JSON-ready data.

        Returns
        -------
        dict
            The model and the singular values, JSON-ready.
        """
        m = self.model
        return {"method": "n4sid (CVA weighting)", "order": self.order,
                "suggested_order": self.suggested_order, "horizon": self.horizon,
                "singular_values": self.singular_values.tolist(),
                "A": m.A.tolist(), "B": m.B.tolist(), "C": m.C.tolist(), "D": m.D.tolist(),
                "K": m.K.tolist(), "noise_covariance": m.noise_covariance.tolist(),
                "x0": self.x0.tolist(), "poles": [[float(p.real), float(p.imag)] for p in m.poles()]}


def _hankel(Z: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix with ``rows`` block rows of Z's samples start, start+1, …"""
    k = Z.shape[1]
    H = np.empty((rows * k, cols))
    for r in range(rows):
        H[r * k:(r + 1) * k] = Z[start + r:start + r + cols].T
    return H


def _suggest(sv: np.ndarray, max_order: int) -> int:
    top = min(max_order, sv.size - 1)
    s = np.maximum(sv[: top + 1], np.finfo(float).tiny)
    return int(np.argmax(np.log(s[:-1]) - np.log(s[1:])) + 1)


def n4sid(data: IOData, order: int | None = None, *, max_order: int = 10, horizon: int | None = None,
          feedthrough: bool = False) -> SubspaceResult:
    """Identify (A, B, C, D, K, Λ) and x₀ from multivariable data by subspace projection.

    Parameters
    ----------
    data : IOData
        One experiment (the first is used when the record holds several), nu ≥ 1 inputs,
        ny ≥ 1 outputs, signals around zero (``data.detrend()``).
    order : int, optional
        Model order n; default: the order the singular values suggest.
    max_order : int
        Largest order considered for the suggestion.
    horizon : int, optional
        Block rows of the past and future (also the order of the VARX that estimates the
        innovations); default max(⌈2 max_order / ny⌉, max_order + 1 … capped by the data).
    feedthrough : bool
        Estimate a direct term D (default: D = 0, a sampled plant behind a hold).

    Returns
    -------
    SubspaceResult

    Raises
    ------
    InputError
        Data too short for the horizon, a constant input channel (not persistently exciting),
        an order the data cannot support.
    """
    if not isinstance(data, IOData):
        raise InputError(f"n4sid takes an IOData record (load_data(...) or IOData(u, y)), got "
                         f"{type(data).__name__}", field="data")
    data = data.experiments()[0] if data.n_experiments > 1 else data
    U, Y = data.U, data.Y
    N, nu, ny = U.shape[0], U.shape[1], Y.shape[1]
    _excitation_check(U, data.input_names)
    max_order = _checks.integer(max_order, "max_order", minimum=1)
    i = _checks.integer(horizon, "horizon", minimum=1) if horizon is not None else \
        max(int(np.ceil(2 * max_order / ny)), max_order + 1)
    j = N - 2 * i + 1
    if j < 2 * i * (nu + ny) + 10:
        need = 2 * i * (nu + ny) + 10 + 2 * i - 1
        raise InputError(f"N = {N} samples are too few for horizon {i} with {nu} inputs and {ny} outputs "
                         f"(need more than {need}); lower horizon= or max_order=",
                         field="horizon")
    Up, Uf = _hankel(U, 0, i, j), _hankel(U, i, i, j)
    Yp, Yf = _hankel(Y, 0, i, j), _hankel(Y, i, i, j)
    H = np.vstack([Uf, Up, Yp, Yf]) / np.sqrt(j)
    R = qr(H.T, mode="r")[0].T[:, : H.shape[0]]          # H = R Qᵀ (an LQ factorization)
    a, b = nu * i, nu * i + (nu + ny) * i
    L32, L33 = R[b:, a:b], R[b:, b:]
    cov_f = L32 @ L32.T + L33 @ L33.T                    # Yf's covariance once Uf is removed
    W = np.real(sqrtm(np.linalg.inv(cov_f)))
    Usv, sv, _ = svd(W @ L32, full_matrices=False)
    suggested = _suggest(sv, max_order)
    n = suggested if order is None else _checks.integer(order, "order", minimum=1)
    if n > min(ny * i - 1, sv.size - 1):
        raise InputError(f"order {n} needs horizon > {int(np.ceil((n + 1) / ny))} (ny × horizon > n); "
                         f"raise horizon=", field="order")
    Gamma = np.linalg.solve(W, Usv[:, :n] * np.sqrt(sv[:n]))
    C = Gamma[:ny]
    A = lstsq(Gamma[:-ny], Gamma[ny:])[0]
    e_hat = _varx_innovations(U, Y, i)
    B, D, K, x0 = _input_matrices(A, C, U, Y, e_hat, feedthrough)
    lam_varx = e_hat[i:].T @ e_hat[i:] / (N - i)
    K = stable_gain(A, C, K, 0.5 * (lam_varx + lam_varx.T))
    model = InnovationsModel(A, B, C, D, K=K, Ts=data.Ts, input_names=data.input_names,
                             output_names=data.output_names)
    # the VARX innovations are poor where a short VARX cannot follow slow output-error
    # dynamics, and then so is the K fitted to them: keep K only if it predicts better
    # than no noise model at all (K = 0, the simulation)
    candidates = []
    for gain in (K, np.zeros_like(K)):
        m = model.with_noise(gain, None)
        eps = Y - m.predict(Y, U, x0)
        lam = eps[i:].T @ eps[i:] / (N - i)
        lam = 0.5 * (lam + lam.T)
        candidates.append((np.linalg.slogdet(lam)[1] if np.all(np.isfinite(lam)) else np.inf, gain, lam))
    _, gain, lam = min(candidates, key=lambda c: c[0])
    return SubspaceResult(model.with_noise(gain, lam), x0, sv, n, suggested, i)


def stable_gain(A, C, K, lam) -> np.ndarray:
    """The innovations gain with a stable predictor (A − K C inside the unit circle) and the
    same output spectrum as (A, C, K, Λ).

    A least-squares K can leave the predictor unstable, which no prediction-error method can
    start from. The spectral factor with a stable predictor is the Kalman gain for the noise
    covariances the model implies (Q = K Λ Kᵀ, S = K Λ, R = Λ), from the Riccati equation.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    C : ndarray, shape (ny, n)
    K : ndarray, shape (n, ny)
    lam : ndarray, shape (ny, ny)
        Innovations covariance, positive definite.

    Returns
    -------
    ndarray, shape (n, ny)
        K itself when its predictor is already stable; zero when the Riccati equation has
        no stabilizing solution and A is stable (output error); otherwise K.
    """
    if np.abs(np.linalg.eigvals(A - K @ C)).max() < 1:
        return K
    try:
        P = solve_discrete_are(A.T, C.T, K @ lam @ K.T, lam, s=K @ lam)
        gain = (A @ P @ C.T + K @ lam) @ np.linalg.inv(C @ P @ C.T + lam)
    except (np.linalg.LinAlgError, ValueError):
        gain = None
    if gain is not None and np.all(np.isfinite(gain)) and np.abs(np.linalg.eigvals(A - gain @ C)).max() < 1:
        return gain
    return np.zeros_like(K) if np.abs(np.linalg.eigvals(A)).max() < 1 else K


def _excitation_check(U: np.ndarray, names) -> None:
    spread = U.std(axis=0)
    scale = max(float(np.abs(U).max()), 1e-300)
    for k, s in enumerate(spread):
        if s <= 1e-12 * scale or s == 0:
            raise InputError(f"input {names[k]!r} is constant: it excites nothing (not persistently "
                             "exciting); drop the channel or excite it", field="u")
    if U.shape[1] > 1:
        c = np.corrcoef(U.T)
        if np.linalg.cond(c) > 1e10:
            raise InputError("the input channels are linearly dependent (one is a combination of the "
                             "others): their effects cannot be told apart; excite them independently",
                             field="u")


def _varx_innovations(U: np.ndarray, Y: np.ndarray, order: int) -> np.ndarray:
    """One-step prediction errors of a least-squares VARX of the given order (zero for the
    first ``order`` samples, which have no full past)."""
    N = U.shape[0]
    Z = np.hstack([U, Y])
    Phi = np.hstack([Z[order - k - 1:N - k - 1] for k in range(order)])
    theta = lstsq(Phi, Y[order:])[0]
    e = np.zeros_like(Y)
    e[order:] = Y[order:] - Phi @ theta
    return e


def _input_matrices(A, C, U, Y, e_hat, feedthrough: bool):
    """(B, D, K, x₀) by least squares given (A, C), with the VARX innovations ê."""
    N, nu = U.shape
    ny, n = C.shape
    # the response of output row r to one unit entry of B (or K) at (state s, channel c)
    def responses(signal):
        m = signal.shape[1]
        drive = np.zeros((N, n, n * m))
        for s in range(n):
            drive[:, s, s * m:(s + 1) * m] = signal
        x = state_filter(A, drive)                        # (N, n, n m)
        return np.einsum("rs,tsk->trk", C, x)             # (N, ny, n m)

    free = np.zeros((N, ny, n))                           # C Aᵗ
    P = np.eye(n)
    for t in range(N):
        free[t] = C @ P
        P = A @ P
    blocks = [free, responses(U), responses(e_hat)]
    if feedthrough:
        Dcols = np.zeros((N, ny, ny * nu))
        for r in range(ny):
            Dcols[:, r, r * nu:(r + 1) * nu] = U
        blocks.append(Dcols)
    Phi = np.concatenate(blocks, axis=2).reshape(N * ny, -1)
    target = (Y - e_hat).reshape(-1)
    if not np.all(np.isfinite(Phi)):
        raise DimensionError("the estimated A is unstable and its free response overflows over the "
                             "record; choose another order", field="order")
    sol = lstsq(Phi, target)[0]
    x0 = sol[:n]
    B = sol[n:n + n * nu].reshape(n, nu)
    K = sol[n + n * nu:n + n * nu + n * ny].reshape(n, ny)
    D = sol[n + n * nu + n * ny:].reshape(ny, nu) if feedthrough else np.zeros((ny, nu))
    return B, D, K, x0
