"""Closed-loop simulation of a nonlinear plant with an MPC (THEORY §8, step 5).

The plant is integrated accurately — RK4 with many substeps, never the
controller's own discrete model — optionally with parameter mismatch (a
different ``true_plant``) and measurement noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.errors import DivergenceError
from idmpc.nmpc.slmpc import wrap_angle

__all__ = ["MPCRun", "simulate_mpc", "stage_cost"]


def stage_cost(settings, plant, x, u, u_prev, t) -> float:
    """The MPC's stage cost at (x, u) (wrapped angles; output term at time t)."""
    e = x - settings.target
    for i in settings.wrap:
        e[i] = wrap_angle(e[i])
    c = float(np.sum(settings.state_weight**2 * e**2) + np.sum(settings.input_weight**2 * u**2))
    if settings.rate_weight is not None:
        c += float(np.sum(np.asarray(settings.rate_weight) ** 2 * (u - u_prev) ** 2))
    if settings.output_weight is not None:
        y = np.array([float(v) for v in plant.output(x, plant.parameters)])
        c += float(np.sum(np.asarray(settings.output_weight) ** 2 * (y - settings.output_reference(t)) ** 2))
    return c


@dataclass(frozen=True, eq=False)
class MPCRun:
    """A closed-loop run: trajectories, timing and outcome.

    Attributes
    ----------
    t : ndarray, shape (K+1,)
    x : ndarray, shape (K+1, n)
    u : ndarray, shape (K, m)
    step_seconds : ndarray, shape (K,)
        Full controller step (linearize + QP + bookkeeping), measured in process.
    closed_loop_cost : float
    qp_failures : int
    max_constraint_violation : float
        Largest excess of u over its bounds (and of Δu over its bounds).
    records : list
        The controller's step records.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    step_seconds: np.ndarray
    closed_loop_cost: float
    qp_failures: int
    max_constraint_violation: float
    records: list = field(repr=False, default_factory=list)

    def step_ms(self) -> dict:
        s = self.step_seconds * 1e3
        return {"median": float(np.median(s)), "p95": float(np.percentile(s, 95)), "max": float(s.max())}


def simulate_mpc(plant, controller, x0, steps: int, *, true_plant=None, substeps: int = 20,
                 noise: float = 0.0, seed=None, keep_records: bool = False) -> MPCRun:
    """Run ``controller`` on the plant for ``steps`` samples from ``x0``."""
    from idmpc.nmpc.discretize import rk4_function

    s = controller.settings
    true_plant = true_plant or plant
    F = rk4_function(true_plant, s.Ts, substeps)
    rng = np.random.default_rng(seed)
    x = np.asarray(x0, dtype=float).copy()
    xs, us, ts, recs = [x.copy()], [], [], []
    state = controller.initial_state(x)
    cost, u_prev, viol = 0.0, np.zeros(plant.m), 0.0
    lo, hi = plant.u_bounds
    du = None if s.du_bounds is None else np.asarray(s.du_bounds, float)
    for k in range(steps):
        meas = x + noise * rng.standard_normal(x.size) if noise else x
        u, state, rec = controller.step(state, meas)
        ts.append(rec.total_seconds)
        if keep_records:
            recs.append(rec)
        viol = max(viol, float(np.max(np.maximum(u - hi, lo - u))))
        if du is not None and k:
            viol = max(viol, float(np.max(np.abs(u - u_prev) - du)))
        cost += stage_cost(s, plant, x, u, u_prev, k * s.Ts)
        x = np.asarray(F(x, u)).ravel()
        if not np.all(np.isfinite(x)):
            raise DivergenceError(f"the plant state became non-finite at step {k}")
        xs.append(x.copy())
        us.append(u.copy())
        u_prev = u
    return MPCRun(np.arange(steps + 1) * s.Ts, np.array(xs), np.array(us), np.array(ts), cost,
                  controller.stats.get("qp_failures", 0), max(viol, 0.0), recs)
