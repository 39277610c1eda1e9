"""The settings of the nonlinear MPC, written once for every engine: weights, horizon,
bounds, terminal cost, linearization, discretization (:class:`NMPCSettings`), and the checks
and derived quantities every engine reads (sizes against a plant, the terminal weight, angle
wrapping). The problem they define is :func:`idmpc.nmpc.problem.mpc_problem`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, InputTypeError
from idmpc.nmpc.discretize import Linearizer
from idmpc.nmpc.setting_fields import (
    checked_matrix,
    choice,
    constraint_rows,
    cross_weight,
    delay_samples,
    interval,
    rate_bounds,
    solver_options,
    terminal_setting,
    vector,
    wrap_indices,
)

__all__ = ["NMPCSettings", "check_sizes", "terminal_weight", "weight_matrix", "wrap_angle"]


@dataclass(frozen=True, eq=False)
class NMPCSettings:
    """Settings of the nonlinear MPC (shared by SLMPC and the IPOPT reference).

    Parameters
    ----------
    Ts : float
        Sample time [s].
    horizon : int
        T ≥ 1.
    state_weight, input_weight, rate_weight : array_like
        Diagonals of W_x (n), W_u (m), W_Δ (m): weights on the residuals, not squared
        (the stage cost ‖W_x e‖² + ‖W_u u‖² + ‖W_Δ Δu‖²).
    target : array_like, shape (n,)
        x_ref (an equilibrium for the DARE terminal cost). Required.
    Q, R : array_like, optional
        The stage cost's matrices as other MPC tools take them, eᵀQe + uᵀRu: (n, n) and
        (m, m) symmetric positive semidefinite, or their diagonals. Each replaces the
        corresponding residual weight (give one of state_weight and Q, one of
        input_weight and R); R plus the rate weight must be positive definite.
    S : array_like (n, m), optional
        Cross weight of the stage cost, eᵀQe + 2 eᵀS u + uᵀRu (as MATLAB's and
        python-control's N); [[Q, S], [Sᵀ, R]] must be positive semidefinite. The DARE
        terminal weight includes it.
    wrap : tuple of int
        State indices that are angles: their error is wrapped to (−π, π].
    output_weight : array_like, optional
        Diagonal of W_y on the plant's output map y = h(x) (e.g. the arm's tip) on stages
        0…T, or y_k = h(x_k, u_k) on stages 0…T−1 for outputs that read the input (a motor's
        current; the Gauss–Newton term then couples x_k and u_k).
    output_reference : callable, optional
        t [s] ↦ y_ref(t) (time-varying reference along the horizon).
    terminal : {"dare", "stage", "none"} or array_like (n, n)
        Terminal cost (x_T − x_ref)ᵀ P (x_T − x_ref): P from the DARE at the target, the
        stage weight Q, none, or the matrix P given (symmetric positive semidefinite).
    du_bounds : array_like or (array_like, array_like), optional
        Rate bounds on Δu_k = u_k − u_{k−1}: half-widths d > 0 per input (|Δu| ≤ d), or a
        pair (lower, upper) per input with lower ≤ 0 ≤ upper (an input that may rise
        faster than it falls). Stored as the pair (lower, upper) of (m,) arrays; a single
        input's ``[-2.0, 3.0]`` is the pair.
    x_bounds : (array_like, array_like), optional
        State bounds (lower, upper), ±inf where absent, on stages 1…T (x_0 is measured):
        hard, or soft where a violation s (in units of the state's scale,
        ``plant.x_scale``) costs ρ(s² + s) (``state_bound_penalty = "exact"``) or ρ s²
        (``"quadratic"``).
    constraints : (C, D, lower, upper), optional
        General linear constraints lower ≤ C x_k + D u_k ≤ upper (C (r, n), D (r, m),
        ±inf where a side is absent) on stages 0…T−1 (rows without an input term on
        1…T: x_0 is measured); of the same kind as the state bounds (a soft row's
        violation costs ρ(s² + s) in the row's own units).
    terminal_bounds : (array_like, array_like), optional
        Bounds on x_T (a terminal set), ±inf where absent; of the same kind as the state
        bounds.
    output_bounds : (array_like, array_like), optional
        Bounds on the plant's outputs y = h(x) (``Plant.output``, e.g. the arm's tip) on the
        predicted states 1…T, or on y_k = h(x_k, u_k) on stages 0…T−1 for outputs that read
        the input (a current limit), ±inf where absent; of the same kind as the state bounds
        (a soft row's violation costs ρ(s² + s) in the output's units). The QP engines hold
        them through the outputs linearized along the plan (y ≈ h(x̄, ū) + ∂h/∂x (x − x̄)
        + ∂h/∂u (u − ū), exact where the plan has converged); IPOPT holds h itself.
    state_bound_weight : float
        Weight ρ of the state-bound slacks (and of the fallback of hard bounds).
    state_bound_penalty : {"exact", "hard", "quadratic"}
        "hard": the predicted states stay inside the bounds; where no input can keep
        them there from the measured state, that step solves the "exact" version
        instead and its record says ``softened``. "exact": ρ(s² + s) — the linear term
        makes the penalty exact (no violation where the bounds can be met and ρ exceeds
        their multipliers). "quadratic": ρ s² — smooth, violations of order 1/ρ where a
        bound is active. Every engine runs all three (the compiled one: "quadratic" on
        its active set, "hard" and "exact" on its interior point).
    discretization : {"rk4", "zoh"}
    substeps : int
        RK4 substeps per sample in the controller's model.
    linearization : {"trajectory", "lti"}
        Along the shifted trajectory (LTV) or once at (x_t, u_{t−1}) (the thesis).
    lti_tolerance : float
        With "lti": the largest deviation, in units of ``plant.x_scale``, of the LTI plan's
        states from the nonlinear rollout of its inputs (:mod:`idmpc.nmpc.lti`); a sample
        beyond it is solved again linearized along the trajectory, and the record says
        ``relinearized``. inf: never (the thesis's variant as it was).
    iterations : int
        QPs per sample (1: real-time iteration; > 1: SQP with a trust region).
    trust_region : float
        Bound on the ∞-norm of the scaled step of SQP iterations after the first (longer
        steps are shortened along their direction).
    eps : float
        OSQP tolerance.
    osqp : dict
        Further OSQP settings.
    jit : bool
        Compile the plant's linearization to C with the system compiler (CasADi JIT);
        falls back to interpretation, with a warning, when no compiler works.
    max_iter : int
        OSQP iteration cap per QP (a capped solve is a failure: the shifted plan is used).
    delay : int or tuple of int
        Input delays of the plant [samples]: its input j acts ``delay[j]`` samples after it
        is sent (one number: every input). :func:`~idmpc.nmpc.engines.make_controller`
        compensates them by prediction (:class:`~idmpc.nmpc.delay.DelayCompensatedMPC`).

    Examples
    --------
    >>> s = idmpc.NMPCSettings(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01],
    ...                        input_weight=[0.1], target=[np.pi, 0, 0, 0], wrap=(0,))
    >>> s.horizon, s.terminal
    (40, 'dare')
    """

    Ts: float
    horizon: int
    state_weight: np.ndarray | None = None
    input_weight: np.ndarray | None = None
    target: np.ndarray | None = None
    rate_weight: np.ndarray | None = None
    Q: np.ndarray | None = None
    R: np.ndarray | None = None
    S: np.ndarray | None = None
    wrap: tuple = ()
    output_weight: np.ndarray | None = None
    output_reference: object | None = None
    terminal: str = "dare"
    du_bounds: np.ndarray | None = None
    x_bounds: tuple | None = None
    constraints: tuple | None = None
    terminal_bounds: tuple | None = None
    output_bounds: tuple | None = None
    state_bound_weight: float = 1e3
    state_bound_penalty: str = "exact"
    discretization: str = "rk4"
    substeps: int = 2
    linearization: str = "trajectory"
    lti_tolerance: float = 0.05
    iterations: int = 1
    trust_region: float = 1.0
    eps: float = 1e-5
    max_iter: int = 4000
    # Checking termination every 5 iterations halves them here (pendulum, T = 40). OSQP's
    # own scaling stays on although idmpc scales the QP: without it ADMM was seen to stall
    # (50 000 iterations at eps 1e-7) on some first QPs of the pendulum.
    osqp: dict = field(default_factory=lambda: {"check_termination": 5})
    jit: bool = True
    delay: int | tuple = 0

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731  (frozen)
        for name in ("Ts", "eps", "trust_region", "state_bound_weight"):
            set_(name, _checks.positive(getattr(self, name), name))
        for name in ("horizon", "substeps", "iterations", "max_iter"):
            set_(name, _checks.integer(getattr(self, name), name, minimum=1))
        if self.du_bounds is not None:
            set_("du_bounds", rate_bounds(self.du_bounds))
        set_("osqp", solver_options(self.osqp, self.jit))
        for name in ("state_weight", "input_weight", "target", "rate_weight", "output_weight"):
            if getattr(self, name) is not None:
                set_(name, vector(getattr(self, name), name))
        for name in ("x_bounds", "terminal_bounds"):
            if getattr(self, name) is not None:
                set_(name, interval(getattr(self, name), name, "state"))
        if self.output_bounds is not None:
            set_("output_bounds", interval(self.output_bounds, "output_bounds", "output"))
        if self.constraints is not None:
            set_("constraints", constraint_rows(self.constraints))
        set_("wrap", wrap_indices(self.wrap))
        set_("delay", delay_samples(self.delay))
        if self.output_reference is not None and not callable(self.output_reference):
            raise InputTypeError("output_reference must be a function t [s] ↦ y_ref(t)",
                                 field="output_reference")
        choice(self.state_bound_penalty, "state_bound_penalty", ("hard", "exact", "quadratic"))
        if self.target is None:
            raise InputError("target is required (x_ref, one value per state)", field="target")
        for mat, res in (("Q", "state_weight"), ("R", "input_weight")):
            if (getattr(self, mat) is None) == (getattr(self, res) is None):
                which = "both" if getattr(self, mat) is not None else "neither"
                raise InputError(f"give one of {res} (residual weights, cost w²e²) and {mat} (the "
                                 f"cost's matrix), not {which}", field=mat)
        for name in ("Q", "R"):
            if getattr(self, name) is not None:
                set_(name, checked_matrix(getattr(self, name), name))
        if self.S is not None:
            set_("S", cross_weight(self.S))
        set_("terminal", terminal_setting(self.terminal))
        if not (isinstance(self.lti_tolerance, int | float) and self.lti_tolerance > 0):
            raise InputError("lti_tolerance must be > 0 (inf: never re-linearize), got "
                             f"{self.lti_tolerance!r}", field="lti_tolerance")
        choice(self.linearization, "linearization", ("trajectory", "lti"))
        choice(self.discretization, "discretization", ("rk4", "zoh"))

    @property
    def lti_checked(self) -> bool:
        """Whether the LTI variant's plan is checked against the nonlinear model each sample
        (``linearization = "lti"`` with a finite ``lti_tolerance``; :mod:`idmpc.nmpc.lti`)."""
        return self.linearization == "lti" and self.lti_tolerance < math.inf


def wrap_angle(a):
    """Angles (array or float) wrapped to [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def check_sizes(plant, settings) -> None:
    """Every per-state, per-input and per-output setting must fit the plant (one check for
    every engine)."""
    n, m = plant.n, plant.m
    s = settings
    ny = None
    if s.output_bounds is not None and plant.output is None:
        raise InputError(f"output_bounds: plant {plant.name!r} has no outputs (Plant.output)",
                         field="output_bounds")
    if (s.output_weight is not None or s.output_bounds is not None) and plant.output is not None:
        ny = plant.ny
    sizes = [("state_weight", n, "state"), ("input_weight", m, "input"), ("target", n, "state"),
             ("rate_weight", m, "input")]
    if s.du_bounds is not None and s.du_bounds[0].size != m:
        raise DimensionError(f"du_bounds must have {m} entries (one per input of plant {plant.name!r}), got "
                             f"{s.du_bounds[0].size}", field="du_bounds")
    if ny is not None:
        sizes.append(("output_weight", ny, "output"))
        if s.output_bounds is not None and s.output_bounds[0].size != ny:
            raise DimensionError(f"output_bounds must have {ny} lower and upper values (one per output of "
                                 f"plant {plant.name!r}), got {s.output_bounds[0].size}",
                                 field="output_bounds")
    if s.S is not None and s.S.shape != (n, m):
        raise DimensionError(f"S must be ({n}, {m}) (states × inputs of plant {plant.name!r}), got shape "
                             f"{s.S.shape}", field="S")
    for name, size, what in (("Q", n, "state"), ("R", m, "input"), ("terminal", n, "state")):
        v = getattr(s, name)
        if isinstance(v, np.ndarray) and v.shape[0] != size:
            shape = f"({size}, {size})" + ("" if name == "terminal" else f" or its diagonal ({size},)")
            raise DimensionError(f"{name} must be {shape} (one row per {what} of plant {plant.name!r}), "
                                 f"got shape {v.shape}", field=name)
    for name, size, what in sizes:
        v = getattr(s, name)
        if v is not None and v.size != size:
            raise DimensionError(f"{name} must have {size} entries (one per {what} of plant "
                                 f"{plant.name!r}), got {v.size}", field=name)
    if s.x_bounds is not None and s.x_bounds[0].size != n:
        raise DimensionError(f"x_bounds must have {n} lower and upper values (one per state of plant "
                             f"{plant.name!r}: {', '.join(plant.states)}), got {s.x_bounds[0].size}",
                             field="x_bounds")
    if s.terminal_bounds is not None and s.terminal_bounds[0].size != n:
        raise DimensionError(f"terminal_bounds must have {n} lower and upper values (one per state of "
                             f"plant {plant.name!r}), got {s.terminal_bounds[0].size}",
                             field="terminal_bounds")
    if s.constraints is not None and (s.constraints[0].shape[1] != n or s.constraints[1].shape[1] != m):
        raise DimensionError(f"constraints: C must have {n} columns (states) and D {m} (inputs) for plant "
                             f"{plant.name!r}, got {s.constraints[0].shape[1]} and "
                             f"{s.constraints[1].shape[1]}", field="constraints")
    if len(s.delay) not in (1, m):
        raise DimensionError(f"delay must be one number or {m} (one per input of plant {plant.name!r}), got "
                             f"{len(s.delay)}", field="delay")
    bad = [i for i in s.wrap if i >= n]
    if bad:
        raise InputError(f"wrap: state indices {bad} do not exist (plant {plant.name!r} has states "
                         f"0…{n - 1}: {', '.join(plant.states)})", field="wrap")
    if s.output_weight is not None and s.output_reference is None:
        raise InputError("output_weight needs an output_reference (the outputs' target)",
                         field="output_reference")
    if s.output_weight is not None and plant.output is None:
        raise InputError(f"output_weight: plant {plant.name!r} has no outputs", field="output_weight")


def terminal_weight(plant, settings, lin=None, *, Q=None, R=None, S=None) -> np.ndarray:
    """P of the terminal cost (x_T − x_ref)ᵀ P (x_T − x_ref) for ``settings.terminal``.

    A matrix: itself. "dare": the DARE solution of the controller's model linearized at
    the target (with its equilibrium input) for the stage weights Q, R (R with the rate
    weight) and the cross weight S, falling back to Q where the DARE has none; "stage": Q;
    "none": 0. Q, R and S default to the settings' (as
    :func:`idmpc.nmpc.problem.mpc_problem` builds them).
    """
    s = settings
    n, m = plant.n, plant.m
    if isinstance(s.terminal, np.ndarray):
        return s.terminal.copy()
    if Q is None or R is None:

        Q = weight_matrix(s.Q, s.state_weight, n)
        R = weight_matrix(s.R, s.input_weight, m) + weight_matrix(None, s.rate_weight, m)
    if S is None:
        S = np.zeros((n, m)) if s.S is None else s.S
    if s.terminal == "none":
        return np.zeros((n, n))
    if s.terminal == "stage":
        return Q.copy()
    from scipy.linalg import solve_discrete_are

    if lin is None:
        lin = Linearizer(plant, s.Ts, method=s.discretization, substeps=s.substeps, horizon=1, jit=False)
    ueq = plant.equilibrium_input(s.target)
    A, B, _ = lin(s.target[None, :], ueq[None, :])
    try:
        return solve_discrete_are(A[0], B[0], Q + 1e-9 * np.eye(n), R + 1e-9 * np.eye(m), s=S)
    except (np.linalg.LinAlgError, ValueError):
        return Q.copy()


def weight_matrix(matrix, weights, size: int) -> np.ndarray:
    """A weight matrix: the matrix given, else diag(weights²) (residual weights).

    Parameters
    ----------
    matrix : array_like or None
        A weight matrix (a vector: its diagonal).
    weights : array_like or None
        Residual weights w (the matrix is diag(w²)) when no matrix is given.
    size : int
        The size of the zero matrix when neither is given.

    Returns
    -------
    ndarray, shape (size, size)
    """
    if matrix is not None:
        M = np.asarray(matrix, float)
        return np.diag(M) if M.ndim == 1 else 0.5 * (M + M.T)
    if weights is None:
        return np.zeros((size, size))
    return np.diag(np.asarray(weights, float).reshape(-1) ** 2)
