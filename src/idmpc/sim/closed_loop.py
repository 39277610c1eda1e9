"""Closed-loop simulation of a true linear system with a controller.

    y_k = (G₀ u)_k + v_k,    u_k = controller(y_k, reference),

with v an explicit output disturbance sequence (e.g. H₀ e, computed once by
the caller) so that every simulation can share one realization. G₀ must be
strictly proper (u_k acts from y_{k+1} on).

Controllers that are linear (P, unconstrained MPC) are simulated exactly as one
LTI closed loop (no Python loop over time; stability is the spectral radius of
the closed-loop matrix). Constrained MPC runs a step loop with the OSQP solver;
a diverging loop is stopped and reported as unstable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.control.prediction import as_statespace
from idmpc.errors import InputError
from idmpc.models.statespace import simulate_statespace

__all__ = ["ClosedLoopResult", "closed_loop_matrices", "simulate_closed_loop"]

_DIVERGED = 1e8


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Trajectories of a closed-loop run.

    Attributes
    ----------
    y, u, r : ndarray, shape (N,)
        Output, input, reference.
    stable : bool
        False when the closed loop is unstable (linear path: spectral radius ≥ 1)
        or the run diverged (step path; the rest of y and u is then inf).
    path : str
        "linear" (exact LTI simulation), "kernel" (the compiled MPC loop) or "steps"
        (a Python loop over QP steps).
    spectral_radius : float or None
        Of the closed-loop matrix (linear path).
    qp_stats : dict
        The controller's QP counters for this run (step path).
    """

    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    stable: bool
    path: str
    spectral_radius: float | None = None
    qp_stats: dict = field(default_factory=dict)


def _plant(plant):
    A0, B0, C0, D0 = (np.asarray(m, dtype=float) for m in as_statespace(plant))
    if np.any(np.abs(D0) > 1e-14 * max(1.0, np.max(np.abs(C0)))):
        raise InputError("the true system must be strictly proper (nk ≥ 1): an algebraic loop otherwise")
    return A0, B0[:, 0], C0[0]


def closed_loop_matrices(plant, controller):
    """(A, B, C, D) of the LTI closed loop with inputs (v, ρ) and outputs (y, u).

    Parameters
    ----------
    plant : model
        The linear plant.
    controller : LinearMPC or PController
        An unconstrained controller (its LTI form).

    Returns
    -------
    tuple of ndarray
        (A, B, C, D).
    """
    A0, B0, C0 = _plant(plant)
    Ac, Bc, Cc, Dc = controller.linear_form()
    n, nm = A0.shape[0], Ac.shape[0]
    Dy = Dc[0, 0]
    Cc = Cc[0]
    A = np.zeros((n + nm, n + nm))
    A[:n, :n] = A0 + Dy * np.outer(B0, C0)
    A[:n, n:] = np.outer(B0, Cc)
    A[n:, :n] = np.outer(Bc[:, 0], C0)
    A[n:, n:] = Ac
    B = np.zeros((n + nm, 2))
    B[:n, 0], B[:n, 1] = Dy * B0, B0
    B[n:, 0], B[n:, 1] = Bc[:, 0], Bc[:, 1]
    C = np.zeros((2, n + nm))
    C[0, :n] = C0
    C[1, :n] = Dy * C0
    C[1, n:] = Cc
    D = np.array([[1.0, 0.0], [Dy, 1.0]])
    return A, B, C, D


def simulate_closed_loop(plant, controller, reference, disturbance=None) -> ClosedLoopResult:
    """Run ``controller`` (designed, e.g. ``MPCSettings(...).design(model)``) on ``plant``.

    Parameters
    ----------
    plant : idmpc model
        The true system (its G; its noise enters through ``disturbance``).
    controller : PController or LinearMPC
    reference : array_like, shape (N,)
        r_k; the MPC previews r_{k+1…k+T} (held at the end).
    disturbance : array_like, shape (N,), optional
        Output disturbance v_k (zero if omitted).

    Returns
    -------
    ClosedLoopResult
        Input, output, reference and the cost of the loop.
    """
    r = _checks.vector(reference, "reference", min_length=1)
    N = r.size
    v = np.zeros(N) if disturbance is None else _checks.vector(disturbance, "disturbance", length=N)
    if getattr(controller, "path", "feedback") == "feedback":
        A, B, C, D = closed_loop_matrices(plant, controller)
        rho = controller.reference_signal(r)
        radius = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
        out = simulate_statespace(A, B, C, D, np.column_stack([v, rho]))
        # ≤ 1 + 1e-9: a plant–model error mode of an integrator stays at exactly 1 (marginal)
        return ClosedLoopResult(out[:, 0], out[:, 1], r, radius < 1.0 + 1e-9, "linear", radius)
    A0, B0, C0 = _plant(plant)
    scale = _DIVERGED * (1.0 + np.max(np.abs(r)) + np.max(np.abs(v)))
    before = dict(controller.stats)
    if getattr(controller, "path", "") == "kernel":
        done = controller.run_compiled(A0, B0, C0, r, v, scale)
        if done is not None:
            y, u, stable = done
            stats = {key: controller.stats[key] - before.get(key, 0) for key in controller.stats}
            return ClosedLoopResult(y, u, r, stable, "kernel", None, stats)
    x = np.zeros(A0.shape[0])
    m = controller.initial_state()
    y = np.full(N, np.inf)
    u = np.full(N, np.inf)
    stable = True
    for k in range(N):
        yk = float(C0 @ x) + v[k]
        if not abs(yk) < scale:
            stable = False
            break
        uk, m, _ = controller.step(m, yk, controller.preview(r, k))
        y[k], u[k] = yk, uk
        x = A0 @ x + B0 * uk
    stats = {key: controller.stats[key] - before.get(key, 0) for key in controller.stats}
    return ClosedLoopResult(y, u, r, stable, "steps", None, stats)
