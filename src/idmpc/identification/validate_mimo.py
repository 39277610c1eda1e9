"""Validation of multivariable models, output by output.

For each output i: the simulation fit and the k-step prediction fit (NRMSE, %), the
whiteness of its prediction errors ε_i (Ljung–Box, lags 1…M) and, for each input j, the
independence of ε_i from u_j (lags 0…M), each a χ² test at the stated level (the
statistics of the SISO :func:`~idmpc.identification.validate.residual_analysis`). The
fitted parameters' share is not taken out: a multivariable estimate makes the errors
orthogonal to its sensitivities only in the Λ⁻¹-weighted sum over outputs, not output by
output, so the SISO correction does not apply; without it each test is exact on fresh data
and conservative on the estimation data (fewer false alarms than 1 − level).
Each test alone has false-alarm rate 1 − level; with ny + ny·nu tests about
(ny + ny·nu)(1 − level) false alarms are expected on a correct model, which the summary
states.

The initial state of the validation record is not known: it is estimated (the responses
are linear in x₀), for the simulation from the simulation and for the predictions from the
predictor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.identification.validate import lagged, nrmse_fit, portmanteau
from idmpc.models.innovations import InnovationsModel
from idmpc.models.state_filter import predictor_sensitivities, predictor_states

__all__ = ["MIMOValidation", "fit_initial_state", "k_step_prediction", "validate_mimo"]


def _model(model) -> InnovationsModel:
    """The InnovationsModel of a model or an estimate."""
    if isinstance(model, InnovationsModel):
        return model
    inner = getattr(model, "model", None)
    if isinstance(inner, InnovationsModel):
        return inner
    raise InputError(f"expected an InnovationsModel or a multivariable estimate, got {type(model).__name__}",
                     field="model")


def fit_initial_state(model: InnovationsModel, Y, U, *, predictor: bool = True) -> np.ndarray:
    """The x₀ that best fits the record (least squares; the responses are linear in x₀).

    Parameters
    ----------
    model : InnovationsModel
    Y : ndarray, shape (N, ny)
    U : ndarray, shape (N, nu)
    predictor : bool
        Fit the one-step predictor (True) or the simulation (output error).

    Returns
    -------
    ndarray, shape (n,)
    """
    m = model if predictor else model.with_noise(None, model.noise_covariance)
    yhat, dy = predictor_sensitivities(m, [], Y, U, None, np.eye(model.order))
    J = dy.reshape(-1, model.order)
    return np.linalg.lstsq(J, (Y - yhat).reshape(-1), rcond=None)[0]


def k_step_prediction(model: InnovationsModel, Y, U, k: int, x0=None) -> np.ndarray:
    """ŷ(t | t − k): the predictor's state at t − k + 1, then k − 1 steps of the model.

    Parameters
    ----------
    model : InnovationsModel
    Y : ndarray, shape (N, ny)
    U : ndarray, shape (N, nu)
    k : int
        Horizon ≥ 1 (1 is the one-step predictor).
    x0 : ndarray, shape (n,), optional

    Returns
    -------
    ndarray, shape (N, ny)
        The first k − 1 samples are the predictions from x0 (no older data).
    """
    k = _checks.integer(k, "horizon", minimum=1)
    A, B = model.A, model.B
    xs = predictor_states(model, Y, U, x0)[0].copy()                           # x̂(t | t−1)
    for _ in range(k - 1):      # x̂(t | t−j−1) from x̂(t−1 | t−j−1)
        nxt = np.empty_like(xs)
        nxt[1:] = xs[:-1] @ A.T + U[:-1] @ B.T
        nxt[0] = xs[0]
        xs = nxt
    return xs @ model.C.T + U @ model.D.T


@dataclass(frozen=True, eq=False)
class MIMOValidation:
    """Per-output validation of a multivariable model on a record.

    Attributes
    ----------
    output_names, input_names : tuple of str
    simulation_fit : ndarray, shape (ny,)
        NRMSE fit [%] of the simulation, per output.
    prediction_fit : ndarray, shape (ny,)
        NRMSE fit [%] of ŷ(t | t − horizon), per output.
    horizon : int
    whiteness_p : ndarray, shape (ny,)
        p-values of the residual whiteness tests.
    independence_p : ndarray, shape (ny, nu)
        p-values of the input → residual tests.
    lags : int
    level : float
    y, y_sim, y_pred : ndarray, shape (N, ny)
        Measured, simulated and predicted outputs (for figures).
    time : ndarray, shape (N,)
    """

    output_names: tuple
    input_names: tuple
    simulation_fit: np.ndarray
    prediction_fit: np.ndarray
    horizon: int
    whiteness_p: np.ndarray
    independence_p: np.ndarray
    lags: int
    level: float
    y: np.ndarray
    y_sim: np.ndarray
    y_pred: np.ndarray
    time: np.ndarray

    @property
    def passed(self) -> bool:
        """Every whiteness and independence test accepts at ``level``."""
        return bool(np.all(self.whiteness_p >= 1 - self.level)
                    and np.all(self.independence_p >= 1 - self.level))

    def to_dict(self) -> dict:
        """Per-output results as JSON-ready data.

        Returns
        -------
        dict
            Fit, RMS and residual tests per output.
        """
        alarm = 1 - self.level
        n_tests = self.whiteness_p.size + self.independence_p.size
        outputs = {}
        for i, name in enumerate(self.output_names):
            outputs[name] = {
                "simulation_fit_percent": float(self.simulation_fit[i]),
                "prediction_fit_percent": float(self.prediction_fit[i]),
                "whiteness": {"p_value": float(self.whiteness_p[i]),
                              "passed": bool(self.whiteness_p[i] >= alarm)},
                "independence": {u: {"p_value": float(self.independence_p[i, j]),
                                     "passed": bool(self.independence_p[i, j] >= alarm)}
                                 for j, u in enumerate(self.input_names)}}
        return {"horizon": self.horizon, "lags": self.lags, "level": self.level, "outputs": outputs,
                "tests": n_tests, "expected_false_alarms": n_tests * alarm, "passed": self.passed}


def validate_mimo(model, data: IOData, *, horizon: int = 1, lags: int = 25,
                  level: float = 0.99) -> MIMOValidation:
    """Fits and residual tests of a multivariable model on a record, per output.

    Parameters
    ----------
    model : InnovationsModel, SSEstimate, ARXEstimate or SubspaceResult
        At its estimate.
    data : IOData
        nu inputs and ny outputs matching the model (the first experiment is used).
    horizon : int
        k of the prediction fit ŷ(t | t − k).
    lags : int
        M, the largest lag of the tests.
    level : float
        Confidence of each test.

    Returns
    -------
    MIMOValidation
    """
    m = _model(model)
    if not isinstance(data, IOData):
        raise InputError(f"validate_mimo takes an IOData record, got {type(data).__name__}", field="data")
    if (data.nu, data.ny) != (m.nu, m.ny):
        raise DimensionError(f"the model has {m.nu} inputs and {m.ny} outputs, the data {data.nu} and "
                             f"{data.ny}; the channel counts must match", field="data")
    level = _checks.probability(level, "level")
    lags = _checks.integer(lags, "lags", minimum=1)
    rec = data.experiments()[0]
    Y, U = rec.Y, rec.U
    N = Y.shape[0]
    if lags >= N // 2:
        raise InputError(f"lags = {lags} needs more than {2 * lags} samples, the data have {N}", field="lags")
    x_sim = fit_initial_state(m, Y, U, predictor=False)
    y_sim = m.simulate(U, x0=x_sim)
    x_pred = fit_initial_state(m, Y, U)
    y_pred = k_step_prediction(m, Y, U, horizon, x_pred)
    eps = Y - m.predict(Y, U, x_pred)
    white, indep = np.ones(m.ny), np.ones((m.ny, m.nu))
    taus = np.arange(1, lags + 1)
    for i in range(m.ny):
        e = eps[:, i]
        lam = float(e @ e / N)
        if not lam > 0:
            raise InputError(f"the residuals of output {m.output_names[i]!r} are all zero: noise-free data "
                             "cannot be tested", field="data")
        s, dof = portmanteau(e, lagged(e, taus), None, lam, weights=(N + 2) / (N - taus))
        white[i] = chi2.sf(s, dof) if dof else 1.0
        for j in range(m.nu):
            s, dof = portmanteau(e, lagged(U[:, j], range(lags + 1)), None, lam)
            indep[i, j] = chi2.sf(s, dof) if dof else 1.0
    fits_sim = np.array([nrmse_fit(Y[:, i], y_sim[:, i]) for i in range(m.ny)])
    fits_pred = np.array([nrmse_fit(Y[:, i], y_pred[:, i]) for i in range(m.ny)])
    return MIMOValidation(m.output_names, m.input_names, fits_sim, fits_pred, horizon, white, indep,
                          lags, level, Y, y_sim, y_pred, rec.time)
