"""Prediction models and disturbance observers of the linear MPC (theory §8).

Every model becomes the same MPC prediction form

    s_{j+1} = A s_j + B u_j,     ŷ_j = C s_j + d̂    (d̂ held over the horizon),

plus a linear *observer* that, at each sample k, builds the initial state s₀
and the disturbance estimate d̂ from the controller's memory m_k and the new
measurement y_k, and then updates the memory with the applied input u_k:

    s₀ = S_m m_k + S_y y_k,    d̂ = D_m m_k + D_y y_k,
    m_{k+1} = A_m m_k + B_my y_k + B_mu u_k.

* FIR (thesis (4.14)–(4.15)): s = m = [u_{k−1} … u_{k−n}], d̂ = y_k − C s.
* ARX (thesis (4.27)–(4.30)): A(q)(y − d) = B(q)u with d constant; the state holds
  measured outputs minus d̂ and past inputs; d̂_k = d̂_{k−1} + y_k − ŷ_{k|k−1}.
  (The thesis keeps separate lags of d; holding d over its lags too, as here, is
  the same for na = 1 and keeps the estimate's recursion stable.)
* Any other model (OE, state space, grey box): the model's own state driven by
  the applied inputs, d̂ = y_k − C x̂_k (an output disturbance, as for FIR).

``estimator="state"`` is the MPC that measures the plant's state instead: no disturbance
estimate (d̂ ≡ 0), s₀ from the measured signals. It exists for FIR and ARX models, whose
state *is* measured signals (past inputs; past outputs and inputs) in coordinates that do
not depend on θ; for other models the state's coordinates change with θ and there is no
"true state" for a controller of another θ to measure.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import BadCoefficients, tf2ss

from idmpc.errors import DimensionError, InputError

__all__ = ["PredictionModel", "as_statespace", "prediction_model"]


@dataclass(frozen=True, eq=False)
class PredictionModel:
    """The MPC prediction form and its observer (all matrices dense, small).

    Attributes
    ----------
    A, B, C : ndarray
        The prediction model x_{k+1} = A x_k + B u_k, y_k = C x_k: (n, n), (n,), (n,).
    Sm, Sy : ndarray
        The state estimate from the memory and the measurement, s = Sm m + Sy y: (n, nm), (n,).
    Dm, Dy : ndarray, float
        The output disturbance estimate d = Dm m + Dy y: (nm,), scalar.
    Am, Bmy, Bmu : ndarray
        The memory's update m_{k+1} = Am m_k + Bmy y_k + Bmu u_k: (nm, nm), (nm,), (nm,).
    uprev : int
        The index in the memory of the last applied input u_{k−1}.
    kind : str
        The model structure it came from.
    """

    A: np.ndarray   # (n, n)
    B: np.ndarray   # (n,)
    C: np.ndarray   # (n,)
    Sm: np.ndarray  # (n, nm)
    Sy: np.ndarray  # (n,)
    Dm: np.ndarray  # (nm,)
    Dy: float
    Am: np.ndarray  # (nm, nm)
    Bmy: np.ndarray  # (nm,)
    Bmu: np.ndarray  # (nm,)
    uprev: int      # index in m of the last applied input u_{k−1}
    kind: str

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_memory(self) -> int:
        return int(self.Am.shape[0])


def as_statespace(model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the model's input–output map G (discrete, SISO).

    Parameters
    ----------
    model : PolynomialModel, StateSpaceModel or GreyBoxModel
        A SISO model.

    Returns
    -------
    tuple of ndarray
        (A, B, C, D), discrete.
    """
    if hasattr(model, "discretize"):
        ss = model.discretize()
        return ss.A, ss.B, ss.C, ss.D
    if hasattr(model, "A") and np.ndim(model.A) == 2:
        return model.A, model.B, model.C, model.D
    (num, den), _ = model.transfer_functions()
    n = max(len(num), len(den))
    num = np.concatenate((num, np.zeros(n - len(num))))
    den = np.concatenate((den, np.zeros(n - len(den))))
    if n == 1:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[num[0] / den[0]]])
    with warnings.catch_warnings():
        # leading zeros of B (the delay) are expected, not "badly conditioned"
        warnings.simplefilter("ignore", BadCoefficients)
        A, B, C, D = tf2ss(num, den)  # polynomials in q⁻¹ padded to equal length = in q
    return A, B, C, D


def _shift(n: int) -> np.ndarray:
    S = np.zeros((n, n))
    S[1:, :-1] = np.eye(n - 1)
    return S


def _fir(model, observer: bool = True) -> PredictionModel:
    b, nk = model.theta[model._slice("b")], model.nk
    if nk < 1:
        raise InputError("MPC needs a strictly proper model (nk ≥ 1): u_k cannot affect y_k")
    n = b.size + nk - 1
    C = np.zeros(n)
    C[nk - 1 :] = b  # slot m−1 holds u_{k−m}
    A, B = _shift(n), np.eye(n)[0]
    return PredictionModel(A=A, B=B, C=C, Sm=np.eye(n), Sy=np.zeros(n),
                           Dm=-C if observer else np.zeros(n), Dy=1.0 if observer else 0.0,
                           Am=A, Bmy=np.zeros(n), Bmu=B, uprev=0, kind="fir" if observer else "fir-state")


def _arx(model, observer: bool = True) -> PredictionModel:
    a, b, nk = model.theta[model._slice("a")], model.theta[model._slice("b")], model.nk
    if nk < 1:
        raise InputError("MPC needs a strictly proper model (nk ≥ 1): u_k cannot affect y_k")
    na, nb = a.size, b.size
    L = max(nb + nk - 2, 0)          # input lags u_{k−1} … u_{k−L} in s
    n = na + L
    # s = [w_k … w_{k−na+1}, u_{k−1} … u_{k−L}],  w = y − d
    A = np.zeros((n, n))
    B = np.zeros(n)
    A[0, :na] = -a
    for i in range(1, nb + 1):       # w_{k+1} gets b_i u_{k+2−nk−i}
        lag = nk + i - 2             # u_{k−lag}; lag 0 is the decision u_k
        if lag == 0:
            B[0] += b[i - 1]
        else:
            A[0, na + lag - 1] += b[i - 1]
    A[1:na, : na - 1] = np.eye(na - 1)
    if L:
        B[na] = 1.0
        A[na + 1 :, na : n - 1] = np.eye(L - 1)
    C = np.eye(n)[0]
    # memory m = [y_{k−1} … y_{k−na}, u_{k−1} … u_{k−Lm}, d̂_{k−1}], Lm = nb + nk − 1
    Lm = nb + nk - 1
    nm = na + Lm + 1
    iy, iu, idd = 0, na, na + Lm
    # ŷ_{k|k−1} = −Σ a_i y_{k−i} + Σ b_i u_{k−nk−i+1} + A(1) d̂_{k−1}
    pred = np.zeros(nm)
    pred[iy : iy + na] = -a
    for i in range(1, nb + 1):
        pred[iu + nk + i - 2] += b[i - 1]
    pred[idd] = 1.0 + a.sum()
    # d̂_k = d̂_{k−1} + y_k − ŷ_{k|k−1}
    Dm = -pred
    Dm[idd] += 1.0
    Dy = 1.0
    if not observer:   # the state measured: w = y, no disturbance estimate
        Dm, Dy = np.zeros(nm), 0.0
    # s₀: w_{k−i} = y_{k−i} − d̂_k (i = 0 … na−1), u lags copied
    Sm = np.zeros((n, nm))
    Sy = np.zeros(n)
    Sy[0] = 1.0
    for i in range(1, na):
        Sm[i, iy + i - 1] = 1.0
    Sm[:na] -= np.outer(np.ones(na), Dm)
    Sy[:na] -= Dy
    for j in range(L):
        Sm[na + j, iu + j] = 1.0
    # memory update
    Am = np.zeros((nm, nm))
    Bmy = np.zeros(nm)
    Bmu = np.zeros(nm)
    Bmy[iy] = 1.0
    Am[iy + 1 : iy + na, iy : iy + na - 1] = np.eye(na - 1)
    Bmu[iu] = 1.0
    Am[iu + 1 : iu + Lm, iu : iu + Lm - 1] = np.eye(Lm - 1)
    Am[idd] = Dm
    Bmy[idd] = Dy
    return PredictionModel(A=A, B=B, C=C, Sm=Sm, Sy=Sy, Dm=Dm, Dy=Dy, Am=Am, Bmy=Bmy, Bmu=Bmu,
                           uprev=iu, kind="arx" if observer else "arx-state")


def _statespace(model) -> PredictionModel:
    A, B, C, D = as_statespace(model)
    if np.any(np.abs(D) > 1e-14 * max(1.0, np.max(np.abs(C)))):
        raise InputError("MPC needs a strictly proper model (D = 0): u_k cannot affect y_k")
    n = A.shape[0]
    B, C = np.asarray(B, dtype=float)[:, 0], np.asarray(C, dtype=float)[0]
    nm = n + 1  # m = [x̂_k, u_{k−1}]
    Sm = np.hstack([np.eye(n), np.zeros((n, 1))])
    Am = np.zeros((nm, nm))
    Am[:n, :n] = A
    Bmu = np.concatenate([B, [1.0]])
    return PredictionModel(A=A, B=B, C=C, Sm=Sm, Sy=np.zeros(n), Dm=np.concatenate([-C, [0.0]]),
                           Dy=1.0, Am=Am, Bmy=np.zeros(nm), Bmu=Bmu, uprev=n, kind="statespace")


def prediction_model(model, estimator: str = "observer") -> PredictionModel:
    """The MPC prediction form of ``model`` (FIR, ARX, or any other linear model).

    ``estimator``: "observer" (an output-disturbance estimate, as above) or "state" (the
    plant's state measured, d̂ ≡ 0: FIR and ARX models only).

    Parameters
    ----------
    model : model
        A linear model (FIR, ARX, any G(q)).
    estimator : {"observer", "state"}
        How the MPC estimates its state.

    Returns
    -------
    PredictionModel
    """
    if estimator not in ("observer", "state"):
        raise InputError(f"estimator must be 'observer' or 'state', got {estimator!r}", field="estimator")
    observer = estimator == "observer"
    structure = getattr(model, "structure", None)
    if structure == "fir" or (getattr(model, "is_linear_regression", False) and model.na == 0):
        return _fir(model, observer)
    if structure == "arx" or getattr(model, "is_linear_regression", False):
        return _arx(model, observer)
    if not observer:
        raise InputError(f"estimator 'state' needs a FIR or ARX model, whose state is measured signals; "
                         f"a {structure or type(model).__name__} model's state has coordinates that "
                         "depend on θ, so use estimator 'observer'", field="estimator")
    if not hasattr(model, "freqresp"):
        raise DimensionError(f"cannot build an MPC prediction model from {type(model).__name__}")
    return _statespace(model)
