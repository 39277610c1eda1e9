"""Is the model any good? Fit on validation data, residual tests, order selection.

* :func:`predict` / :func:`compare`: the k-step-ahead prediction
  ŷ(t|t−k) = W_k G u + (1 − W_k) y with W_k = H̄_k H⁻¹ (H̄_k the first k impulse-response
  terms of H; k = 1 is the one-step predictor, k = ∞ the simulation ŷ = G u) and its
  fit, 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) % (NRMSE, as MATLAB's ``compare``).
* :func:`residual_analysis`: the residuals' autocorrelation and their cross-correlation
  with the input, each with its per-lag band, and two portmanteau tests. Both use
  S = N rᵀ Σ⁺ r / λ̂ on r = (1/N) Σ ε(t) z(t) — z the lagged residuals (whiteness) or the
  lagged inputs (independence) — with Σ = R_z − R_zψ R_ψ⁻¹ R_ψz: the correlation the
  estimated parameters themselves remove (ψ = ∂ŷ/∂θ) is taken out, so S is χ² with
  rank(Σ) degrees of freedom for the true structure (for ARMA noise models this is the
  Box–Pierce/Ljung–Box count M − p − q; without the correction a fitted model passes
  too often). The Ljung–Box small-sample factor (N + 2)/(N − τ) weighs the whiteness
  test's lags.
* :func:`order_selection`: every structure of a grid identified on estimation data,
  with AIC, BIC, FPE and the fit on validation data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter
from scipy.stats import chi2, norm

from idmpc import _checks
from idmpc.errors import IdmpcError, InputError, InputTypeError
from idmpc.identification.data import IOData
from idmpc.identification.fit import identify
from idmpc.models.interop import as_model

__all__ = ["Comparison", "ResidualAnalysis", "compare", "order_selection", "predict",
           "residual_analysis"]


def _as_data(data, u=None):
    if isinstance(data, IOData):
        return data.siso("this validation of a SISO model")
    if u is None:
        raise InputTypeError("pass an IOData record (load_data(...)) or y and u")
    return IOData(u, data)


def _model_of(model):
    return as_model(getattr(model, "model", model))  # an Estimate stands for its model


def _impulse(num, den, k: int) -> np.ndarray:
    x = np.zeros(k)
    x[0] = 1.0
    return lfilter(num, den, x)


def predict(model, data, horizon: int | None = None) -> np.ndarray:
    """The k-step-ahead prediction ŷ(t|t−k) of every sample, experiments restarted from rest.

    Parameters
    ----------
    model : idmpc model or Estimate
    data : IOData
    horizon : int or None
        k ≥ 1; None (default) for the simulation ŷ = G u (k = ∞).

    Returns
    -------
    ndarray, shape (N,)
    """
    model, data = _model_of(model), _as_data(data)
    (bg, ag), (bh, ah) = model.transfer_functions()
    if horizon is not None:
        horizon = _checks.integer(horizon, "horizon", minimum=1)
        if abs(bh[0]) == 0:
            raise InputError("the noise model H is not monic (h₀ = 0): no k-step predictor")
    out = np.empty(len(data))
    for (a, b), (y, u) in zip(data._bounds(), data.segments(), strict=True):
        gu = lfilter(bg, ag, u)
        if horizon is None:
            out[a:b] = gu
            continue
        hk = _impulse(bh, ah, horizon)                      # H̄_k
        w_num = np.convolve(hk, ah)                         # W_k = H̄_k A_H / B_H
        out[a:b] = y + lfilter(w_num, bh, gu - y)
    return out


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """The fit 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) [%] (MATLAB's ``compare``).

    Parameters
    ----------
    y, yhat : ndarray, shape (N,)
        Measured and predicted output.

    Returns
    -------
    float
        100 for a perfect fit, ≤ 0 for no better than the mean; NaN for a constant y.
    """
    den = np.linalg.norm(y - np.mean(y))
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


@dataclass(frozen=True, eq=False)
class Comparison:
    """A model's prediction on data: :func:`compare`'s result.

    Attributes
    ----------
    y, y_hat : ndarray, shape (N,)
        Measured and predicted output.
    fit_percent : float
        100 (1 − ‖y − ŷ‖/‖y − ȳ‖); 100 is a perfect fit, ≤ 0 no better than the mean.
    horizon : int or None
        k of ŷ(t|t−k); None for simulation.
    """

    y: np.ndarray
    y_hat: np.ndarray
    fit_percent: float
    horizon: int | None
    time: np.ndarray = field(repr=False, default=None)

    def summary(self) -> dict:
        return {"horizon": "simulation" if self.horizon is None else self.horizon,
                "fit_percent": self.fit_percent}


def compare(model, data, horizon: int | None = None) -> Comparison:
    """The fit of a model's k-step prediction (default: simulation) to measured data.

    Parameters
    ----------
    model : idmpc model or Estimate
        At its θ (an Estimate's θ̂).
    data : IOData
        Measured data (ideally fresh validation data).
    horizon : int, optional
        k of ŷ(t|t−k); None for the simulation ŷ = G u.

    Returns
    -------
    Comparison
        Fit (NRMSE, %), the predicted output and the horizon used.
    """
    data = _as_data(data)
    yhat = predict(model, data, horizon)
    return Comparison(data.y, yhat, nrmse_fit(data.y, yhat), horizon, data.time)


def lagged(x: np.ndarray, lags) -> np.ndarray:
    """Columns x(t − τ) for τ in ``lags`` (zero before the start).

    Parameters
    ----------
    x : ndarray, shape (N,)
    lags : sequence of int
        τ values (negative: leads).

    Returns
    -------
    ndarray, shape (N, len(lags))
    """
    n = x.size
    out = np.zeros((n, len(lags)))
    for j, tau in enumerate(lags):
        if tau >= 0:
            out[tau:, j] = x[: n - tau]
        else:
            out[: n + tau, j] = x[-tau:]
    return out


def portmanteau(eps, Z, psi, lam, weights=None):
    """The χ² statistic S = N rᵀ Σ⁺ r / λ of the correlations r = Zᵀε / N.

    Parameters
    ----------
    eps : ndarray, shape (N,)
        Residuals.
    Z : ndarray, shape (N, M)
        Lagged signals whose correlation with ε is tested.
    psi : ndarray, shape (N, d) or None
        ∂ŷ/∂θ of the estimated parameters: their share of Σ is taken out (the fitted
        parameters make the residuals less correlated than white noise would be).
    lam : float
        Residual variance.
    weights : ndarray, shape (M,), optional
        Per-lag weights (Ljung–Box).

    Returns
    -------
    S : float
    dof : int
        Degrees of freedom of the χ² reference (the rank of Σ).
    """
    n = eps.size
    if weights is not None:  # Ljung–Box: lag τ's correlation counts (N + 2)/(N − τ) times
        Z = Z * np.sqrt(weights)[None, :]
    r = Z.T @ eps / n
    Rz = Z.T @ Z / n
    if psi is not None and psi.size:
        Rzp = Z.T @ psi / n
        Rp = psi.T @ psi / n
        Rz = Rz - Rzp @ np.linalg.pinv(Rp) @ Rzp.T
    vals, vecs = np.linalg.eigh(0.5 * (Rz + Rz.T))
    keep = vals > 1e-9 * max(vals.max(), 1e-300)
    proj = vecs[:, keep].T @ r
    return float(n * np.sum(proj**2 / vals[keep]) / lam), int(np.sum(keep))


@dataclass(frozen=True, eq=False)
class ResidualAnalysis:
    """Residual tests of a model on data (:func:`residual_analysis`).

    Attributes
    ----------
    residuals : ndarray, shape (N,)
        ε(t) = H⁻¹ (y − G u).
    lags : ndarray, shape (M + 1,)
        0 … M for the autocorrelation.
    autocorrelation : ndarray, shape (M + 1,)
        r_ε(τ)/r_ε(0).
    cross_lags : ndarray, shape (2M + 1,)
        −M … M; lag τ pairs ε(t) with u(t − τ).
    cross_correlation : ndarray, shape (2M + 1,)
        r_εu(τ)/√(r_ε(0) r_u(0)).
    band : float
        The per-lag band ±z_{(1+level)/2}/√N of both correlations.
    whiteness_statistic, whiteness_dof, whiteness_p
        The whiteness portmanteau test (χ², lags 1…M).
    independence_statistic, independence_dof, independence_p
        The input–residual test (χ², lags 0…M: ε(t) against u(t), …, u(t − M)).
    level : float
        Confidence of the bands and tests (0.99 by default).
    """

    residuals: np.ndarray
    lags: np.ndarray
    autocorrelation: np.ndarray
    cross_lags: np.ndarray
    cross_correlation: np.ndarray
    band: float
    whiteness_statistic: float
    whiteness_dof: int
    whiteness_p: float
    independence_statistic: float
    independence_dof: int
    independence_p: float
    level: float

    @property
    def white(self) -> bool:
        """The whiteness test accepts at ``level`` (p ≥ 1 − level)."""
        return bool(self.whiteness_p >= 1 - self.level)

    @property
    def independent(self) -> bool:
        """The input–residual test accepts at ``level``."""
        return bool(self.independence_p >= 1 - self.level)

    @property
    def passed(self) -> bool:
        return self.white and self.independent

    def summary(self) -> dict:
        return {
            "level": self.level, "lags": int(self.lags[-1]), "band": self.band,
            "whiteness": {"statistic": self.whiteness_statistic, "dof": self.whiteness_dof,
                          "p_value": self.whiteness_p, "passed": self.white,
                          "lags_outside_band": int(np.sum(np.abs(self.autocorrelation[1:]) > self.band))},
            "independence": {"statistic": self.independence_statistic, "dof": self.independence_dof,
                             "p_value": self.independence_p, "passed": self.independent,
                             "lags_outside_band": int(np.sum(np.abs(self.cross_correlation) > self.band))},
            "passed": self.passed,
        }


def residual_analysis(model, data, *, lags: int = 25, level: float = 0.99) -> ResidualAnalysis:
    """Whiteness and input-independence of a model's residuals on ``data``.

    Parameters
    ----------
    model : idmpc model or Estimate
        At its θ (an Estimate's θ̂). On the estimation data the tests allow for the fitted
        parameters; on fresh validation data the same formulas hold (then ψ only removes
        what the structure could explain, which is conservative).
    data : IOData
    lags : int
        M, the largest lag (25 by default, as MATLAB's ``resid``).
    level : float
        Confidence of the per-lag band and of the tests (0.99).

    Returns
    -------
    ResidualAnalysis
    """
    model, data = _model_of(model), _as_data(data)
    lags = _checks.integer(lags, "lags", minimum=1)
    level = _checks.probability(level, "level")
    eps_parts, psi_parts, u_parts = [], [], []
    for y, u in data.segments():
        e, J = model.residual_jacobian(y, u)
        eps_parts.append(e)
        psi_parts.append(-J)
        u_parts.append(u)
    eps = np.concatenate(eps_parts)
    psi = np.vstack(psi_parts)
    n = eps.size
    if lags >= n // 2:
        raise InputError(f"lags = {lags} needs more than {2 * lags} samples, the data have {n}",
                         field="lags")
    lam = float(eps @ eps / n)
    if not lam > 0:
        raise InputError("the residuals are all zero: noise-free data cannot be tested")
    # lagged matrices per experiment (no lag reaches into the previous experiment)
    Ze = np.vstack([lagged(e, range(1, lags + 1)) for e in eps_parts])
    Zu = np.vstack([lagged(u, range(0, lags + 1)) for u in u_parts])
    Zc = np.vstack([lagged(u, range(-lags, lags + 1)) for u in u_parts])
    u_all = np.concatenate(u_parts)
    ru0 = float(u_all @ u_all / n)
    auto = np.concatenate(([1.0], (Ze.T @ eps / n) / lam))
    cross = (Zc.T @ eps / n) / np.sqrt(lam * ru0) if ru0 > 0 else np.zeros(2 * lags + 1)
    band = float(norm.ppf(0.5 + level / 2) / np.sqrt(n))
    taus = np.arange(1, lags + 1)
    sw, dw = portmanteau(eps, Ze, psi, lam, weights=(n + 2) / (n - taus))
    if ru0 > 0:
        si, di = portmanteau(eps, Zu, psi, lam)
    else:
        si, di = 0.0, 0
    return ResidualAnalysis(
        residuals=eps, lags=np.arange(lags + 1), autocorrelation=auto,
        cross_lags=np.arange(-lags, lags + 1), cross_correlation=cross, band=band,
        whiteness_statistic=sw, whiteness_dof=dw, whiteness_p=float(chi2.sf(sw, dw)) if dw else 1.0,
        independence_statistic=si, independence_dof=di,
        independence_p=float(chi2.sf(si, di)) if di else 1.0, level=level)


def order_selection(structures, data, validation=None, *, criterion: str | None = None, **options):
    """Identify each structure on ``data`` and rank them.

    Parameters
    ----------
    structures : list of models
        Candidates (e.g. ``parse_structures("arx(na=1:4, nb=1:4)")``).
    data : IOData
        Estimation data.
    validation : IOData, optional
        Fresh data for the simulation fit (the honest criterion; AIC/BIC/FPE otherwise).
    criterion : {"fit", "aic", "bic", "fpe"}, optional
        What picks the best; default "fit" with validation data, else "bic".
    **options
        Passed to :func:`idmpc.identify` (e.g. ``theta_init="arx"``).

    Returns
    -------
    rows : list of dict
        One per structure that could be identified: structure, orders, d, loss, aic,
        bic, fpe, fit on the estimation data (simulation) and on validation data, the
        estimate itself under "estimate" (dropped from JSON); failures carry "error".
    best : int
        Index in ``rows`` of the selected structure.
    """
    data = _as_data(data)
    criterion = criterion or ("fit" if validation is not None else "bic")
    if criterion not in ("fit", "aic", "bic", "fpe"):
        raise InputError(f"criterion must be 'fit', 'aic', 'bic' or 'fpe', got {criterion!r}",
                         field="criterion")
    if criterion == "fit" and validation is None:
        raise InputError("criterion 'fit' needs validation data", field="criterion")
    rows = []
    for model in structures:
        label = channel_label(model)
        try:
            est = identify(model, data, **options)
        except IdmpcError as exc:
            rows.append({"structure": label, "d": model.n_params, "error": str(exc).splitlines()[0]})
            continue
        row = {"structure": label, "d": est.n_params, "loss": est.loss, "aic": est.aic, "bic": est.bic,
               "fpe": est.fpe, "fit_estimation": compare(est, data).fit_percent, "estimate": est}
        if validation is not None:
            row["fit_validation"] = compare(est, _as_data(validation)).fit_percent
        rows.append(row)
    ok = [i for i, r in enumerate(rows) if "error" not in r]
    if not ok:
        raise InputError("no structure of the grid could be identified: " + "; ".join(
            f"{r['structure']}: {r['error']}" for r in rows))
    key = {"fit": lambda i: -rows[i]["fit_validation"], "aic": lambda i: rows[i]["aic"],
           "bic": lambda i: rows[i]["bic"], "fpe": lambda i: rows[i]["fpe"]}[criterion]
    return rows, min(ok, key=key)


def channel_label(model) -> str:
    """A model's short label for figures and tables, e.g. ``oe(nb=2, nf=2, nk=1)``.

    Parameters
    ----------
    model : model
        An idmpc model.

    Returns
    -------
    str
    """
    orders = getattr(model, "orders", None)
    if orders is None:
        return getattr(model, "structure", type(model).__name__)
    keys = {"fir": "b", "arx": "ab", "oe": "bf", "armax": "abc", "bj": "bcdf"}.get(model.structure, "abcdf")
    return f"{model.structure}(" + ", ".join(f"n{k}={orders[k]}" for k in keys) + f", nk={model.nk})"
