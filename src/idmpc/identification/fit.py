"""Identification: least squares for FIR/ARX, prediction-error minimization otherwise.

Both minimize V_N(θ) = (1/N) Σ ε(t, θ)² with the model's own predictor, from
zero initial conditions (the data are assumed to start at rest; use ``skip`` to
leave the first samples out of the criterion otherwise). Both return an
:class:`~idmpc.identification.estimate.Estimate` with
cov(θ̂) = λ̂ (N Î)⁻¹, Î = (1/N) Σ ψψᵀ at θ̂ and λ̂ = N V_N / (N − d) (theory §2).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares as _scipy_least_squares

from idmpc import _checks
from idmpc.errors import (
    DimensionError,
    IdentifiabilityError,
    InputError,
    InputTypeError,
    SolverError,
    StabilityError,
)
from idmpc.identification.data import IOData
from idmpc.identification.estimate import Estimate
from idmpc.models.interop import as_model
from idmpc.models.structures import arx

__all__ = ["check_miso_data", "identify", "initial_guess", "least_squares", "pem"]

_RCOND = 1e-10


def _data(model, y, u, skip: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], int]:
    """The experiments (y, u) to sum the criterion over, and the checked ``skip``.

    ``y`` is an :class:`~idmpc.identification.data.IOData` (``u`` None) or an output
    vector with its input ``u``. Each experiment starts the predictor from rest and
    drops its own first ``skip`` samples.
    """
    skip = _checks.integer(skip, "skip", minimum=0)
    n_in = getattr(model, "n_inputs", None)      # a multi-input model of one output
    if isinstance(y, IOData):
        if u is not None:
            raise InputTypeError("pass either an IOData record or y and u, not both")
        if n_in is None:
            y.siso("this model structure (single input, single output)")
        else:
            check_miso_data(n_in, y)
        _check_sampling(model, y)
        segments = y.segments()
    else:
        if u is None:
            raise InputTypeError("identification needs data: an IOData record (load_data(...)) or "
                                 "the output y and the input u")
        y = _checks.vector(y, "y")
        u = (_checks.vector(u, "u", length=y.shape[0]) if n_in is None
             else _checks.matrix(np.atleast_2d(np.asarray(u, float).T).T, "u", shape=(y.shape[0], n_in)))
        segments = [(y, u)]
    d = model.n_params
    n = sum(max(seg[0].shape[0] - skip, 0) for seg in segments)
    if n <= d:
        raise DimensionError(
            f"N = {sum(seg[0].shape[0] for seg in segments)} samples (skip = {skip} per experiment) "
            f"cannot determine d = {d} parameters: need more than {d} samples in the criterion"
        )
    return segments, skip


def check_miso_data(n_inputs: int, data: IOData) -> None:
    """A record for a multi-input model of one output: ``n_inputs`` inputs, one output."""
    if data.ny != 1 or data.nu != n_inputs:
        raise DimensionError(f"this model takes {n_inputs} inputs and one output; the data have {data.nu} "
                             f"inputs and {data.ny} outputs", field="data")


def _check_sampling(model, data) -> None:
    Ts = getattr(model, "Ts", None)
    if Ts is not None and abs(Ts - data.Ts) > 1e-9 * Ts:
        src = f" ({data.source})" if data.source else ""
        raise InputError(f"the model is sampled at Ts = {Ts:g} s but the data{src} at Ts = {data.Ts:g} s; "
                         f"build the model with Ts = {data.Ts:g} or resample the data", field="Ts")


def _stack(model, segments, skip: int, *, jacobian: bool):
    """ε (and ∂ε/∂θ) of every experiment after its first ``skip`` samples, stacked."""
    if not jacobian:
        return np.concatenate([model.residuals(y, u)[skip:] for y, u in segments])
    parts = [model.residual_jacobian(y, u) for y, u in segments]
    return (np.concatenate([e[skip:] for e, _ in parts]), np.vstack([J[skip:] for _, J in parts]))


def _outputs(segments, skip: int) -> np.ndarray:
    return np.concatenate([y[skip:] for y, _ in segments])


def _sampled(model, data):
    """A polynomial model without a sampling period takes the data's."""
    if isinstance(data, IOData) and hasattr(model, "integrators") and getattr(model, "Ts", 0) is None:
        import dataclasses

        return dataclasses.replace(model, Ts=data.Ts)
    return model


def _finish(model, theta, eps, J, *, method, allow_singular, converged=True, iterations=0,
            y=None) -> Estimate:
    N, d = J.shape
    info = J.T @ J / N
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > _RCOND * s[0])) if s[0] > 0 else 0
    if rank < d and not allow_singular:
        raise IdentifiabilityError(
            f"the information matrix is singular (rank {rank} < d = {d}): the input is not "
            f"persistently exciting of order {d} for {getattr(model, 'names', d)}. Use an input "
            "with more frequencies (white noise, PRBS, a multisine with ≥ d/2 lines), or pass "
            "allow_singular=True for a minimum-norm estimate"
        )
    loss = float(eps @ eps / N)
    lambda_hat = loss * N / (N - d)
    cov = lambda_hat * (np.linalg.inv(J.T @ J) if rank == d else np.linalg.pinv(J.T @ J, rcond=_RCOND))
    return Estimate(
        model=model.with_theta(theta), theta=np.asarray(theta, dtype=float), lambda_hat=lambda_hat,
        information=info, covariance=cov, n_samples=N, loss=loss, method=method, rank=rank,
        converged=converged, iterations=iterations, residuals=eps,
        y_variance=None if y is None else float(np.var(y)),
    )


def least_squares(model, y, u=None, *, skip: int = 0, allow_singular: bool = False,
                  theta_ref=None) -> Estimate:
    """Linear least squares for FIR and ARX structures.

    ε(θ) = y − φᵀθ with φ = −∂ε/∂θ from the model's own predictor, so the
    regression and the covariance use the same, exact sensitivities.

    Parameters
    ----------
    model : PolynomialModel
        FIR or ARX structure (its θ is ignored unless ``allow_singular``).
    y : IOData or array_like, shape (N,)
        The data (an :class:`~idmpc.identification.data.IOData`, experiments summed), or
        the output with ``u`` the input.
    u : array_like, shape (N,), optional
    skip : int
        Leading samples (of each experiment) left out of the criterion.
    allow_singular : bool
        If the regressors are rank deficient, return the estimate closest to
        ``theta_ref`` (minimum-norm deviation) instead of raising.
    theta_ref : array_like, optional
        Reference for the minimum-norm estimate (default: zero).

    Returns
    -------
    Estimate
        θ̂, λ̂, the covariance and the residuals.
    """
    if not getattr(model, "is_linear_regression", False):
        raise InputTypeError(
            f"least_squares needs a FIR or ARX structure, got {getattr(model, 'structure', model)}; "
            "use pem()"
        )
    segments, skip = _data(model, y, u, skip)
    model = _sampled(model, y)
    zero = model.with_theta(np.zeros(model.n_params))
    eps0, J = _stack(zero, segments, skip, jacobian=True)  # ε(θ) = ε(0) + J θ, exactly
    ref = np.zeros(model.n_params) if theta_ref is None else _checks.vector(
        theta_ref, "theta_ref", length=model.n_params)
    sol, *_ = np.linalg.lstsq(-J, eps0 + J @ ref, rcond=_RCOND)
    theta = ref + sol
    return _finish(model, theta, eps0 + J @ theta, J, method="least-squares",
                   allow_singular=allow_singular, y=_outputs(segments, skip))


def _reflect(poly: np.ndarray) -> np.ndarray:
    """Mirror roots outside the unit circle inside (same |·| on the circle up to a gain)."""
    if poly.size <= 1:
        return poly
    r = np.roots(poly)
    out = np.abs(r) >= 1.0
    r[out] = 0.99 / np.conj(r[out])
    return np.real(np.poly(r))


def initial_guess(model, y, u=None) -> np.ndarray:
    """A starting θ for PEM on polynomial structures from an ARX least-squares fit.

    ARX(na + nf, nb) gives B and a denominator, used as F (OE, BJ) or A
    (ARMAX); C and D start at 1 (white noise); unstable roots are reflected.

    Parameters
    ----------
    model : PolynomialModel
        The structure (its orders).
    y, u : array_like, shape (N,)
        Output and input records (u None for a time series).

    Returns
    -------
    ndarray
        θ in the order of ``model.names``.
    """
    orders = model.orders
    n_den = orders["a"] + orders["f"]
    fit = least_squares(arx(np.zeros(n_den), np.zeros(orders["b"]), nk=model.nk), y, u,
                        allow_singular=True)
    a_hat, b_hat = fit.theta[:n_den], fit.theta[n_den:]
    den = _reflect(np.concatenate(([1.0], a_hat)))[1:]
    theta = np.concatenate((
        den[: orders["a"]] if orders["a"] else np.zeros(0),
        b_hat,
        np.zeros(orders["c"] + orders["d"]),
        den[: orders["f"]] if orders["f"] and not orders["a"] else np.zeros(orders["f"]),
    ))
    return theta


def pem(model, y, u=None, *, theta_init=None, skip: int = 0, allow_singular: bool = False,
        max_iterations: int = 200, tol: float = 1e-10) -> Estimate:
    """Prediction-error minimization (Levenberg–Marquardt with exact Jacobians).

    Parameters
    ----------
    model : any idmpc model
        Structure; ``model.theta`` is the default starting point.
    y : IOData or array_like, shape (N,)
        The data (experiments summed in the criterion), or the output with ``u``.
    u : array_like, shape (N,), optional
    theta_init : array_like or "arx", optional
        Starting θ; "arx" uses :func:`initial_guess` (polynomial models).
    skip : int
        Leading samples left out of the criterion.
    allow_singular : bool
        Accept a rank-deficient information matrix (pseudo-inverse covariance).
    max_iterations : int
        Cap on Jacobian evaluations.
    tol : float
        Relative tolerance on the cost and on θ.

    Returns
    -------
    Estimate
        θ̂ at the optimum, λ̂, the covariance, the residuals and the optimizer's status.
    """
    data, data_u = y, u
    segments, skip = _data(model, y, u, skip)
    model = _sampled(model, y)
    if theta_init is None:
        theta0 = np.array(model.theta, dtype=float)
    elif isinstance(theta_init, str) and theta_init == "arx":
        theta0 = initial_guess(model, data, data_u)
    else:
        theta0 = _checks.vector(theta_init, "theta_init", length=model.n_params)
    try:
        model.with_theta(theta0).check_predictor()
    except StabilityError as exc:
        raise StabilityError(f"theta_init gives an unstable predictor: {exc}") from exc
    y_all = _outputs(segments, 0)
    big = 1e6 * (np.linalg.norm(y_all) + 1.0)
    n_crit = _outputs(segments, skip).shape[0]

    def fun(theta):
        try:
            # a trial step can land next to the stability boundary, where the simulation
            # overflows without the predictor check failing: treated as outside it
            with np.errstate(over="ignore", invalid="ignore"):
                e = _stack(model.with_theta(theta), segments, skip, jacobian=False)
            if np.all(np.isfinite(e)):
                return e
        except StabilityError:
            pass
        # Outside the stability region: a huge residual makes LM reject the step.
        return np.full(n_crit, big / np.sqrt(y_all.shape[0]))

    def jac(theta):
        try:
            return _stack(model.with_theta(theta), segments, skip, jacobian=True)[1]
        except StabilityError as exc:
            raise SolverError(f"PEM: Jacobian requested at an unstable point: {exc}") from exc

    res = _scipy_least_squares(fun, theta0, jac=jac, method="lm", x_scale="jac",
                               xtol=tol, ftol=tol, gtol=tol,
                               max_nfev=_checks.integer(max_iterations, "max_iterations", minimum=1))
    if not np.all(np.isfinite(res.x)):
        raise SolverError(f"PEM diverged (status {res.status}: {res.message})")
    try:
        eps, J = _stack(model.with_theta(res.x), segments, skip, jacobian=True)
    except StabilityError as exc:
        raise SolverError(f"PEM ended at an unstable predictor; try another theta_init: {exc}") from exc
    return _finish(model, res.x, eps, J, method="pem", allow_singular=allow_singular,
                   converged=bool(res.status > 0), iterations=int(res.njev or res.nfev),
                   y=_outputs(segments, skip))


def identify(model, y, u=None, **options) -> Estimate:
    """Least squares for FIR/ARX structures, prediction-error minimization otherwise.

    Parameters
    ----------
    model : model structure
        An idmpc model (polynomial, state-space, grey box) or a python-control /
        scipy.signal system (an output-error structure with its coefficients as θ).
    y : IOData or array_like, shape (N,)
        The data (``load_data(...)``; merged experiments are summed in the criterion),
        or the output with ``u`` the input.
    u : array_like, shape (N,), optional
    **options
        ``skip``, ``allow_singular`` and, for PEM, ``theta_init``, ``max_iterations``,
        ``tol`` (see :func:`least_squares` and :func:`pem`).

    Returns
    -------
    Estimate
        θ̂, λ̂, cov(θ̂), the residuals, fit and criteria; a polynomial model takes the
        data's sampling period.

    Examples
    --------
    >>> m = idmpc.fir([0.5, 0.3])
    >>> u = idmpc.white_noise(200, 1.0, seed=1).values
    >>> est = idmpc.identify(m, m.simulate(u), u)   # noise-free data: the true θ
    >>> np.round(est.theta, 6)
    array([0.5, 0.3])
    """
    model = as_model(model)
    if getattr(model, "is_linear_regression", False):
        options.pop("theta_init", None)
        options.pop("max_iterations", None)
        options.pop("tol", None)
        return least_squares(model, y, u, **options)
    return pem(model, y, u, **options)
