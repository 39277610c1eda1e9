"""k-step-ahead prediction of a plant model on a record: ŷ(t | t − k) through an EKF.

The field's second validation number beside the simulation: how well the model predicts
k samples ahead from what was measured up to then. An output-error fit has no noise
model of its own, so the predictor states one: an extended Kalman filter on the model's
sampled map, with a stated measurement noise and process noise a
small fraction of each state's scale (the caller gives the noise level, e.g. the
estimation's residual level). At every t it corrects x̂(t | t) with y(t) and
rolls the model k samples ahead from it under the recorded inputs. With no process noise
the prediction tends to the simulation; with much, to the measurement itself.
"""

from __future__ import annotations

import numpy as np

from idmpc import _checks
from idmpc.errors import DivergenceError, InputError

__all__ = ["plant_prediction"]


def plant_prediction(model, u, y, horizon: int, *, x0=None, measurement_std=None,
                     process_noise: float = 1e-3) -> np.ndarray:
    """ŷ(t | t − horizon) of a plant model over a record.

    Parameters
    ----------
    model : PlantModel
        The model at its θ.
    u : array_like, shape (N, m)
        The excitation (as :meth:`PlantModel.simulate` takes it).
    y : array_like, shape (N, ny)
        The measured quantities.
    horizon : int
        k ≥ 1, in samples.
    x0 : array_like, shape (n,), optional
        The filter's prior mean (default: the model's x0).
    measurement_std : array_like, shape (ny,), optional
        The measurement noise's standard deviations [the outputs' units] (default: the
        root mean square of y's sample-to-sample differences, a rough noise level).
    process_noise : float
        The process noise's standard deviation per sample, as a fraction of each state's
        scale (``plant.x_scale``).

    Returns
    -------
    ndarray, shape (N, ny)
        ŷ(t | t − k); NaN for t < k.

    Raises
    ------
    DivergenceError
        The filter lost the record (its estimate or covariance not finite).
    """
    k = _checks.integer(horizon, "horizon", minimum=1)
    U = model.delayed_inputs(u)
    Y = np.asarray(y, dtype=float).reshape(U.shape[0], -1)
    N, ny = Y.shape
    if ny != model.n_outputs:
        raise InputError(f"y must have {model.n_outputs} columns, got {ny}", field="y")
    if k >= N:
        raise InputError(f"horizon ({k}) must be shorter than the record ({N} samples)", field="horizon")
    fun = model.linearized_step()
    th = model.theta
    scale = np.asarray(model.plant.x_scale, dtype=float)
    Q = np.diag((process_noise * scale) ** 2)
    if measurement_std is None:
        sd = np.sqrt(np.mean(np.diff(Y, axis=0) ** 2, axis=0) / 2.0)
    else:
        sd = _checks.vector(measurement_std, "measurement_std", length=ny)
    R = np.diag(np.maximum(sd, 1e-12 * (1.0 + np.abs(Y).max(axis=0))) ** 2)
    x = np.array(model.x0 if x0 is None else _checks.vector(x0, "x0", length=model.plant.n), dtype=float)
    P = np.diag((10 * process_noise * scale) ** 2)
    out = np.full((N, ny), np.nan)
    for t in range(N):
        _, _, yh, C = (np.asarray(v) for v in fun(x, U[t], th))
        yh = yh.reshape(-1)
        S = C @ P @ C.T + R
        G = np.linalg.solve(S, C @ P).T              # P Cᵀ S⁻¹
        x = x + G @ (Y[t] - yh)
        IG = np.eye(x.size) - G @ C
        P = IG @ P @ IG.T + G @ R @ G.T              # Joseph form
        if t + k < N:                                # k samples ahead from x̂(t | t)
            xf = x
            for j in range(t, t + k):
                xf = np.asarray(fun(xf, U[j], th)[0]).reshape(-1)
            out[t + k] = np.asarray(fun(xf, U[t + k], th)[2]).reshape(-1)
        xn, A, _, _ = (np.asarray(v) for v in fun(x, U[t], th))
        x, P = xn.reshape(-1), A @ P @ A.T + Q
        P = 0.5 * (P + P.T)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise DivergenceError(f"the k-step predictor's filter lost the record at sample {t}: check the "
                                  "model and the noise levels", field="horizon")
    return out
