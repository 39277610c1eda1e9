"""What an MPC controller carries between samples and reports for each: the state of the
successive-linearization controllers (:class:`SLMPCState`) and one sample's record
(:class:`StepRecord`) and a closed loop's (:class:`MPCRun`), shared by every engine."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.status import Status

__all__ = ["PLAN_BOUND", "MPCRun", "SLMPCState", "StepRecord", "plan_fault", "rolled_out"]

#: A plan is usable only where every predicted state satisfies |x_i| ≤ PLAN_BOUND · x_scale_i
#: (and is finite): beyond it the prediction has left the region the model describes (a
#: linearization at a wild measurement can give an exact QP solution predicting 1e60 K,
#: and NaN from the sample after). The same bound as the simulation's divergence bound.
PLAN_BOUND = 1e6


def plan_fault(x_plan, u_plan, x_scale) -> str:
    """Why a solved step's plan cannot be used ("" when it can): non-finite, or a
    predicted state beyond ``PLAN_BOUND`` times its scale. Every engine applies it (the
    compiled one in its own code), so "solved" means a finite plan in the model's region.

    Parameters
    ----------
    x_plan : ndarray, shape (T+1, n)
        Predicted states.
    u_plan : ndarray, shape (T, m)
        Planned inputs.
    x_scale : array_like, shape (n,)
        The states' typical magnitudes (``plant.x_scale``).

    Returns
    -------
    str
        "" or the reason, naming the stage and the state.
    """
    X, U = np.asarray(x_plan, float), np.asarray(u_plan, float)
    if not np.all(np.isfinite(U)):
        k = int(np.flatnonzero(~np.all(np.isfinite(U), axis=1))[0])
        return f"the planned input at stage {k} is not finite"
    ratio = np.abs(X) / np.asarray(x_scale, float)
    bad = ~(ratio <= PLAN_BOUND)
    if np.any(bad):
        k, i = (int(v[0]) for v in np.nonzero(bad))
        return (f"the plan predicts x[{i}] = {X[k, i]:.3g} at stage {k}, beyond {PLAN_BOUND:g} × its "
                "scale: the prediction has left the model's region")
    return ""


@dataclass(frozen=True, eq=False)
class SLMPCState:
    """What the controller carries from one sample to the next (explicit, not hidden).

    Attributes
    ----------
    x_plan : ndarray, shape (T+1, n)
        The predicted states.
    u_plan : ndarray, shape (T, m)
        The planned inputs.
    u_prev : ndarray, shape (m,)
        The last applied input.
    z, dual : ndarray, optional
        The OSQP engine's last primal and dual solution (its warm start).
    k : int
        Samples so far.
    working_set : tuple, optional
        The compiled engine's active bounds (Wb, Wr) (its warm start).
    """

    x_plan: np.ndarray   # (T+1, n) predicted states
    u_plan: np.ndarray   # (T, m) planned inputs
    u_prev: np.ndarray   # (m,) last applied input
    z: np.ndarray | None = None
    dual: np.ndarray | None = None
    k: int = 0
    working_set: tuple | None = None   # the compiled engine's active bounds (Wb, Wr)


@dataclass(frozen=True)
class StepRecord:
    """One sample of the MPC: status, effort and the prediction.

    ``status`` is a :class:`~idmpc.status.Status` (the engine's own words, an exception's
    text or IPOPT's return status, are in ``detail``).

    Attributes
    ----------
    status : Status
        The step's outcome.
    iterations : int
        SQP iterations.
    qp_iterations : int
        The QP solver's iterations, summed.
    linearize_seconds, solve_seconds, total_seconds : float
        Wall time [s] (linearize_seconds is NaN on the compiled engine, where it is fused).
    fallback : bool
        The QP failed and the shifted previous plan was applied.
    x_plan : ndarray, shape (T+1, n)
    u_plan : ndarray, shape (T, m)
        The plan.
    softened : bool
        Hard state bounds admitted no input and their soft version was solved.
    relinearized : bool
        The LTI plan strayed beyond lti_tolerance and was solved again along the trajectory.
    detail : str
        The engine's own words.
    """

    status: Status
    iterations: int
    qp_iterations: int
    linearize_seconds: float   # NaN on the compiled engine (fused into solve_seconds)
    solve_seconds: float
    total_seconds: float
    fallback: bool
    x_plan: np.ndarray = field(repr=False)
    u_plan: np.ndarray = field(repr=False)
    # hard state bounds admitted no solution from this state: the step solved their soft
    # version (the exact penalty) instead
    softened: bool = False
    # the LTI plan left lti_tolerance of the nonlinear model: solved again along the trajectory
    relinearized: bool = False
    detail: str = ""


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
    x_hat : ndarray, shape (K, n), or None
        The estimates the controller acted on (output feedback; None with the state
        measured): x_hat[k] is x̂_{k|k}, for the true x[k].
    softened : int
        Samples at which hard state bounds admitted no input from the measured state and the
        step solved their soft version instead (the state may then leave them).
    error : Exception or None
        What stopped the loop before its last sample (``simulate_mpc(...,
        on_failure="return")``), else None.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    step_seconds: np.ndarray
    closed_loop_cost: float
    qp_failures: int
    max_constraint_violation: float
    records: list = field(repr=False, default_factory=list)
    status: Status = Status.COMPLETED   # or INTERRUPTED, DIVERGED, SOLVER_FAILURE
    reason: str = ""
    fallbacks: int = 0            # recovered QP failures (a valid shifted plan was applied)
    x_hat: np.ndarray | None = None
    estimate_seconds: np.ndarray | None = None   # the estimator's update per sample
    d_hat: np.ndarray | None = None     # (K, m) input-disturbance estimates (offset-free runs)
    error: Exception | None = field(default=None, repr=False)   # what stopped the loop early
    softened: int = 0             # samples whose hard state bounds admitted no input: solved soft

    def estimate_ms(self) -> dict | None:
        """Median, 95th percentile and max of the estimator's update [ms] (None without one)."""
        if self.estimate_seconds is None or self.estimate_seconds.size == 0:
            return None
        s = self.estimate_seconds * 1e3
        return {"median": float(np.median(s)), "p95": float(np.percentile(s, 95)), "max": float(s.max())}

    def estimation_rmse(self) -> np.ndarray | None:
        """Root mean square of x̂_{k|k} − x_k per state (None with the state measured)."""
        if self.x_hat is None or self.x_hat.shape[0] == 0:
            return None
        e = self.x_hat - self.x[: self.x_hat.shape[0]]
        return np.sqrt(np.mean(e**2, axis=0))

    def steady_state_offset(self, target, wrap=(), fraction: float = 0.1) -> np.ndarray:
        """max |x_i − target_i| per state over the last ``fraction`` of the run (angles in
        ``wrap`` wrapped to (−π, π]): the offset a constant disturbance or model error left."""
        x = self.x[-max(round(fraction * self.x.shape[0]), 1):]
        e = x - np.asarray(target, dtype=float)
        for i in wrap:
            e[:, i] = (e[:, i] + np.pi) % (2.0 * np.pi) - np.pi
        return np.max(np.abs(e), axis=0)

    def step_ms(self) -> dict:
        s = self.step_seconds * 1e3
        if s.size == 0:
            return {"median": None, "p95": None, "max": None}
        return {"median": float(np.median(s)), "p95": float(np.percentile(s, 95)), "max": float(s.max())}


def rolled_out(lin, xbar, ubar, x_scale) -> np.ndarray:
    """The fallback plan's states rolled out again from its first (the measured state) under
    its inputs, stage by stage through the discretized model ``lin`` (a Linearizer), as the
    compiled step does: a plan which just failed is not linearized again. The shifted states
    come back unchanged when the rollout leaves the plan bound (PLAN_BOUND)."""
    X = np.array(xbar, dtype=float)
    with np.errstate(all="ignore"):
        for k in range(ubar.shape[0]):
            A, B, c = lin(X[k:k + 1], ubar[k:k + 1])
            X[k + 1] = A[0] @ X[k] + B[0] @ ubar[k] + c[0]
            if not np.all(np.abs(X[k + 1]) <= PLAN_BOUND * np.asarray(x_scale, dtype=float)):
                return xbar
    return X
