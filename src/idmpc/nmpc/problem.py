"""The MPC problem in one place: what every engine and the simulator read.

:func:`mpc_problem` turns a plant and :class:`~idmpc.nmpc.NMPCSettings` into an
:class:`MPCProblem`: the stage cost as matrices (Q, R, the rate weight R_Δ), the terminal
weight P, the target with its wrapped angles, the input, rate and state bounds with the
state bounds' kind, general constraints, terminal bounds and the variable scales. The
compiled engine, the OSQP engine, the IPOPT reference and the closed-loop simulator's
cost all take their numbers from it, so a change to the cost or the bounds is made here
once. The linear MPC of the design applications builds the same object
(:func:`idmpc.control.linear_problem`) and solves its stage form (:func:`linear_stage`)
on the same compiled solvers; :func:`stage_rows` gives every engine with a row format
the constraints in one order.

The cost, per stage k < T and at T (e = x − x_ref with angles wrapped, y the output
map — the plant's, or ``output_matrix`` for a linear model):

    eᵀ Q e + 2 eᵀ S u + uᵀ R u + Δuᵀ R_Δ Δu + Σ_j w_y,j² (y_j − y_ref,j)²,
    e_Tᵀ P e_T + (output term)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc.errors import InputError
from idmpc.nmpc.settings import check_sizes, terminal_weight, weight_matrix, wrap_angle
from idmpc.qp.stage import StageLQ, StageRows

__all__ = ["MPCProblem", "linear_stage", "mpc_problem", "output_reference_rows", "stage_rows"]


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """The MPC problem (built by :func:`mpc_problem` for a plant, by
    :func:`idmpc.control.linear_problem` for a linear model; read by every engine).

    Attributes
    ----------
    n, m, horizon : int
        States, inputs, horizon T.
    Ts : float
        Sample time [s].
    Q : (n, n), R : (m, m), R_rate : (m, m), P : (n, n)
        Stage state, input and input-rate weights and the terminal weight (symmetric,
        positive semidefinite; R + R_rate positive definite).
    S : (n, m)
        Cross weight: the stage cost has 2 eᵀ S u ([[Q, S], [Sᵀ, R]] positive
        semidefinite); zeros when absent.
    target : (n,)
        x_ref. ``wrap``: the state indices that are angles.
    u_lower, u_upper : (m,)
        Input bounds (±inf where absent).
    du_lower, du_upper : (m,) or None
        Rate bounds du_lower ≤ u_k − u_{k−1} ≤ du_upper (None: no rate bound).
    x_lower, x_upper : (n,) or None
        State bounds on stages 1…T (±inf where absent); ``state_bounds``: "hard",
        "exact" or "quadratic" (their kind, see NMPCSettings), ``state_bound_weight`` ρ.
    constraints : (C, D, lower, upper) or None
        lower ≤ C x_k + D u_k ≤ upper on stages 0…T−1, rows without D on the predicted
        states 1…T; of the state bounds' kind (soft: ρ per unit of the row).
    terminal_lower, terminal_upper : (n,) or None
        Bounds on x_T, of the state bounds' kind.
    x_scale, u_scale : (n,), (m,)
        Typical magnitudes (the QP's scaling, the soft bounds' units, the trust region).
    output_weight2 : (ny,) or None
        Squared output weights, with ``output_reference`` t ↦ y_ref(t) (None: the
        references are given per sample, as the linear MPC's preview).
    output_matrix : (ny, n) or None
        A linear output map y = C x (linear models); None: the plant's output function,
        linearized along the trajectory.
    output_lower, output_upper : (ny,) or None
        Bounds on the plant's outputs on stages 1…T (±inf where absent), of the state
        bounds' kind; the QP engines hold them through the outputs linearized along the
        plan (:meth:`output_rows`).
    output_reads_input : bool
        The plant's outputs read the input, y_k = h(x_k, u_k): their cost and bounds are
        on the stages with an input, 0…T−1 (as a general row with an input term), and the
        engines linearize h in u too.
    """

    n: int
    m: int
    horizon: int
    Ts: float
    Q: np.ndarray
    R: np.ndarray
    R_rate: np.ndarray
    P: np.ndarray
    target: np.ndarray
    wrap: tuple
    u_lower: np.ndarray
    u_upper: np.ndarray
    du_lower: np.ndarray | None
    du_upper: np.ndarray | None
    x_lower: np.ndarray | None
    x_upper: np.ndarray | None
    state_bounds: str
    state_bound_weight: float
    constraints: tuple | None
    terminal_lower: np.ndarray | None
    terminal_upper: np.ndarray | None
    x_scale: np.ndarray
    u_scale: np.ndarray
    output_weight2: np.ndarray | None
    output_reference: object | None
    output_matrix: np.ndarray | None = None
    S: np.ndarray | None = None
    output_lower: np.ndarray | None = None
    output_upper: np.ndarray | None = None
    output_reads_input: bool = False

    def __post_init__(self):
        if self.S is None:
            object.__setattr__(self, "S", np.zeros((self.n, self.m)))

    @property
    def has_cross(self) -> bool:
        """Whether the stage cost has a cross term 2 eᵀ S u."""
        return bool(np.any(self.S != 0))

    @property
    def couples_stage(self) -> bool:
        """Whether a stage's cost couples x_k and u_k: a cross weight S, or an output cost
        on outputs that read the input (its Gauss–Newton term 2 Jᵀ W D)."""
        return self.has_cross or (self.output_reads_input and self.output_weight2 is not None)

    @property
    def bounded_states(self) -> np.ndarray:
        """Indices of the states with a finite bound."""
        return _finite_sides(self.x_lower, self.x_upper)

    def general_rows(self) -> list:
        """The general constraints and terminal bounds as rows (stage k, coefficients on
        x_k (n,), on u_k (m,), lower, upper, unit of a violation), stage by stage: each
        row of ``constraints`` on stages 0…T−1 (1…T without an input term) and each
        bounded state of x_T. The engines without a stage-wise row format (OSQP, IPOPT)
        read them from here.

        Returns
        -------
        list of tuple
            (k, cx, cu, lower, upper, unit) per row.
        """
        out = []
        if self.constraints is not None:
            C, D, lo, hi = self.constraints
            on_u = np.any(D != 0, axis=1)
            for k in range(self.horizon + 1):
                for l in range(C.shape[0]):
                    if (k < self.horizon) if on_u[l] else (k > 0):   # no u_T; x_0 is measured
                        out.append((k, C[l], D[l], lo[l], hi[l], 1.0))
        if self.terminal_lower is not None:
            for i in range(self.n):
                if np.isfinite(self.terminal_lower[i]) or np.isfinite(self.terminal_upper[i]):
                    e = np.zeros(self.n)
                    e[i] = 1.0
                    out.append((self.horizon, e, np.zeros(self.m), self.terminal_lower[i],
                                self.terminal_upper[i], float(self.x_scale[i])))
        return out

    @property
    def bounded_outputs(self) -> np.ndarray:
        """Indices of the outputs with a finite bound."""
        return _finite_sides(self.output_lower, self.output_upper)

    @property
    def output_bound_stages(self) -> range:
        """The stages of the output bounds: 1…T (x_0 is measured), or 0…T−1 for outputs
        that read the input (u_T does not exist)."""
        T = self.horizon
        return range(0, T) if self.output_reads_input else range(1, T + 1)

    @property
    def output_cost_stages(self) -> range:
        """The stages of the output cost: 0…T, or 0…T−1 for outputs that read the input."""
        return range(0, self.horizon + (0 if self.output_reads_input else 1))

    def output_rows(self) -> list:
        """The output bounds as rows (stage k, output index, lower, upper) on
        :attr:`output_bound_stages`; each engine evaluates or linearizes y_k = h(x_k, u_k)
        for them.

        Returns
        -------
        list of tuple
            (k, output index, lower, upper) per row.
        """
        return [(k, int(a), float(self.output_lower[a]), float(self.output_upper[a]))
                for k in self.output_bound_stages for a in self.bounded_outputs]

    @property
    def needs_rows(self) -> bool:
        """Whether constraints beyond input boxes, rates and a quadratic state penalty are
        present (state rows that couple the stages: the compiled engine's interior point)."""
        return (self.constraints is not None or self.terminal_lower is not None
                or self.bounded_outputs.size > 0
                or (self.x_lower is not None and self.state_bounds != "quadratic"))

    @property
    def has_rate(self) -> bool:
        """Whether the previous input enters the problem (a rate weight or rate bound)."""
        return bool(np.any(self.R_rate != 0)) or self.du_lower is not None

    def references(self, xbar: np.ndarray) -> np.ndarray:
        """x_ref per stage of a trajectory xbar (T+1, n), angles wrapped to the copy of
        the target nearest to xbar.

        Parameters
        ----------
        xbar : ndarray, shape (T+1, n)
            The trajectory.

        Returns
        -------
        ndarray, shape (T+1, n)
        """
        ref = np.tile(self.target, (xbar.shape[0], 1))
        for i in self.wrap:
            ref[:, i] = xbar[:, i] - wrap_angle(xbar[:, i] - self.target[i])
        return ref

    def stage_cost(self, plant, x, u, u_prev, t) -> float:
        """The stage cost at (x, u) with the previous input u_prev at time t [s].

        Parameters
        ----------
        plant : Plant
            The plant (its outputs, for an output weight).
        x : array_like, shape (n,)
            The state.
        u : array_like, shape (m,)
            The input.
        u_prev : array_like, shape (m,)
            The previous input.
        t : float
            Time [s] (the output reference's).

        Returns
        -------
        float
        """
        e = np.asarray(x, float) - self.target
        for i in self.wrap:
            e[i] = wrap_angle(e[i])
        u = np.asarray(u, float)
        du = u - np.asarray(u_prev, float)
        c = float(e @ self.Q @ e + 2.0 * e @ self.S @ u + u @ self.R @ u + du @ self.R_rate @ du)
        if self.output_weight2 is not None:
            y = np.asarray(plant.h(np.asarray(x, float), u), float).ravel()
            c += float(np.sum(self.output_weight2 * (y - self.output_reference(t)) ** 2))
        return c


def beyond_condensed(settings) -> list[str]:
    """What a plant's MPC settings hold beyond the condensed, input-bounded QP of one SQP
    iteration along the trajectory with RK4 (the problem automatic differentiation through
    the closed loop and the excitation MPC cover): empty when nothing is."""
    s = settings
    why = []
    if s.output_weight is not None:
        why.append("an output cost")
    if s.rate_weight is not None and np.any(np.asarray(s.rate_weight, float) != 0):
        why.append("a rate weight")
    if s.du_bounds is not None:
        why.append("rate bounds")
    if s.x_bounds is not None or s.constraints is not None or s.terminal_bounds is not None \
            or getattr(s, "output_bounds", None) is not None:
        why.append("state, output or general constraints")
    if s.iterations != 1:
        why.append(f"{s.iterations} SQP iterations per sample")
    if s.linearization != "trajectory" or s.discretization != "rk4":
        why.append(f"linearization {s.linearization!r} / discretization {s.discretization!r}")
    return why


def _finite_sides(lower, upper) -> np.ndarray:
    """Indices where a (lower, upper) pair of bound vectors has a finite side."""
    if lower is None:
        return np.zeros(0, dtype=int)
    return np.nonzero(np.isfinite(lower) | np.isfinite(upper))[0]


def mpc_problem(plant, settings, lin=None) -> MPCProblem:
    """The MPC problem of ``settings`` for ``plant`` (sizes checked by ``check_sizes``).

    ``lin``: a :class:`~idmpc.nmpc.discretize.Linearizer` to reuse for the DARE terminal
    weight (one is built otherwise).

    Parameters
    ----------
    plant : Plant
    settings : NMPCSettings
    lin : Linearizer, optional
        Reused for the DARE terminal weight.

    Returns
    -------
    MPCProblem
        The problem every engine reads.
    """
    s = settings
    check_sizes(plant, s)
    if any(s.delay):
        raise InputError(f"delay: this engine's problem has no input delay (delay = {list(s.delay)}); build "
                         "the controller with make_controller, which compensates the delay around the engine "
                         "(idmpc.nmpc.delay.DelayCompensatedMPC)", field="delay")
    n, m = plant.n, plant.m
    Q = weight_matrix(s.Q, s.state_weight, n)
    R = weight_matrix(s.R, s.input_weight, m)
    R_rate = weight_matrix(None, s.rate_weight, m)
    S = np.zeros((n, m)) if s.S is None else np.asarray(s.S, float)
    if np.any(S != 0):
        # the stage cost must be convex in (e, u): the joint matrix PSD
        J = np.block([[Q, S], [S.T, R]])
        lo = float(np.linalg.eigvalsh(J).min())
        if lo < -1e-10 * max(1.0, float(np.max(np.abs(J)))):
            raise InputError(f"S: [[Q, S], [Sᵀ, R]] must be positive semidefinite (smallest eigenvalue "
                             f"{lo:.3g}); the stage cost is not convex otherwise", field="S")
    P = terminal_weight(plant, s, lin, Q=Q, R=R + R_rate, S=S)
    lo_u, hi_u = (np.asarray(b, float).reshape(-1) for b in plant.u_bounds)
    u_scale = np.maximum(np.abs(np.where(np.isfinite(hi_u), hi_u, 1.0)), 1e-9)
    x_lo = x_hi = None
    if s.x_bounds is not None:
        x_lo, x_hi = (np.asarray(b, float).reshape(-1) for b in s.x_bounds)
    ow2 = None if s.output_weight is None else np.asarray(s.output_weight, float) ** 2
    return MPCProblem(n=n, m=m, horizon=int(s.horizon), Ts=float(s.Ts), Q=Q, R=R, R_rate=R_rate, P=P,
                      target=np.asarray(s.target, float), wrap=tuple(s.wrap), u_lower=lo_u, u_upper=hi_u,
                      du_lower=None if s.du_bounds is None else s.du_bounds[0],
                      du_upper=None if s.du_bounds is None else s.du_bounds[1],
                      x_lower=x_lo, x_upper=x_hi, state_bounds=s.state_bound_penalty,
                      state_bound_weight=float(s.state_bound_weight), constraints=s.constraints,
                      terminal_lower=None if s.terminal_bounds is None else s.terminal_bounds[0],
                      terminal_upper=None if s.terminal_bounds is None else s.terminal_bounds[1],
                      x_scale=np.asarray(plant.x_scale, float), u_scale=u_scale,
                      output_weight2=ow2, output_reference=s.output_reference, S=S,
                      output_lower=None if s.output_bounds is None else s.output_bounds[0],
                      output_upper=None if s.output_bounds is None else s.output_bounds[1],
                      output_reads_input=plant.output_reads_input)


def stage_rows(problem: MPCProblem, nx: int):
    """The interior point's rows lg ≤ Gx x + Gu u ≤ ug per stage of ``problem``
    (:class:`~idmpc.qp.stage.StageRows`), or None when the active set holds every
    constraint (input boxes, rates, a quadratic state penalty).

    Rows, in this order: the input bounds and the rate bounds (u_k − u_{k−1}, with u_{k−1}
    the augmented state from index n) at stages 0…T−1; the bounded states at 1…T (x_0 is
    measured); the rows of ``constraints`` (0…T−1, rows without D on 1…T); one row per
    bounded output on its stages (1…T, or 0…T−1 where it reads the input; its
    coefficients and sides are the output linearized along each sample's plan: written
    by the engine; here the sides hold the bounds); the
    terminal bounds at T. A soft row's violation s, in units of its scale σ, costs
    ρ(s/σ + (s/σ)²) (``"exact"``; ρ s²/σ² for ``"quadratic"``), and a hard row's
    fallback (``soft_fb``) is the exact penalty.
    """
    pb = problem
    if not pb.needs_rows:
        return None
    n, m, T = pb.n, pb.m, pb.horizon
    bounded = pb.bounded_states
    rate = pb.du_lower is not None
    C, D, c_lo, c_hi = pb.constraints if pb.constraints is not None else (
        np.zeros((0, n)), np.zeros((0, m)), np.zeros(0), np.zeros(0))
    tb = [] if pb.terminal_lower is None else [
        i for i in range(n) if np.isfinite(pb.terminal_lower[i]) or np.isfinite(pb.terminal_upper[i])]
    ybound = pb.bounded_outputs
    nc = m * (2 if rate else 1) + len(bounded) + C.shape[0] + len(ybound) + len(tb)
    Gx, Gu = np.zeros((T + 1, nc, nx)), np.zeros((T + 1, nc, m))
    lg, ug = np.full((T + 1, nc), -np.inf), np.full((T + 1, nc), np.inf)
    rho1, rho2 = np.zeros((T + 1, nc)), np.zeros((T + 1, nc))
    soft, soft_fb = np.zeros((T + 1, nc), np.int64), np.zeros((T + 1, nc), np.int64)
    rho = pb.state_bound_weight
    linear = 0.0 if pb.state_bounds == "quadratic" else 1.0

    def kind(r, stages, scale):
        rho1[stages, r] = linear * rho / scale
        rho2[stages, r] = rho / scale**2
        soft_fb[stages, r] = 1
        soft[stages, r] = 0 if pb.state_bounds == "hard" else 1

    r = 0
    for j in range(m):
        Gu[:T, r, j] = 1.0
        lg[:T, r], ug[:T, r] = pb.u_lower[j], pb.u_upper[j]
        r += 1
    if rate:
        for j in range(m):
            Gu[:T, r, j], Gx[:T, r, n + j] = 1.0, -1.0
            lg[:T, r], ug[:T, r] = pb.du_lower[j], pb.du_upper[j]
            r += 1
    for i in bounded:
        Gx[1:, r, i] = 1.0
        lg[1:, r], ug[1:, r] = pb.x_lower[i], pb.x_upper[i]
        kind(r, slice(1, T + 1), pb.x_scale[i])
        r += 1
    for l in range(C.shape[0]):
        # a row with an input term on stages 0…T−1; on x alone, on the predicted 1…T
        stages = slice(0, T) if np.any(D[l] != 0) else slice(1, T + 1)
        Gx[stages, r, :n], Gu[stages, r] = C[l], D[l]
        lg[stages, r], ug[stages, r] = c_lo[l], c_hi[l]
        kind(r, stages, 1.0)
        r += 1
    ys = pb.output_bound_stages
    for a in ybound:
        stages = slice(ys.start, ys.stop)
        lg[stages, r], ug[stages, r] = pb.output_lower[a], pb.output_upper[a]
        kind(r, stages, 1.0)
        r += 1
    for i in tb:
        Gx[T, r, i] = 1.0
        lg[T, r], ug[T, r] = pb.terminal_lower[i], pb.terminal_upper[i]
        kind(r, slice(T, T + 1), pb.x_scale[i])
        r += 1
    return StageRows(Gx=Gx, Gu=Gu, lg=lg, ug=ug, soft=soft, soft_fb=soft_fb, rho1=rho1, rho2=rho2)


def linear_stage(problem: MPCProblem, A, B):
    """The stage form (:class:`~idmpc.qp.stage.StageLQ`) of ``problem`` for the linear
    model x⁺ = A x + B u with the output map ``problem.output_matrix``.

    With a rate weight or rate bound the state is augmented by the previous input,
    (x, u_{k−1}), as on the compiled nonlinear engine. The quadratic part, per stage
    (the stage form's ½ convention, hence the 2s): 2(Q + Cᵀ W C) on x, 2(R + R_Δ) on u,
    2R_Δ on u_{k−1} and −2R_Δ coupling the two; 2(P + Cᵀ W C) at T. The references
    enter the linear terms per sample: q_k = −2 (Q x_ref + Cᵀ W y_ref,k) on x and
    r_k = −2 Sᵀ x_ref; the cross weight couples x and u: 2S.
    """
    pb = problem
    n, m, T = pb.n, pb.m, pb.horizon
    A, B = np.asarray(A, float).reshape(n, n), np.asarray(B, float).reshape(n, m)
    aug = pb.has_rate
    nx = n + m if aug else n
    Ca = np.zeros((T, nx, nx))
    Ca[:, :n, :n] = A
    Ba = np.zeros((T, nx, m))
    Ba[:, :n] = B
    if aug:
        Ba[:, n:] = np.eye(m)
    out = np.zeros((n, n))
    if pb.output_matrix is not None:
        W = np.diag(pb.output_weight2 if pb.output_weight2 is not None else np.ones(len(pb.output_matrix)))
        out = pb.output_matrix.T @ W @ pb.output_matrix
    Q = np.zeros((T + 1, nx, nx))
    Q[:T, :n, :n] = 2.0 * (pb.Q + out)
    Q[T, :n, :n] = 2.0 * (pb.P + out)
    M = np.zeros((T, nx, m))
    M[:, :n, :] = 2.0 * pb.S
    R = np.tile(2.0 * (pb.R + pb.R_rate), (T, 1, 1))
    if aug:
        Q[:T, n:, n:] = 2.0 * pb.R_rate
        M[:, n:, :] = -2.0 * pb.R_rate
    lo, hi = np.tile(pb.u_lower, (T, 1)), np.tile(pb.u_upper, (T, 1))
    dlo = np.full(m, -np.inf) if pb.du_lower is None else np.asarray(pb.du_lower, float)
    dhi = np.full(m, np.inf) if pb.du_upper is None else np.asarray(pb.du_upper, float)
    return StageLQ(A=Ca, B=Ba, c=np.zeros((T, nx)), Q=Q, M=M, R=R, lo=lo, hi=hi, dlo=dlo, dhi=dhi,
                   iu=n if aug else -1, rows=stage_rows(pb, nx))


def output_reference_rows(reference, t, ny: int, vectorized: bool | None = None):
    """(y_ref at the times t, whether the reference took them at once).

    Parameters
    ----------
    reference : callable
        t ↦ y_ref(t) [output units]; it may accept an array of times.
    t : ndarray, shape (K,)
        Times [s].
    ny : int
        Outputs.
    vectorized : bool or None
        What an earlier call found (None: try one vectorized call; False: one call per
        time, ~1 µs each).

    Returns
    -------
    rows : ndarray, shape (K, ny)
    vectorized : bool
    """
    if vectorized is not False:
        try:
            Y = np.asarray(reference(t), dtype=float)
            if Y.shape == (t.size, ny):
                return Y, True
        except Exception:  # a scalar-only reference function
            pass
    rows = np.empty((t.size, ny))
    for j in range(t.size):
        rows[j] = reference(t[j])
    return rows, False
