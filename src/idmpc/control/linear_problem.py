"""The linear MPC of a design's application as the one MPC problem every engine reads
(:class:`~idmpc.nmpc.problem.MPCProblem`), and the (lower, upper) pairs of its bounds."""

from __future__ import annotations

import numpy as np

from idmpc.control.prediction import PredictionModel
from idmpc.errors import InputError
from idmpc.nmpc.problem import MPCProblem

__all__ = ["bound_pair", "linear_problem"]


def bound_pair(value, name: str) -> tuple[float, float]:
    """(lower, upper) of one bound setting (±inf where absent), checked.

    Parameters
    ----------
    value : sequence of two numbers or None
        The setting.
    name : str
        Its name in error messages.

    Returns
    -------
    tuple of float
    """
    if value is None:
        return (-np.inf, np.inf)
    try:
        vals = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{name} must be (lower, upper), two numbers, got {value!r}", field=name) from None
    if len(vals) != 2:
        raise InputError(f"{name} must be (lower, upper), two numbers, got {len(vals)}: {value!r}",
                         field=name)
    lo, hi = vals
    if np.isnan(lo) or np.isnan(hi) or lo > hi:
        raise InputError(f"{name} must be (lower, upper) with lower ≤ upper, got {value}", field=name)
    return (lo, hi)


def linear_problem(pm: PredictionModel, settings, Ts: float = 1.0):
    """The linear MPC as an :class:`~idmpc.nmpc.problem.MPCProblem` (the problem object
    the nonlinear engines read): states s of the prediction model, one input, the output
    y = C s (+ d̂ per sample) tracked with weight 1, R = λ_u, R_Δ = λ_Δ, P = 0; the soft
    output bounds as a row on C s with the exact penalty ρ(ε + ε²) (their sides move by
    −d̂ each sample).

    Parameters
    ----------
    pm : PredictionModel
        The prediction form of the model.
    settings : MPCSettings
        Horizon, weights, bounds.
    Ts : float
        Sampling period [s].

    Returns
    -------
    MPCProblem
    """
    s, n = settings, pm.n_states
    ulo, uhi = bound_pair(s.u_bounds, "u_bounds")
    dlo, dhi = bound_pair(s.du_bounds, "du_bounds")
    ylo, yhi = bound_pair(s.y_bounds, "y_bounds")
    rate = bool(np.isfinite(dlo) or np.isfinite(dhi))
    C = np.asarray(pm.C, float).reshape(1, n)
    rows = ((C, np.zeros((1, 1)), np.array([ylo]), np.array([yhi]))
            if np.isfinite(ylo) or np.isfinite(yhi) else None)
    return MPCProblem(
        n=n, m=1, horizon=int(s.horizon), Ts=float(Ts), Q=np.zeros((n, n)),
        R=np.array([[s.input_weight]]), R_rate=np.array([[s.rate_weight]]), P=np.zeros((n, n)),
        target=np.zeros(n), wrap=(), u_lower=np.array([ulo]), u_upper=np.array([uhi]),
        du_lower=np.array([dlo]) if rate else None, du_upper=np.array([dhi]) if rate else None,
        x_lower=None, x_upper=None, state_bounds="exact", state_bound_weight=float(s.soft_penalty),
        constraints=rows, terminal_lower=None, terminal_upper=None, x_scale=np.ones(n),
        u_scale=np.ones(1), output_weight2=np.ones(1), output_reference=None, output_matrix=C)
