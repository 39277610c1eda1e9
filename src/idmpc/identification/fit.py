"""Identification: least squares for FIR/ARX, prediction-error minimization otherwise.

Both minimize V_N(θ) = (1/N) Σ ε(t, θ)² with the model's own predictor, from
zero initial conditions (the data are assumed to start at rest; use ``skip`` to
leave the first samples out of the criterion otherwise). Both return an
:class:`~idmpc.identification.estimate.Estimate` with
cov(θ̂) = λ̂ (N Î)⁻¹, Î = (1/N) Σ ψψᵀ at θ̂ and λ̂ = N V_N / (N − d) (THEORY §2).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares as _scipy_least_squares

from idmpc import _checks
from idmpc.errors import (
    DimensionError,
    IdentifiabilityError,
    InputTypeError,
    SolverError,
    StabilityError,
)
from idmpc.identification.estimate import Estimate

__all__ = ["identify", "initial_guess", "least_squares", "pem"]

_RCOND = 1e-10


def _data(model, y, u, skip: int) -> tuple[np.ndarray, np.ndarray, int]:
    y = _checks.vector(y, "y")
    u = _checks.vector(u, "u", length=y.shape[0])
    skip = _checks.integer(skip, "skip", minimum=0)
    d = model.n_params
    if y.shape[0] - skip <= d:
        raise DimensionError(
            f"N = {y.shape[0]} samples (skip = {skip}) cannot determine d = {d} parameters: "
            f"need more than {d + skip} samples"
        )
    return y, u, skip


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


def least_squares(model, y, u, *, skip: int = 0, allow_singular: bool = False,
                  theta_ref=None) -> Estimate:
    """Linear least squares for FIR and ARX structures.

    ε(θ) = y − φᵀθ with φ = −∂ε/∂θ from the model's own predictor, so the
    regression and the covariance use the same, exact sensitivities.

    Parameters
    ----------
    model : PolynomialModel
        FIR or ARX structure (its θ is ignored unless ``allow_singular``).
    y, u : array_like, shape (N,)
    skip : int
        Leading samples left out of the criterion.
    allow_singular : bool
        If the regressors are rank deficient, return the estimate closest to
        ``theta_ref`` (minimum-norm deviation) instead of raising.
    theta_ref : array_like, optional
        Reference for the minimum-norm estimate (default: zero).
    """
    if not getattr(model, "is_linear_regression", False):
        raise InputTypeError(
            f"least_squares needs a FIR or ARX structure, got {getattr(model, 'structure', model)}; "
            "use pem()"
        )
    y, u, skip = _data(model, y, u, skip)
    zero = model.with_theta(np.zeros(model.n_params))
    eps0, J = zero.residual_jacobian(y, u)  # ε(θ) = ε(0) + J θ, exactly
    eps0, J = eps0[skip:], J[skip:]
    ref = np.zeros(model.n_params) if theta_ref is None else _checks.vector(
        theta_ref, "theta_ref", length=model.n_params)
    sol, *_ = np.linalg.lstsq(-J, eps0 + J @ ref, rcond=_RCOND)
    theta = ref + sol
    return _finish(model, theta, eps0 + J @ theta, J, method="least-squares",
                   allow_singular=allow_singular, y=y[skip:])


def _reflect(poly: np.ndarray) -> np.ndarray:
    """Mirror roots outside the unit circle inside (same |·| on the circle up to a gain)."""
    if poly.size <= 1:
        return poly
    r = np.roots(poly)
    out = np.abs(r) >= 1.0
    r[out] = 0.99 / np.conj(r[out])
    return np.real(np.poly(r))


def initial_guess(model, y, u) -> np.ndarray:
    """A starting θ for PEM on polynomial structures from an ARX least-squares fit.

    ARX(na + nf, nb) gives B and a denominator, used as F (OE, BJ) or A
    (ARMAX); C and D start at 1 (white noise); unstable roots are reflected.
    """
    from idmpc.models.polynomial import arx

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


def pem(model, y, u, *, theta_init=None, skip: int = 0, allow_singular: bool = False,
        max_iterations: int = 200, tol: float = 1e-10) -> Estimate:
    """Prediction-error minimization (Levenberg–Marquardt with exact Jacobians).

    Parameters
    ----------
    model : any idmpc model
        Structure; ``model.theta`` is the default starting point.
    y, u : array_like, shape (N,)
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
    """
    y, u, skip = _data(model, y, u, skip)
    if theta_init is None:
        theta0 = np.array(model.theta, dtype=float)
    elif isinstance(theta_init, str) and theta_init == "arx":
        theta0 = initial_guess(model, y, u)
    else:
        theta0 = _checks.vector(theta_init, "theta_init", length=model.n_params)
    try:
        model.with_theta(theta0).check_predictor()
    except StabilityError as exc:
        raise StabilityError(f"theta_init gives an unstable predictor: {exc}") from exc
    big = 1e6 * (np.linalg.norm(y) + 1.0)
    n_crit = y.shape[0] - skip

    def fun(theta):
        try:
            # a trial step can land next to the stability boundary, where the simulation
            # overflows without the predictor check failing: treated as outside it
            with np.errstate(over="ignore", invalid="ignore"):
                e = model.with_theta(theta).residuals(y, u)[skip:]
            if np.all(np.isfinite(e)):
                return e
        except StabilityError:
            pass
        # Outside the stability region: a huge residual makes LM reject the step.
        return np.full(n_crit, big / np.sqrt(y.shape[0]))

    def jac(theta):
        try:
            return model.with_theta(theta).residual_jacobian(y, u)[1][skip:]
        except StabilityError as exc:
            raise SolverError(f"PEM: Jacobian requested at an unstable point: {exc}") from exc

    res = _scipy_least_squares(fun, theta0, jac=jac, method="lm", x_scale="jac",
                               xtol=tol, ftol=tol, gtol=tol,
                               max_nfev=_checks.integer(max_iterations, "max_iterations", minimum=1))
    if not np.all(np.isfinite(res.x)):
        raise SolverError(f"PEM diverged (status {res.status}: {res.message})")
    try:
        eps, J = model.with_theta(res.x).residual_jacobian(y, u)
    except StabilityError as exc:
        raise SolverError(f"PEM ended at an unstable predictor; try another theta_init: {exc}") from exc
    eps, J = eps[skip:], J[skip:]
    return _finish(model, res.x, eps, J, method="pem", allow_singular=allow_singular,
                   converged=bool(res.status > 0), iterations=int(res.njev or res.nfev),
                   y=y[skip:])


def identify(model, y, u, **options) -> Estimate:
    """Least squares for FIR/ARX structures, prediction-error minimization otherwise."""
    if getattr(model, "is_linear_regression", False):
        options.pop("theta_init", None)
        options.pop("max_iterations", None)
        options.pop("tol", None)
        return least_squares(model, y, u, **options)
    return pem(model, y, u, **options)
