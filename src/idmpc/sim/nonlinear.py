"""Closed-loop simulation of a nonlinear plant with an MPC (theory §8, step 5).

The plant is integrated accurately — RK4 with many substeps, never the
controller's own discrete model — optionally with parameter mismatch (a
different ``true_plant``) and measurement noise.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from idmpc import _checks, _interrupt
from idmpc.errors import DivergenceError, InputError, Interrupted, SofteningWarning, SolverError
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.problem import mpc_problem
from idmpc.nmpc.records import MPCRun
from idmpc.nmpc.setting_fields import delay_samples
from idmpc.status import Status

__all__ = ["MPCRun", "bound_excess", "simulate_mpc", "stage_cost"]


def stage_cost(settings, plant, x, u, u_prev, t) -> float:
    """The MPC's stage cost at (x, u) (wrapped angles; output term at time t): the
    problem's (:meth:`idmpc.nmpc.problem.MPCProblem.stage_cost`)."""
    return mpc_problem(plant, settings).stage_cost(plant, x, u, u_prev, t)


def _check_options(on_failure, estimator, noise) -> None:
    if on_failure not in ("raise", "return"):
        raise InputError(f"on_failure must be 'raise' or 'return', got {on_failure!r}", field="on_failure")
    if estimator is not None and noise:
        raise InputError("noise: with an estimator the measurement noise is the estimator's "
                         "(measurement_noise); leave noise at 0", field="noise")


def _process_noise(process_noise, n: int) -> np.ndarray | None:
    """σ per state of the process noise (a scalar for all), checked; None without one."""
    if process_noise is None:
        return None
    try:
        sigma_w = np.asarray(process_noise, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        sigma_w = np.full(n, np.nan)
    if sigma_w.size == 1:
        sigma_w = np.full(n, sigma_w[0])
    if sigma_w.size != n or not np.all(np.isfinite(sigma_w)) or np.any(sigma_w < 0):
        raise InputError(f"process_noise must be {n} standard deviations ≥ 0, got {process_noise}",
                         field="process_noise")
    return sigma_w


class _Stopped(Exception):
    """The loop cannot go on: (the error, the run's status)."""


def bound_excess(plant, run, x_bounds, output_bounds):
    """How far a closed loop went outside its state bounds and the plant's outputs outside
    theirs: the largest excess per state and per output (None where not bounded).

    Parameters
    ----------
    plant : Plant
        The plant (its output map).
    run : MPCRun
        The closed loop.
    x_bounds, output_bounds : (array_like, array_like) or None
        The settings' bounds.

    Returns
    -------
    (ndarray or None, ndarray or None)
        Excess per state (n,) and per output, in their units.
    """
    ok = np.all(np.isfinite(run.x), axis=1)
    finite = run.x[ok]
    xviol = yviol = None
    if x_bounds is not None and finite.size:
        lo_x, hi_x = (np.asarray(b, float).reshape(-1) for b in x_bounds)
        xviol = np.max(np.maximum(np.maximum(finite - hi_x, lo_x - finite), 0.0), axis=0)
    if output_bounds is not None and finite.size:
        Y = plant.output_trajectory(np.where(ok[:, None], run.x, 0.0), run.u)[ok]
        yviol = np.max(np.maximum(np.maximum(Y - output_bounds[1], output_bounds[0] - Y), 0.0), axis=0)
    return xviol, yviol


def _unusable_fallback(k: int, run: int, T: int, du, step) -> str | None:
    """Why a fallback input (the shifted plan's) cannot be applied, or None when it can:
    there is no plan at the first sample, the plan of horizon T is used up, or its input
    step breaks the rate bounds ``du`` (lower, upper)."""
    if k == 0:
        return "at the first sample (there is no previous plan to fall back on)"
    if run >= T:
        return f"{run} samples in a row (the shifted plan of horizon {T} is used up)"
    tol = 1e-9 * np.maximum(np.abs(du[0]), np.abs(du[1])) + 1e-12 if du is not None else 0.0
    if du is not None and (np.any(step > du[1] + tol) or np.any(step < du[0] - tol)):
        return "and its fallback input breaks the rate bounds du_bounds"
    return None


def _warn_softened(plant, settings, run) -> None:
    """A bound the user asked hard that had to be softened is said, with the count and the
    worst excess (a SofteningWarning), never left to the records."""
    if not run.softened or settings.state_bound_penalty != "hard":
        return
    xviol, yviol = bound_excess(plant, run, settings.x_bounds, settings.output_bounds)
    worst = []
    for names, viol in ((plant.states, xviol), (None, yviol)):
        if viol is not None and np.any(viol > 0):
            i = int(np.argmax(viol))
            worst.append(f"{names[i] if names else f'output {i}'} by {viol[i]:.3g}")
    warnings.warn(f"hard state bounds admitted no input at {run.softened} of {run.u.shape[0]} samples and "
                  "were softened there" + (f"; worst excess: {', '.join(worst)}" if worst else
                                           " (the closed loop stayed inside them)"),
                  SofteningWarning, stacklevel=3)


def simulate_mpc(plant, controller, x0, steps: int, *, true_plant=None, substeps: int = 20,
                 noise: float = 0.0, seed=None, keep_records: bool = False,
                 divergence_bound: float = 1e6, estimator=None, x0_estimate=None,
                 input_disturbance=None, process_noise=None, progress=None, on_failure: str = "raise",
                 input_delay=None) -> MPCRun:
    """Run ``controller`` on the plant for ``steps`` samples from ``x0``.

    Parameters
    ----------
    plant : Plant
        The controller's model; ``true_plant`` (default: the same) is integrated.
    controller : SLMPC, KernelMPC or IpoptMPC
    x0 : array_like, shape (n,)
    steps : int
        Samples K ≥ 1.
    substeps : int
        RK4 steps per sample of the accurate integration (≥ 1).
    noise : float
        Standard deviation of the measurement noise on the whole state (≥ 0).
    seed : int, optional
        Seed of every draw (noises).
    estimator : ExtendedKalmanFilter or UnscentedKalmanFilter, optional
        Output feedback: the controller acts on the estimate, updated each sample by the
        estimator's measurement of the true state (its own noise, drawn from ``seed``).
    x0_estimate : array_like (n,), optional
        The estimator's prior (default: x0).
    input_disturbance : array_like (m,), optional
        A constant disturbance on the true plant's input (a load). With an estimator of
        ``disturbance="input"`` the plan is in v = u + d̂ and u = v − d̂ is applied (clipped).
    progress : callable, optional
        ``progress(samples_done)`` every 50 samples and at the end (untimed).
    process_noise : float or array_like (n,), optional
        Standard deviation of a random disturbance added to the true state after each
        sample (w_k ~ N(0, diag σ²), drawn from ``seed``): unmodelled forces.
    divergence_bound : float
        The run has diverged when some |x_i| exceeds ``divergence_bound · x_scale_i``.
    keep_records : bool
        Keep every step's record (plans, statuses, timings) in ``records``.
    input_delay : int or sequence of int, optional
        The true plant's input delays [samples] (zero input before the start; the cost is of
        the inputs that act). The controller knows of them through its settings' ``delay``.
    on_failure : {"raise", "return"}
        A run that cannot go on raises its error (below), or returns the samples done, its
        ``status``, ``reason`` and ``error`` saying why it stopped.

    Returns
    -------
    MPCRun
        Trajectories, step times, cost and the run's status.

    Raises
    ------
    DivergenceError
        The state became non-finite or left the divergence bound, or the cost overflowed.
    SolverError
        A QP failed where its fallback is not a valid input (the first sample, the shifted
        plan used up, or rate bounds broken); recovered failures count in ``fallbacks``.
    Interrupted
        SIGINT/SIGTERM under the ``idmpc`` command's handlers (with ``on_failure="return"``
        none of these is raised: the partial run carries it).
    """
    steps = _checks.integer(steps, "steps", minimum=1)
    noise = _checks.positive(noise, "noise", allow_zero=True)
    _check_options(on_failure, estimator, noise)
    bound = _checks.positive(divergence_bound, "divergence_bound")
    problem = getattr(controller, "problem", None) or mpc_problem(plant, controller.settings)  # its cost
    x = _checks.vector(x0, "x0", length=plant.n).copy()
    truth = _Truth.of(plant, true_plant, controller.settings.Ts, substeps, input_disturbance, process_noise,
                      seed, noise, input_delay)
    trace = _Trace(plant, controller, estimator, x)
    try:
        _loop(trace, problem, truth, x, x0_estimate, steps, keep_records, progress, bound)
    except _Stopped as stop:
        exc, status = stop.args
        if on_failure == "raise":
            raise exc from None
        return trace.run(status, str(exc), exc)
    run = trace.run(Status.COMPLETED, "")
    _warn_softened(plant, controller.settings, run)
    return run


def _input_delays(input_delay, m: int) -> tuple[int, ...]:
    """The true plant's delay of each input (checked; none: zeros)."""
    delay = (0,) if input_delay is None else delay_samples(input_delay)
    if len(delay) not in (1, m):
        raise InputError(f"input_delay must be one number or {m} (one per input), got {len(delay)}",
                         field="input_delay")
    return delay * m if len(delay) == 1 else delay


@dataclass(frozen=True)
class _Truth:
    """The simulated plant: its accurate map F, the input disturbance, the process noise σ
    (or None), the run's random draws, the state measurement noise σ and each input's delay
    [samples]."""

    F: object
    d: np.ndarray
    sigma_w: np.ndarray | None
    rng: np.random.Generator
    noise: float
    delay: tuple = ()

    @classmethod
    def of(cls, plant, true_plant, Ts, substeps, input_disturbance, process_noise, seed, noise,
           input_delay=None) -> _Truth:
        """The simulated plant of :func:`simulate_mpc`'s arguments, checked."""
        substeps = _checks.integer(substeps, "substeps", minimum=1)
        d = np.zeros(plant.m) if input_disturbance is None else _checks.vector(
            input_disturbance, "input_disturbance", length=plant.m)
        return cls(rk4_function(true_plant or plant, Ts, substeps), d, _process_noise(process_noise, plant.n),
                   _checks.rng(seed), noise, _input_delays(input_delay, plant.m))

    def advance(self, x, u) -> np.ndarray:
        """The true state one sample on under input u (disturbed, and the process noise drawn)."""
        x = np.asarray(self.F(x, u + self.d)).ravel()
        return x if self.sigma_w is None else x + self.sigma_w * self.rng.standard_normal(x.size)


def _loop(trace, problem, truth: _Truth, x, x0_estimate, steps: int, keep_records: bool, progress,
          bound) -> None:
    """The closed loop's samples, accumulated in ``trace``; _Stopped when it cannot go on."""
    plant, controller, estimator = trace.plant, trace.controller, trace.estimator
    s = controller.settings
    est = None if estimator is None else estimator.initial_state(x if x0_estimate is None else x0_estimate)
    state = controller.initial_state(x)
    u_prev = np.zeros(plant.m)
    acted = np.zeros(plant.m)             # the input that acted over the last sample
    sent = []                             # what the controller sent, by sample (for the delays)
    limit = bound * np.asarray(plant.x_scale, float)
    for k in range(steps):
        if _interrupt.requested():
            raise _Stopped(Interrupted(f"interrupted by {_interrupt.requested()} after {k} of {steps} "
                                       "samples"), Status.INTERRUPTED)
        if est is not None:       # output feedback: the controller acts on the estimate
            est, meas, d_hat = trace.estimate(est, x, acted, truth.rng, truth.d)
        else:
            meas = x + truth.noise * truth.rng.standard_normal(x.size) if truth.noise else x
        u, state, rec = controller.step(state, meas)
        if trace.offset_free:     # the plan is in v = u + d̂: apply u = v − d̂ within the bounds
            u = np.clip(u - d_hat, *plant.u_bounds)
        trace.record(k, rec, u, u_prev, keep_records)
        sent.append(u)
        act = (np.array([sent[k - d][j] if k >= d else 0.0 for j, d in enumerate(truth.delay)])
               if any(truth.delay) else u)
        trace.cost += problem.stage_cost(plant, x, act, acted, k * s.Ts)
        x = truth.advance(x, act)
        acted = act
        trace.xs.append(x.copy())
        trace.us.append(u.copy())
        u_prev = u
        if progress is not None and ((k + 1) % 50 == 0 or k + 1 == steps):
            progress(50 if (k + 1) % 50 == 0 else (k + 1) % 50)
        if what := _diverged(x, trace.cost, limit, bound):
            raise _Stopped(DivergenceError(f"the closed loop diverged: the plant state {what} at sample "
                                           f"{k + 1} (t = {(k + 1) * s.Ts:.4g} s)"), Status.DIVERGED)


def _diverged(x, cost, limit, bound) -> str:
    """How the closed loop diverged ("" while it has not)."""
    if not np.all(np.isfinite(x)):
        return "became non-finite"
    if np.any(np.abs(x) > limit):
        return f"left the divergence bound {bound:g} × x_scale"
    return "" if np.isfinite(cost) else "was finite but the cost overflowed"


class _Trace:
    """What a closed loop accumulates sample by sample, and the run it makes."""

    def __init__(self, plant, controller, estimator, x):
        self.plant, self.controller, self.estimator = plant, controller, estimator
        self.offset_free = estimator is not None and getattr(estimator, "disturbance", "none") == "input"
        self.xs, self.us, self.ts, self.recs = [x.copy()], [], [], []
        self.x_hat, self.t_est, self.d_hat = [], [], []
        self.cost = self.viol = 0.0
        self.fallbacks = self.softened = self.run_of_fallbacks = 0

    def estimate(self, est, x, u_prev, rng, d):
        """(estimate, the controller's measurement, d̂ or None) after the estimator's update;
        the sensor reads the input acting at the plant, u_prev + d (outputs y = h(x, u))."""
        y = self.estimator.measure(x, rng, u_prev + d)
        t_e = time.perf_counter()
        try:
            est = self.estimator.update(est, u_prev, y)
        except DivergenceError as exc:     # the filter lost the plant: keep what ran
            raise _Stopped(exc, Status.DIVERGED) from None
        self.t_est.append(time.perf_counter() - t_e)
        meas, d_hat = self.estimator.split(est) if hasattr(self.estimator, "split") else (est.x, None)
        self.x_hat.append(meas.copy())
        if d_hat is not None:
            self.d_hat.append(d_hat.copy())
        return est, meas, d_hat

    def record(self, k: int, rec, u, u_prev, keep: bool) -> None:
        """Count the step (time, softening, fallbacks) and the input's bound violations; stop
        when a fallback input cannot be applied (:func:`_unusable_fallback`)."""
        s, (lo, hi) = self.controller.settings, self.plant.u_bounds
        du = s.du_bounds     # (lower, upper) or None
        self.ts.append(rec.total_seconds)
        self.softened += bool(rec.softened)
        if keep:
            self.recs.append(rec)
        if rec.fallback:
            self.run_of_fallbacks += 1
            if why := _unusable_fallback(k, self.run_of_fallbacks, int(s.horizon), du, u - u_prev):
                raise _Stopped(SolverError(f"the MPC's QP failed (status {rec.status}) {why}, at sample {k} "
                                           f"(t = {k * s.Ts:.4g} s)"), Status.SOLVER_FAILURE)
            self.fallbacks += 1
        else:
            self.run_of_fallbacks = 0
        self.viol = max(self.viol, float(np.max(np.maximum(u - hi, lo - u))))
        if du is not None and k:
            self.viol = max(self.viol, float(np.max(np.maximum(u - u_prev - du[1], du[0] - (u - u_prev)))))

    def run(self, status, reason, error=None) -> MPCRun:
        """The samples done as an :class:`MPCRun`."""
        n, m, Ts = self.plant.n, self.plant.m, self.controller.settings.Ts
        filtered = self.estimator is not None
        return MPCRun(np.arange(len(self.xs)) * Ts, np.array(self.xs), np.array(self.us).reshape(-1, m),
                      np.array(self.ts), self.cost, self.controller.stats.get("qp_failures", 0),
                      max(self.viol, 0.0), self.recs, status, reason, self.fallbacks,
                      np.array(self.x_hat).reshape(-1, n) if filtered else None,
                      np.array(self.t_est) if filtered else None,
                      np.array(self.d_hat).reshape(-1, m) if self.offset_free else None, error,
                      softened=self.softened)
