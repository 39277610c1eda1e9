"""Prediction-error identification of multivariable state-space and grey-box models.

The criterion is the Gaussian likelihood's: minimize log det Λ(θ), Λ(θ) = (1/N) Σ ε εᵀ with
ε = y − ŷ(t | t−1, θ) the one-step prediction errors of the innovations predictor. It is
minimized as a sequence of weighted least-squares problems (Λ held, Σ εᵀ Λ⁻¹ ε minimized by
scipy's trust-region least squares with the exact Jacobian from the predictor's
sensitivity recursions, then Λ updated) until Λ settles; the fixed point is a stationary
point of log det Λ. The covariance of θ̂ is the inverse of the information
Σ ψ Λ⁻¹ ψᵀ (ψ = ∂ŷ/∂θ) at the estimate, with the initial states' columns eliminated
(they are nuisance parameters).

Structures: anything with ``theta``, ``names``, ``n_params``, ``with_theta``, ``matrices()``
(an :class:`~idmpc.models.innovations.InnovationsModel`) and ``derivatives()`` (per
parameter ∂A, ∂B, ∂C, ∂D, ∂K): :class:`~idmpc.models.canonical.CanonicalStateSpace`,
:class:`~idmpc.models.mimo_greybox.MIMOGreyBox`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, InputTypeError, NumericalError
from idmpc.identification.data import IOData
from idmpc.models.state_filter import predictor_sensitivities

__all__ = ["SSEstimate", "pem_ss"]

_X0_MODES = ("estimate", "zero")
# predictors with a pole this close to the unit circle are refused (their sensitivities
# ring for the whole record and the information is meaningless)
_MAX_PREDICTOR_POLE = 0.9995


@dataclass(frozen=True, eq=False)
class SSEstimate:
    """A prediction-error estimate of a multivariable structure.

    Attributes
    ----------
    structure : object
        The structure at θ̂ (``structure.matrices()`` is the model).
    covariance : ndarray, shape (d, d)
        cov θ̂ (the inverse information, initial states eliminated).
    noise_covariance : ndarray, shape (ny, ny)
        Λ̂ = (1/N) Σ ε εᵀ.
    x0 : ndarray, shape (n_experiments, n)
        x̂(0) of each experiment (zeros when not estimated).
    n_samples : int
        Samples in the criterion.
    cost : float
        log det Λ̂.
    iterations : int
        Outer (Λ) iterations.
    status : str
        The optimizer's last message.
    converged : bool
        Λ settled within ``max_outer`` updates and the last least-squares solve met its
        tolerances (not its evaluation cap): otherwise θ̂ and its covariance may be off.
    """

    structure: object
    covariance: np.ndarray
    noise_covariance: np.ndarray
    x0: np.ndarray
    n_samples: int
    cost: float
    iterations: int
    status: str
    converged: bool = True

    @property
    def theta(self) -> np.ndarray:
        """θ̂, shape (d,)."""
        return self.structure.theta

    @property
    def model(self):
        """The estimated :class:`~idmpc.models.innovations.InnovationsModel`, with Λ̂."""
        m = self.structure.matrices()
        return m.with_noise(m.K, self.noise_covariance)

    @property
    def std(self) -> np.ndarray:
        """Standard errors of θ̂, shape (d,)."""
        return np.sqrt(np.diag(self.covariance))

    def contains(self, theta, alpha: float = 0.95) -> bool:
        """Whether ``theta`` lies in the α confidence ellipsoid {(θ − θ̂)ᵀ cov⁻¹ (θ − θ̂) ≤ χ²_α(d)}.

        Parameters
        ----------
        theta : array_like, shape (d,)
            A parameter vector.
        alpha : float
            The confidence level.

        Returns
        -------
        bool
            Inside (or on) the ellipsoid.
        """
        delta = np.asarray(theta, dtype=float) - self.theta
        m2 = float(delta @ np.linalg.solve(self.covariance, delta))
        return m2 <= chi2.ppf(_checks.probability(alpha, "alpha"), self.theta.size)

    def pole_covariance(self) -> tuple[np.ndarray, np.ndarray]:
        """The poles and the covariance of (Re, Im) of each, to first order.

        Returns
        -------
        poles : ndarray, shape (n,), complex
        covariance : ndarray, shape (n, 2, 2)
            cov(Re λ, Im λ) from ∂λ = wᴴ ∂A v / wᴴ v (simple eigenvalues).
        """
        A = self.structure.matrices().A
        lam, V = np.linalg.eig(A)
        W = np.linalg.inv(V).conj().T                       # left eigenvectors, wᴴ v = 1
        dA = [d[0] for d in self.structure.derivatives()]
        J = np.array([[W[:, k].conj() @ dAi @ V[:, k] for dAi in dA] for k in range(lam.size)])
        cov = np.empty((lam.size, 2, 2))
        for k in range(lam.size):
            G = np.vstack([J[k].real, J[k].imag])
            cov[k] = G @ self.covariance @ G.T
        return lam, cov

    def to_dict(self) -> dict:
        """The estimate as JSON-ready data.

        Returns
        -------
        dict
            The model, θ̂, covariance and loss, JSON-ready.
        """
        m = self.model
        out = {"method": "pem (log det Λ)", "names": list(_names(self.structure)),
               "theta": self.theta.tolist(), "std": self.std.tolist(),
               "covariance": self.covariance.tolist(), "noise_covariance": self.noise_covariance.tolist(),
               "x0": self.x0.tolist(), "n_samples": self.n_samples, "cost_logdet": self.cost,
               "iterations": self.iterations, "status": self.status, "converged": self.converged,
               "A": m.A.tolist(), "B": m.B.tolist(), "C": m.C.tolist(), "D": m.D.tolist(),
               "K": None if m.K is None else m.K.tolist(),
               "poles": [[float(p.real), float(p.imag)] for p in m.poles()]}
        return out


def _names(structure) -> tuple[str, ...]:
    """Every parameter's name (a grey box's physical names and its K entries)."""
    return tuple(getattr(structure, "all_names", structure.names))


def _segments(structure, data: IOData):
    if not all(hasattr(structure, a) for a in ("matrices", "derivatives", "with_theta", "theta")):
        raise InputTypeError(f"pem_ss takes a multivariable structure (CanonicalStateSpace from "
                             f"canonical_form, MIMOGreyBox), got {type(structure).__name__}",
                             field="structure")
    if not isinstance(data, IOData):
        raise InputError(f"pem_ss takes an IOData record, got {type(data).__name__}", field="data")
    model = structure.matrices()
    if (data.nu, data.ny) != (model.nu, model.ny):
        raise DimensionError(f"the model has {model.nu} inputs and {model.ny} outputs but the data have "
                             f"{data.nu} ({', '.join(data.input_names)}) and {data.ny} "
                             f"({', '.join(data.output_names)}); the channel counts must match",
                             field="data")
    if abs(model.Ts - data.Ts) > 1e-9 * data.Ts:
        raise InputError(f"the model is sampled at Ts = {model.Ts:g} s, the data at {data.Ts:g} s",
                         field="Ts")
    return [(e.Y, e.U) for e in data.experiments()]


def _residuals(structure, theta, x0s, segments, Li, want_jac: bool):
    """Whitened prediction errors (stacked) and, optionally, their Jacobian in (θ, x0s).
    An unstable predictor gives None: the criterion is defined on stable predictors only
    (an unstable one can fit a record's end with a mode that grows a millionfold)."""
    s = structure.with_theta(theta)
    model = s.matrices()
    if not want_jac and np.abs(model.predictor_poles()).max() >= _MAX_PREDICTOR_POLE:
        return None, None
    derivs = s.derivatives() if want_jac else []
    n, d = model.order, len(theta)
    n_x0 = 0 if x0s is None else n * len(segments)
    res, jac = [], []
    for k, (Y, U) in enumerate(segments):
        x0 = None if x0s is None else x0s[k]
        dx0 = np.eye(n) if (want_jac and x0s is not None) else None
        with np.errstate(over="ignore", invalid="ignore"):
            yhat, dy = predictor_sensitivities(model, derivs, Y, U, x0, dx0)
        eps = (Y - yhat) @ Li.T
        res.append(eps.reshape(-1))
        if want_jac:
            J = np.zeros((Y.shape[0], Y.shape[1], d + n_x0))
            J[:, :, :d] = -(Li @ dy[:, :, :d])
            if x0s is not None:
                J[:, :, d + k * n:d + (k + 1) * n] = -(Li @ dy[:, :, d:])
            jac.append(J.reshape(-1, d + n_x0))
    r = np.concatenate(res)
    return (r, np.vstack(jac)) if want_jac else (r, None)


def pem_ss(structure, data: IOData, *, x0: str = "estimate", max_outer: int = 20, tol: float = 1e-6,
           max_nfev: int = 100):
    """The prediction-error (maximum-likelihood) estimate of a multivariable structure.

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        The structure; its ``theta`` is the starting point (e.g. from
        :func:`~idmpc.identification.subspace.n4sid` through
        :func:`~idmpc.models.canonical.canonical_form`).
    data : IOData
        nu inputs, ny outputs, one or more experiments (each gets its own x̂(0)).
    x0 : {"estimate", "zero"}
        Estimate each experiment's initial state (data that do not start at rest) or
        start the predictor at zero.
    max_outer : int
        Most Λ updates.
    tol : float
        Relative change of Λ (Frobenius) that ends the Λ iterations.
    max_nfev : int
        Most function evaluations of each weighted least-squares solve.

    Returns
    -------
    SSEstimate

    Raises
    ------
    InputError
        Channel counts that do not match, a bad ``x0``.
    NumericalError
        A non-finite criterion at the start (an unstable predictor for the starting θ), a
        singular information matrix (a parameter the data do not determine: named).
    """
    if x0 not in _X0_MODES:
        raise InputError(f"x0 must be one of {_X0_MODES}, got {x0!r}", field="x0")
    segments = _segments(structure, data)
    n = structure.matrices().order
    d = structure.n_params
    x0s = np.zeros((len(segments), n)) if x0 == "estimate" else None
    n_total = sum(Y.shape[0] for Y, _ in segments)
    ny = segments[0][0].shape[1]
    if n_total * ny <= d + (0 if x0s is None else x0s.size):
        raise DimensionError(f"{n_total} samples of {ny} outputs cannot determine {d} parameters"
                             + ("" if x0s is None else f" and {x0s.size} initial states"), field="data")
    p = np.concatenate([structure.theta, np.zeros(0) if x0s is None else x0s.ravel()])

    def split(p):
        return p[:d], (None if x0s is None else p[d:].reshape(x0s.shape))

    r0, _ = _residuals(structure, *split(p), segments, np.eye(ny), False)
    if r0 is None or not np.all(np.isfinite(r0)):
        raise NumericalError("the starting model's predictor is unstable (A − K C, or A for output error, "
                             "has a pole on or outside the unit circle); start from n4sid, whose gain is "
                             "stabilized", field="theta")
    p, lam, Li, it, status, converged = _alternate(structure, segments, split, p, n_total, max_outer, tol,
                                                   max_nfev)
    theta, xs = split(p)
    _, J = _residuals(structure, theta, xs, segments, Li, True)
    cov = _theta_covariance(J, d, _names(structure))
    est = structure.with_theta(theta)
    return SSEstimate(est, cov, lam, np.zeros((len(segments), n)) if xs is None else xs,
                      n_total, float(np.linalg.slogdet(lam)[1]), it, str(status), converged)


def _alternate(structure, segments, split, p, n_total: int, max_outer: int, tol: float, max_nfev: int):
    """Weighted least squares with Λ held, then Λ updated, until Λ settles: the stationary
    point of log det Λ. Returns (p, Λ, chol(Λ)⁻¹, iterations, last message, converged)."""
    ny = segments[0][0].shape[1]
    size = n_total * ny
    Li, lam_old, logdet_old, status, it, settled, solved = np.eye(ny), None, np.inf, "", 0, False, False
    for it in range(1, max_outer + 1):  # noqa: B007 (the count is reported)
        def fun(p, Li=Li):
            r, _ = _residuals(structure, *split(p), segments, Li, False)
            if r is None:      # outside the stable predictors: a cost no step accepts
                return np.full(size, 1e100)
            return np.where(np.isfinite(r), r, 1e100)

        def jac(p, Li=Li):
            return _residuals(structure, *split(p), segments, Li, True)[1]

        sol = least_squares(fun, p, jac=jac, method="trf", x_scale="jac", max_nfev=max_nfev,
                            ftol=1e-10, xtol=1e-10, gtol=1e-10)
        p, status, solved = sol.x, sol.message, sol.status > 0     # 0: the evaluation cap
        E = sol.fun.reshape(-1, ny) @ np.linalg.inv(Li).T
        lam = E.T @ E / n_total
        lam = 0.5 * (lam + lam.T)
        if np.linalg.eigvalsh(lam)[0] <= 0:
            raise NumericalError("the prediction errors have a singular covariance (an output predicted "
                                 "exactly): Λ is not positive definite", field="data")
        Li = np.linalg.inv(np.linalg.cholesky(lam))
        logdet = np.linalg.slogdet(lam)[1]
        # settled: Λ itself, or the criterion log det Λ to 1e-3 of a standard error (its
        # sampling spread is about √(2 ny / N)), whichever comes first
        if lam_old is not None and (np.linalg.norm(lam - lam_old) <= tol * np.linalg.norm(lam)
                                    or abs(logdet - logdet_old) <= 1e-3 * np.sqrt(2 * ny / n_total)):
            settled = True
            break
        lam_old, logdet_old = lam, logdet
    return p, lam, Li, it, status, settled and solved


def _theta_covariance(J: np.ndarray, d: int, names) -> np.ndarray:
    """cov θ̂ = the θ block of (JᵀJ)⁻¹ (J whitened), the initial states eliminated."""
    F = J.T @ J
    scale = np.sqrt(np.maximum(np.diag(F), np.finfo(float).tiny))
    Fs = F / np.outer(scale, scale)
    w, V = np.linalg.eigh(Fs)
    if w[0] <= 1e-12 * w[-1]:
        worst = _checks.largest_index(V[:d, 0]) if d else 0   # (the null direction's largest part)
        cond = w[-1] / max(w[0], 1e-300)
        raise NumericalError(f"the information matrix is singular (condition {cond:.2g}): "
                             f"the data do not determine {names[worst]!r} (and the parameters it trades "
                             "off with); excite more, fix it, or choose identifiable indices", field="theta")
    inv = (V / w) @ V.T / np.outer(scale, scale)
    cov = inv[:d, :d]
    return 0.5 * (cov + cov.T)
