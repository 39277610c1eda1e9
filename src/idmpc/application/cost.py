"""The application cost V_app(θ): how much worse the application does with model θ.

theory §6. Two semantics, both with common random numbers (one reference and
one disturbance realization shared by every evaluation), so V_app is a smooth
deterministic function of θ with V_app(θ₀) = 0:

* ``"controller"`` (default for MPC): the true system θ₀ runs in closed loop with
  the controller designed from model θ, against the loop with the controller
  designed from θ₀;
* ``"model"`` (P control, fixed gain): the closed loop of model θ with the fixed
  controller (designed from θ₀), against that of θ₀.

Metrics: ``"mse"`` (thesis (4.18)) (1/N) Σ (y(θ,t) − y(θ₀,t))²; ``"stationary"``
(thesis (4.12)) ((y∞(θ) − y∞(θ₀)) / y∞(θ₀))² with y∞ the closed-loop DC gain from
a constant reference; or a callable ``metric(run_theta, run_theta0) -> float`` on
two :class:`~idmpc.sim.ClosedLoopResult` objects.

An unstable closed loop gives V_app = inf (never NaN).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError, InputTypeError, SolverError, UnstableClosedLoopError
from idmpc.models.interop import as_model
from idmpc.parallel import parallel_map
from idmpc.sim.closed_loop import closed_loop_matrices, simulate_closed_loop

__all__ = ["ApplicationCost", "evaluate_rows"]

_SEMANTICS = ("controller", "model")
_METRICS = ("mse", "stationary")



def evaluate_rows(cost, thetas, jobs=1) -> np.ndarray:
    """``cost`` (θ ↦ V_app(θ), with ``n_params``) at each row of ``thetas``, through
    :func:`~idmpc.parallel.parallel_map` (the linear and the plant application costs read it).

    Parameters
    ----------
    cost : callable
        The application cost.
    thetas : array_like, shape (K, d)
        One parameter vector per row.
    jobs : int or dask client
        As :func:`~idmpc.parallel.parallel_map`.

    Returns
    -------
    ndarray, shape (K,)
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    if thetas.shape[1] != cost.n_params:
        raise InputError(f"thetas must have {cost.n_params} columns, got shape {thetas.shape}",
                         field="thetas")
    return np.array(parallel_map(cost, list(thetas), jobs=jobs), dtype=float)

@dataclass(frozen=True, eq=False)
class ApplicationCost:
    """V_app(θ) for a model structure at θ₀ and a controller specification.

    Parameters
    ----------
    model : idmpc model
        The true system at θ₀ (also the structure θ parametrizes).
    controller : PController or MPCSettings
        Anything with ``design(model) -> controller``.
    reference : array_like, shape (N,)
        r_k (for "stationary", only its sign/scale matter: the DC gain is used).
    disturbance : array_like, shape (N,), optional
        Output disturbance v_k shared by all runs (common random numbers).
    semantics : {"controller", "model"}
    metric : {"mse", "stationary"} or callable
    """

    model: object
    controller: object
    reference: np.ndarray
    disturbance: np.ndarray | None = None
    semantics: str = "controller"
    metric: str | Callable = "mse"
    _baseline: object = field(default=None, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "model", as_model(self.model))
        r = _checks.vector(self.reference, "reference", min_length=1)
        object.__setattr__(self, "reference", r)
        if self.disturbance is not None:
            object.__setattr__(self, "disturbance",
                               _checks.vector(self.disturbance, "disturbance", length=r.size))
        if self.semantics not in _SEMANTICS:
            raise InputError(f"semantics must be one of {_SEMANTICS}, got {self.semantics!r}")
        if not callable(self.metric) and self.metric not in _METRICS:
            raise InputError(f"metric must be one of {_METRICS} or a callable, got {self.metric!r}")
        if not hasattr(self.controller, "design"):
            raise InputTypeError("controller must be a specification with design(model), e.g. "
                            "PController(K) or MPCSettings(...)")
        base = self._run(self.model.theta)
        if not base[0]:
            raise UnstableClosedLoopError(
                "the application's closed loop is unstable at θ₀: choose another controller or "
                "reference (V_app is undefined)")
        object.__setattr__(self, "_baseline", base)

    @property
    def theta0(self) -> np.ndarray:
        return np.asarray(self.model.theta, dtype=float)

    @property
    def n_params(self) -> int:
        return int(self.theta0.size)

    # ------------------------------------------------------------ internals
    def _loop(self, theta):
        """(plant, controller) of the run for θ."""
        m = self.model.with_theta(theta)
        if self.semantics == "controller":
            return self.model, self.controller.design(m)
        return m, self.controller.design(self.model)

    def _run(self, theta):
        try:
            plant, ctrl = self._loop(np.asarray(theta, dtype=float))
        except (ValueError, np.linalg.LinAlgError):
            # no controller can be designed from this model (an ill-posed MPC for a
            # wildly wrong θ): the model is useless for the application, V_app = inf
            if self._baseline is None:
                raise
            return False, None
        if self.metric == "stationary":
            return self._dc_gain(plant, ctrl)
        try:
            res = simulate_closed_loop(plant, ctrl, self.reference, self.disturbance)
        except SolverError:
            if self._baseline is None:
                raise
            return False, None  # the controller of this model breaks down: unusable
        return (res.stable and bool(np.all(np.isfinite(res.y)))), res

    @staticmethod
    def _dc_gain(plant, ctrl):
        if getattr(ctrl, "path", "feedback") != "feedback":
            raise InputError("metric 'stationary' needs a linear controller (P or unconstrained "
                             "MPC); use metric 'mse' with constraints")
        A, B, C, D = closed_loop_matrices(plant, ctrl)
        radius = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
        if radius >= 1.0 + 1e-9:
            return False, None
        # y∞ per unit constant reference: the reference enters as ρ = (Σ k_r) r for MPC, K r for P
        unit = ctrl.reference_signal(np.ones(max(getattr(ctrl.settings, "horizon", 1) + 1, 2)))[0] \
            if hasattr(ctrl, "settings") else ctrl.gain
        if A.size:
            gain = C[0] @ np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 1]) + D[0, 1]
        else:
            gain = D[0, 1]
        return True, float(gain * unit)

    # --------------------------------------------------------------- public
    def __call__(self, theta) -> float:
        """V_app(θ) (inf when the closed loop is unstable)."""
        theta = _checks.vector(theta, "theta", length=self.n_params)
        ok, run = self._run(theta)
        if not ok:
            return float("inf")
        _, base = self._baseline
        if self.metric == "stationary":
            if base == 0:
                raise InputError("metric 'stationary' is undefined: the DC gain at θ₀ is zero")
            return float(((run - base) / base) ** 2)
        if callable(self.metric):
            val = float(self.metric(run, base))
        else:
            val = float(np.mean((run.y - base.y) ** 2))
        return val if np.isfinite(val) else float("inf")

    def evaluate_many(self, thetas, *, jobs: int = 1) -> np.ndarray:
        """V_app at each row of ``thetas`` (shape (K, d)), through :func:`parallel_map`.

        Parameters
        ----------
        thetas : array_like, shape (K, d)
            One parameter vector per row.
        jobs : int
            Worker processes (1: serial, -1: every core).

        Returns
        -------
        ndarray, shape (K,)
            V_app(θ) per row (inf where the closed loop diverged).
        """
        return evaluate_rows(self, thetas, jobs)

    def check(self, steps=None, *, rtol: float = 1e-6) -> dict:
        """Check V_app(θ₀) = 0 and V'_app(θ₀) ≈ 0; warn with numbers when not.

        ``steps`` are per-coordinate probes (default 1e-3 |θ₀_i|). The gradient is
        "≈ 0" when the first-order change |g_i h_i| is below a tenth of the
        second-order one V(θ₀ ± h e_i).

        Parameters
        ----------
        steps : array_like, shape (d,), optional
            The probe per coordinate.
        rtol : float
            V_app(θ₀) counts as zero below ``rtol`` times the largest probe value.

        Returns
        -------
        dict
            ``value`` V_app(θ₀), ``gradient`` (d,) by central differences, ``steps`` (d,)
            and ``first_to_second_order`` (d,): |g_i h_i| over the second-order change.
        """
        th0 = self.theta0
        h = np.maximum(1e-3 * np.abs(th0), 1e-6) if steps is None else np.asarray(steps, float)
        v0 = self(th0)
        pts = np.vstack([th0 + np.diag(h), th0 - np.diag(h)])
        vals = self.evaluate_many(pts)
        vp, vm = vals[: th0.size], vals[th0.size :]
        grad = (vp - vm) / (2 * h)
        second = 0.5 * (vp + vm) - v0
        ratio = np.abs(grad * h) / np.maximum(second, np.finfo(float).tiny)
        if abs(v0) > rtol * max(np.max(np.abs(vals[np.isfinite(vals)]), initial=0.0), 1e-300):
            warnings.warn(f"V_app(θ₀) = {v0:.3g} ≠ 0: the application cost is not a degradation",
                          stacklevel=2)
        if np.any(ratio > 0.1):
            i = int(np.argmax(ratio))
            warnings.warn(
                f"the gradient of V_app at θ₀ is not ≈ 0: |g_{i} h_{i}| = {abs(grad[i] * h[i]):.3g} "
                f"vs second-order change {second[i]:.3g} (ratio {ratio[i]:.2g}); θ₀ is not a "
                "minimizer, so the quadratic approximation of theory §2 does not hold",
                stacklevel=2,
            )
        return {"value": v0, "gradient": grad, "steps": h, "first_to_second_order": ratio}
