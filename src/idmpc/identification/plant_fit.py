"""Physical parameters (and the initial state) of a nonlinear plant from its input/output
data: output-error least squares with exact Jacobians from CasADi's forward differentiation
through the rollout (:class:`~idmpc.identification.plant.PlantModel`), from several starts."""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, IdentifiabilityError, InputError, SolverError
from idmpc.identification.estimate import Estimate
from idmpc.identification.plant import PlantModel, check_identifiable
from idmpc.identification.plant_predict import plant_prediction
from idmpc.identification.plant_shooting import shooting_start
from idmpc.identification.validate import lagged, nrmse_fit, portmanteau

__all__ = ["PlantValidation", "identify_plant", "validate_plant"]


def identify_plant(model: PlantModel, u, y, *, starts=None, n_starts: int = 8, bounds=None, seed=0,
                   max_iterations: int = 200, tol: float = 1e-10, x0="given",
                   criterion: str = "multiple-shooting", segment_length: int | None = None):
    """Output-error least squares of θ (and the initial state), exact Jacobians, several starts.

    Parameters
    ----------
    model : PlantModel
        The structure; its θ is the first start, its x0 the initial state (or its start).
    u : array_like, shape (N, m), or a list of them
        The applied input (or, with ``feedback``, the excitation r); a list: several
        experiments, each with its own initial state.
    y : array_like, shape (N, ny), or a list of them
        The measured quantities (a list with u's).
    starts : array_like, shape (S, d), optional
        Further starting points.
    n_starts : int
        Random starts drawn log-uniformly within ×/÷ 2 of the model's θ (inside ``bounds``),
        besides θ and ``starts``: the criteria of nonlinear plants have local minima.
    bounds : (array_like, array_like), optional
        Lower and upper bounds of θ (default: positive parameters stay positive).
    seed : seed
        Of the random starts.
    max_iterations : int
        Cap on function evaluations per start.
    tol : float
        Relative tolerance on the cost, θ and the gradient.
    x0 : "given", "estimate" or sequence of str
        The initial state: the model's (data that start at a known state), estimated with θ
        (a record that starts wherever the rig was), or only the named states estimated (the
        others known, e.g. measured ones). Each start begins at the model's x0.
    criterion : "output-error" or "multiple-shooting"
        How each start reaches a minimum: the simulation over the whole record, or multiple
        shooting (:mod:`~idmpc.identification.plant_shooting`; on the pendulum from its
        encoders, 20 of 20 priors 50 % off reach the global minimum, output error 12 of 20),
        polished by output error. θ̂ and its covariance are the output-error fit's in both.
    segment_length : int, optional
        Samples per shooting segment (default: N/20 of each experiment, at least 10).

    Returns
    -------
    Estimate
        The best start's θ̂ with λ̂, cov θ̂ = λ̂ (Σ ψWψᵀ)⁻¹ (the initial state's uncertainty
        included when it is estimated), the residuals; ``model`` carries θ̂ and x̂(0) (of the
        first experiment).
    """
    segs = _experiments(model, u, y)
    Y = np.vstack([Yk for _, Yk in segs])
    N, ny = Y.shape
    free = _free_states(model, x0)
    d, p = model.n_params, len(free) * len(segs)       # each experiment has its own initial state
    if N * ny <= d + p:
        raise DimensionError(f"{N * ny} measurements cannot determine {d} parameters"
                             + (f" and {p} initial states" if p else ""))
    lo, hi = _theta_bounds(model, bounds)
    cands = _starts(model, starts, n_starts, seed, lo, hi)
    sw = np.sqrt(model.weights)
    _check_structure(model, segs, sw, seed)
    th0 = model.theta
    scale = np.concatenate([np.where(th0 != 0, np.abs(th0), 1.0),    # θ in units of θ₀, x(0) in
                            np.tile(np.asarray(model.plant.x_scale, float)[free], len(segs))])   # its scale
    fun, jac = _criterion(model, segs, sw, scale, free)
    z_starts = _shot(model, segs, free, cands, lo, hi, criterion, segment_length,
                     lambda z: float(np.sum(fun(z / scale) ** 2)))
    box = (np.concatenate([lo, np.full(p, -np.inf)]), np.concatenate([hi, np.full(p, np.inf)]))
    found = _search(fun, jac, z_starts, box, scale, tol, max_iterations)
    est = _estimate(model, found, fun, jac, scale, free, segs, float(np.var(Y * sw)))
    return dataclasses.replace(est, method="oe-nls" if criterion == "output-error" else "ms+oe-nls")


def _estimate(model: PlantModel, found, fun, jac, scale, free, segs, y_variance: float) -> Estimate:
    """The Estimate at the best of the searches ``found`` (its model carries θ̂ and the first
    experiment's x̂(0)), with the other starts' minima."""
    best, d = found[0], model.n_params
    N, ny = sum(Yk.shape[0] for _, Yk in segs), segs[0][1].shape[1]
    z = best.x * scale
    theta, x_hat = z[:d], np.array(model.x0, dtype=float)
    x_hat[free] = z[d:d + len(free)]
    fitted = dataclasses.replace(model.with_theta(theta), x0=tuple(float(v) for v in x_hat))
    eps = fun(best.x)
    loss, lam, cov, info = _covariance(model, eps, -jac(best.x) / scale[None, :], N, ny, free, len(segs),
                                       np.concatenate([theta, scale[d:]]))
    return Estimate(model=fitted, theta=theta, lambda_hat=lam, information=info, covariance=cov, n_samples=N,
                    loss=loss, method="oe-nls", rank=d, converged=bool(best.status > 0),
                    iterations=int(best.nfev), residuals=eps, y_variance=y_variance,
                    minima=tuple((2 * r.cost / (N * ny), r.x[:d] * scale[:d]) for r in found)
                    if len(found) > 1 else ())


def _check_structure(model: PlantModel, segs, sw, seed) -> None:
    """Refuse, before any search, parameters that no experiment of this kind can separate.

    A structural unidentifiability (only m·l enters) is singular at every θ; a start far off
    can also be singular by accident (a wheel drifting by hundreds of radians drowns the
    pendulum's information), so a singular start is judged again at a θ 20 % away, and only a
    direction singular at both is refused (the estimate's own information is checked after
    the search)."""
    def check(m):
        m0 = dataclasses.replace(m, delay=None)    # (the segments' inputs are delayed already)
        psi = np.vstack([m0.simulate(Uk, jacobian=True)[1] for Uk, _ in segs])
        Jw = (psi * sw[None, :, None]).reshape(-1, m.n_params)
        check_identifiable(m, Jw.T @ Jw / psi.shape[0])

    try:
        check(model)
    except IdentifiabilityError:
        rng = _checks.rng(seed)
        try:
            check(model.with_theta(model.theta * np.exp(rng.uniform(-0.2, 0.2, model.n_params))))
        except IdentifiabilityError:
            pass
        else:
            return
        raise


def _shot(model: PlantModel, segs, free, cands, lo, hi, criterion: str, length, cost) -> list:
    """The starts (θ, the experiments' free initial states) of the output-error search: as
    given, or each first moved to its multiple-shooting minimum — kept only when IPOPT
    converged there and the output-error ``cost`` is no worse than at the start (a shooting
    run through a region where the plant's simulation is unstable may end anywhere)."""
    x0 = np.asarray(model.x0, dtype=float)
    given = [np.concatenate([c, np.tile(x0[free], len(segs))]) for c in cands]
    if criterion == "output-error":
        return given
    if criterion != "multiple-shooting":
        raise InputError(f"criterion must be 'output-error' or 'multiple-shooting', got {criterion!r}",
                         field="criterion")
    N_min = min(Uk.shape[0] for Uk, _ in segs)
    length = max(10, N_min // 20) if length is None else _checks.integer(length, "segment_length", minimum=2)
    out = []
    for c, z0 in zip(cands, given, strict=True):
        theta, starts, ok = shooting_start(model, segs, free, c, [x0] * len(segs), lo, hi, length=length)
        z = np.concatenate([theta, *[s[free] for s in starts]])
        out.append(z if ok and cost(z) <= cost(z0) else z0)
    return out


def _data(model: PlantModel, u, y):
    """(U (N, m), Y (N, ny)) checked against the model."""
    U = model._inputs(u)
    Y = np.asarray(y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    N, ny = U.shape[0], model.n_outputs
    if Y.shape != (N, ny):
        raise DimensionError(f"y must have shape ({N}, {ny}) (samples × measured quantities), got "
                             f"{np.shape(y)}", field="y")
    if not np.all(np.isfinite(Y)):
        raise InputError("y has non-finite values", field="y")
    return U, Y


def _free_states(model: PlantModel, x0) -> np.ndarray:
    """Indices of the initial states to estimate."""
    states = model.plant.states
    if isinstance(x0, str) and x0 in ("given", "estimate"):
        return np.arange(len(states)) if x0 == "estimate" else np.zeros(0, dtype=int)
    names = [x0] if isinstance(x0, str) else list(x0)
    bad = [n for n in names if n not in states]
    if bad or len(set(names)) != len(names):
        raise InputError(f"x0 must be 'given', 'estimate' or distinct state names of {model.plant.name!r} "
                         f"({', '.join(states)}), got {x0!r}", field="x0")
    return np.array([states.index(n) for n in names], dtype=int)


def _theta_bounds(model: PlantModel, bounds):
    d, th0 = model.n_params, model.theta
    if bounds is None:
        return np.where(th0 > 0, 0.0, -np.inf), np.where(th0 < 0, 0.0, np.inf)
    return (_checks.vector(bounds[0], "bounds lower", length=d),
            _checks.vector(bounds[1], "bounds upper", length=d))


def _starts(model: PlantModel, starts, n_starts: int, seed, lo, hi) -> list:
    th0, d = model.theta, model.n_params
    rng = _checks.rng(seed)
    cands = [th0]
    if starts is not None:
        cands += list(np.atleast_2d(np.asarray(starts, dtype=float)))
    for _ in range(_checks.integer(n_starts, "n_starts", minimum=0)):
        cands.append(np.clip(th0 * np.exp(rng.uniform(-np.log(2), np.log(2), d)), lo, hi))
    return [np.clip(c, lo + 1e-12 * np.abs(lo), hi) for c in cands]


def _covariance(model: PlantModel, eps, J, N: int, ny: int, free, experiments: int, sizes):
    """(loss, λ̂, cov θ̂, Î of θ) from the weighted residuals and J = ∂(weighted prediction)/∂(θ, x0):
    the initial states' uncertainty included (the θ block of the joint inverse), after the
    joint information is checked nonsingular (``sizes``: the unknowns' typical values)."""
    d, p = model.n_params, len(free) * experiments
    which = [f" of experiment {k + 1}" if experiments > 1 else "" for k in range(experiments)]
    names = list(model.free) + [f"x0[{model.plant.states[i]}]{w}" for w in which for i in free]
    full = J.T @ J
    check_identifiable(model, full / N, names, sizes)
    loss = float(eps @ eps / (N * ny))
    lam = loss * N * ny / (N * ny - d - p)
    block = np.linalg.inv(full)[:d, :d]
    # θ's information with the initial states as nuisance (Schur complement); λ̂ may be 0
    return loss, lam, lam * block, np.linalg.inv(block) / N


def _experiments(model: PlantModel, u, y) -> list:
    """[(U, Y)] of one record, or of each experiment when u and y are lists of records."""
    if isinstance(u, list | tuple) and isinstance(y, list | tuple):
        if len(u) != len(y) or not u:
            raise DimensionError(f"several experiments need as many inputs as outputs, got {len(u)} and "
                                 f"{len(y)}", field="y")
        return [_data(model, uk, yk) for uk, yk in zip(u, y, strict=True)]
    return [_data(model, u, y)]


def _criterion(model: PlantModel, segs, sw, scale, free):
    """The weighted residuals of every experiment and their Jacobian in the scaled unknowns
    z = (θ, x0_free of experiment 1, x0_free of experiment 2, …) / scale."""
    d, p = model.n_params, free.size
    base = np.asarray(model.x0, dtype=float)
    ny = segs[0][1].shape[1]
    funcs = [(model._rollout(Uk.shape[0], jacobian=False), model._rollout(Uk.shape[0], jacobian="x0" if p
                                                                          else True)) for Uk, _ in segs]

    def split(z, k):
        v = z * scale
        x = base.copy()
        x[free] = v[d + k * p:d + (k + 1) * p]
        return v[:d], x

    def fun(z):
        parts = []
        for k, ((Uk, Yk), (Fsim, _)) in enumerate(zip(segs, funcs, strict=True)):
            th, x = split(z, k)
            parts.append(((Yk - np.asarray(Fsim(Uk.T, th, x)[0]).T) * sw).ravel())
        r = np.concatenate(parts)
        return r if np.all(np.isfinite(r)) else np.full(r.size, 1e6)

    def jac(z):
        rows = []
        for k, ((Uk, _), (_, F)) in enumerate(zip(segs, funcs, strict=True)):
            th, x = split(z, k)
            out = F(Uk.T, th, x)
            Nk = Uk.shape[0]
            J = np.zeros((Nk, ny, z.size))
            J[:, :, :d] = np.asarray(out[1]).reshape(Nk, ny, d)
            if p:
                J[:, :, d + k * p:d + (k + 1) * p] = np.asarray(out[2]).reshape(Nk, ny, -1)[:, :, free]
            rows.append((-J * sw[None, :, None] * scale[None, None, :]).reshape(Nk * ny, -1))
        return np.vstack(rows)

    return fun, jac


def _search(fun, jac, cands, bounds, scale, tol: float, max_iterations: int) -> list:
    """The least-squares solutions of the starts, best first (a start that fails is dropped)."""
    from scipy.optimize import least_squares

    lo, hi = bounds
    found, failures = [], []
    for c in cands:
        try:
            # a start far off may overflow inside the optimizer: it is then dropped, silently
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = least_squares(fun, c / scale, jac=jac, bounds=(lo / scale, hi / scale), method="trf",
                                    xtol=tol, ftol=tol, gtol=tol, max_nfev=max_iterations, x_scale="jac")
        except (ValueError, RuntimeError) as exc:
            # one start whose simulation blows up (a random start far from the truth) says
            # nothing about the others: the estimate is the best start that worked
            failures.append(f"start {np.array2string(c, precision=4)}: {exc}")
            continue
        if not np.isfinite(res.cost):
            failures.append(f"start {np.array2string(c, precision=4)}: non-finite cost")
            continue
        found.append(res)
    if not found:
        raise SolverError("identify_plant: the optimizer failed from every start ("
                          + "; ".join(failures) + ")")
    return sorted(found, key=lambda r: r.cost)


@dataclass(frozen=True, eq=False)
class PlantValidation:
    """A plant model simulated over a record it was not fitted on (:func:`validate_plant`).

    Attributes
    ----------
    x0 : ndarray, shape (n,)
        The initial state fitted to the first ``window`` samples (θ held).
    window : int
        Samples used for x̂(0); the errors below exclude them.
    rms : ndarray, shape (ny,)
        RMS simulation error per measured quantity [its unit].
    fit : ndarray, shape (ny,)
        NRMSE fit [%] per measured quantity.
    y_sim : ndarray, shape (N, ny)
        The simulation from x̂(0).
    independence_p : ndarray, shape (ny, m)
        p-values of the simulation error's independence of each input (χ² test of its
        correlations with u(t), …, u(t − lags), over the samples after the window): the test
        an output-error model must pass.
    whiteness_p : ndarray, shape (ny,)
        p-values of the simulation error's whiteness (Ljung–Box, lags 1 … ``lags``): passed
        when the noise is white measurement noise, as the output-error criterion assumes.
    lags : int
    level : float
        Confidence of the tests: each passes when p ≥ 1 − level.
    horizon : int
        k of the k-step-ahead prediction (0: none).
    prediction_rms, prediction_fit : ndarray, shape (ny,), or None
        RMS error [the output's unit] and NRMSE fit [%] of ŷ(t | t − k) after the window
        (:func:`~idmpc.identification.plant_predict.plant_prediction`).
    y_pred : ndarray, shape (N, ny), or None
        ŷ(t | t − k) (NaN for t < k).
    """

    x0: np.ndarray
    window: int
    rms: np.ndarray
    fit: np.ndarray
    y_sim: np.ndarray
    independence_p: np.ndarray
    whiteness_p: np.ndarray
    lags: int
    level: float
    horizon: int = 0
    prediction_rms: np.ndarray | None = None
    prediction_fit: np.ndarray | None = None
    y_pred: np.ndarray | None = None

    def summary(self) -> dict:
        """The validation's numbers, for result.json.

        Returns
        -------
        dict
        """
        alpha = 1 - self.level
        pred = ({} if not self.horizon else
                {"prediction": {"horizon": self.horizon, "rms": self.prediction_rms,
                                "fit_percent": self.prediction_fit}})
        return {"x0": self.x0, "window": self.window, "rms": self.rms, "fit_percent": self.fit, **pred,
                "residual_tests": {"lags": self.lags, "level": self.level,
                                   "independence_p": self.independence_p, "whiteness_p": self.whiteness_p,
                                   "independent": bool(np.all(self.independence_p >= alpha)),
                                   "white": bool(np.all(self.whiteness_p >= alpha))}}


def _residual_tests(err, U, lags: int):
    """(independence p (ny, m), whiteness p (ny,)) of simulation errors against the inputs."""
    from scipy.stats import chi2

    N, ny = err.shape
    taus = np.arange(1, lags + 1)
    indep, white = np.ones((ny, U.shape[1])), np.ones(ny)
    for i in range(ny):
        e = err[:, i]
        lam = float(e @ e / N)
        if not lam > 0:          # a perfect simulation: nothing left to test
            continue
        s, dof = portmanteau(e, lagged(e, taus), None, lam, weights=(N + 2) / (N - taus))
        white[i] = chi2.sf(s, dof) if dof else 1.0
        for j in range(U.shape[1]):
            s, dof = portmanteau(e, lagged(U[:, j], range(lags + 1)), None, lam)
            indep[i, j] = chi2.sf(s, dof) if dof else 1.0
    return indep, white


def validate_plant(model: PlantModel, u, y, *, window: int = 20, x0="estimate",
                   max_iterations: int = 200, lags: int = 25, level: float = 0.99,
                   horizon: int = 0, measurement_std=None) -> PlantValidation:
    """Simulate ``model`` over a validation record from its start, the benchmarks' protocol:
    the initial state fitted to a stated initial window (θ held at the model's), the errors
    reported over the rest, in the outputs' units and as NRMSE fit.

    Parameters
    ----------
    model : PlantModel
        The identified model (its θ; its x0 the start of the initial-state fit).
    u : array_like, shape (N, m)
    y : array_like, shape (N, ny)
    window : int
        Samples for the initial state (≥ 1; the error excludes them).
    x0 : "estimate", "given" or sequence of str
        Which initial states to fit (as :func:`identify_plant`).
    max_iterations : int
    lags : int
        The residual tests' largest lag.
    level : float
        Their confidence.
    horizon : int
        k of the k-step-ahead prediction (0: none): an EKF from x̂(0)
        (:func:`~idmpc.identification.plant_predict.plant_prediction`).
    measurement_std : array_like, shape (ny,), optional
        The predictor's measurement noise [the outputs' units], e.g. the estimation's
        residual level (default: as :func:`~idmpc.identification.plant_predict.plant_prediction`).

    Returns
    -------
    PlantValidation
    """
    U, Y = _data(model, u, y)
    N, ny = Y.shape
    window = _checks.integer(window, "window", minimum=1)
    lags = _checks.integer(lags, "lags", minimum=1)
    level = _checks.probability(level, "level")
    if window + 2 * lags >= N:
        raise InputError(f"window ({window}) and the residual tests' {lags} lags need more than "
                         f"{window + 2 * lags} samples to validate on, the record has {N}", field="window")
    free = _free_states(model, x0)
    x_hat = np.array(model.x0, dtype=float)
    if free.size:
        d, sw = model.n_params, np.sqrt(model.weights)
        scale = np.concatenate([np.where(model.theta != 0, np.abs(model.theta), 1.0),
                                np.asarray(model.plant.x_scale, float)[free]])
        fun, jac = _criterion(model, [(U[:window], Y[:window])], sw, scale, free)
        z_theta = model.theta / scale[:d]
        best = _search(lambda zx: fun(np.concatenate([z_theta, zx])),
                       lambda zx: jac(np.concatenate([z_theta, zx]))[:, d:],
                       [x_hat[free]], (np.full(free.size, -np.inf), np.full(free.size, np.inf)),
                       scale[d:], 1e-12, max_iterations)[0]
        x_hat[free] = best.x * scale[d:]
    # (simulate takes the excitation itself: it applies the input delays, which U already has)
    y_sim = dataclasses.replace(model, x0=tuple(x_hat)).simulate(u)
    err = Y[window:] - y_sim[window:]
    rms = np.sqrt(np.mean(err**2, axis=0))
    fit = np.array([nrmse_fit(Y[window:, i], y_sim[window:, i]) for i in range(ny)])
    indep, white = _residual_tests(err, U[window:], lags)
    horizon = _checks.integer(horizon, "horizon", minimum=0)
    if not horizon:
        return PlantValidation(x_hat, window, rms, fit, y_sim, indep, white, lags, level)
    y_pred = plant_prediction(model, u, Y, horizon, x0=x_hat, measurement_std=measurement_std)
    start = max(window, horizon)
    perr = Y[start:] - y_pred[start:]
    p_rms = np.sqrt(np.mean(perr**2, axis=0))
    p_fit = np.array([nrmse_fit(Y[start:, i], y_pred[start:, i]) for i in range(ny)])
    return PlantValidation(x_hat, window, rms, fit, y_sim, indep, white, lags, level, horizon, p_rms, p_fit,
                           y_pred)
