"""The nonlinear MPC problem in one place: what every engine and the simulator read.

:func:`mpc_problem` turns a plant and :class:`~idmpc.nmpc.NMPCSettings` into an
:class:`MPCProblem`: the stage cost as matrices (Q, R, the rate weight R_Δ), the terminal
weight P, the target with its wrapped angles, the input, rate and state bounds with the
state bounds' kind, and the variable scales. The compiled engine, the OSQP engine, the
IPOPT reference and the closed-loop simulator's cost all take their numbers from it, so
a change to the cost or the bounds is made here once.

The cost, per stage k < T and at T (e = x − x_ref with angles wrapped, y the plant's
output map):

    eᵀ Q e + uᵀ R u + Δuᵀ R_Δ Δu + Σ_j w_y,j² (y_j − y_ref,j)²,      e_Tᵀ P e_T + (output term)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MPCProblem", "mpc_problem"]


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """The nonlinear MPC problem (built by :func:`mpc_problem`; read by every engine).

    Attributes
    ----------
    n, m, horizon : int
        States, inputs, horizon T.
    Ts : float
        Sample time [s].
    Q : (n, n), R : (m, m), R_rate : (m, m), P : (n, n)
        Stage state, input and input-rate weights and the terminal weight (symmetric,
        positive semidefinite; R + R_rate positive definite).
    target : (n,)
        x_ref. ``wrap``: the state indices that are angles.
    u_lower, u_upper : (m,)
        Input bounds (±inf where absent). ``du``: |Δu| ≤ du per input, or None.
    x_lower, x_upper : (n,) or None
        State bounds on stages 1…T (±inf where absent); ``state_bounds``: "hard",
        "exact" or "quadratic" (their kind, see NMPCSettings), ``state_bound_weight`` ρ.
    constraints : (C, D, lower, upper) or None
        lower ≤ C x_k + D u_k ≤ upper on stages 0…T−1 (rows without D on 1…T−1), of the
        state bounds' kind (soft: ρ per unit of the row).
    terminal_lower, terminal_upper : (n,) or None
        Bounds on x_T, of the state bounds' kind.
    x_scale, u_scale : (n,), (m,)
        Typical magnitudes (the QP's scaling, the soft bounds' units, the trust region).
    output_weight2 : (ny,) or None
        Squared output weights, with ``output_reference`` t ↦ y_ref(t).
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
    du: np.ndarray | None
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

    @property
    def bounded_states(self) -> np.ndarray:
        """Indices of the states with a finite bound."""
        if self.x_lower is None:
            return np.zeros(0, dtype=int)
        return np.nonzero(np.isfinite(self.x_lower) | np.isfinite(self.x_upper))[0]

    def general_rows(self) -> list:
        """The general constraints and terminal bounds as rows (stage k, coefficients on
        x_k (n,), on u_k (m,), lower, upper, unit of a violation), stage by stage: each
        row of ``constraints`` on stages 0…T−1 (1…T−1 without an input term) and each
        bounded state of x_T. The engines without a stage-wise row format (OSQP, IPOPT)
        read them from here."""
        out = []
        if self.constraints is not None:
            C, D, lo, hi = self.constraints
            for k in range(self.horizon):
                for l in range(C.shape[0]):
                    if k == 0 and not np.any(D[l] != 0):
                        continue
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
    def needs_rows(self) -> bool:
        """Whether constraints beyond input boxes, rates and a quadratic state penalty are
        present (state rows that couple the stages: the compiled engine's interior point)."""
        return (self.constraints is not None or self.terminal_lower is not None
                or (self.x_lower is not None and self.state_bounds != "quadratic"))

    @property
    def has_rate(self) -> bool:
        """Whether the previous input enters the problem (a rate weight or rate bound)."""
        return bool(np.any(self.R_rate != 0)) or self.du is not None

    def references(self, xbar: np.ndarray) -> np.ndarray:
        """x_ref per stage of a trajectory xbar (T+1, n), angles wrapped to the copy of
        the target nearest to xbar."""
        from idmpc.nmpc.slmpc import wrap_angle

        ref = np.tile(self.target, (xbar.shape[0], 1))
        for i in self.wrap:
            ref[:, i] = xbar[:, i] - wrap_angle(xbar[:, i] - self.target[i])
        return ref

    def stage_cost(self, plant, x, u, u_prev, t) -> float:
        """The stage cost at (x, u) with the previous input u_prev at time t [s]."""
        from idmpc.nmpc.slmpc import wrap_angle

        e = np.asarray(x, float) - self.target
        for i in self.wrap:
            e[i] = wrap_angle(e[i])
        u = np.asarray(u, float)
        du = u - np.asarray(u_prev, float)
        c = float(e @ self.Q @ e + u @ self.R @ u + du @ self.R_rate @ du)
        if self.output_weight2 is not None:
            y = np.array([float(v) for v in plant.output(x, plant.parameters)])
            c += float(np.sum(self.output_weight2 * (y - self.output_reference(t)) ** 2))
        return c


def _weight(matrix, weights, size: int) -> np.ndarray:
    """A weight matrix: the matrix given, else diag(weights²) (residual weights)."""
    if matrix is not None:
        M = np.asarray(matrix, float)
        return np.diag(M) if M.ndim == 1 else 0.5 * (M + M.T)
    if weights is None:
        return np.zeros((size, size))
    return np.diag(np.asarray(weights, float).reshape(-1) ** 2)


def mpc_problem(plant, settings, lin=None) -> MPCProblem:
    """The MPC problem of ``settings`` for ``plant`` (sizes checked by ``check_sizes``).

    ``lin``: a :class:`~idmpc.nmpc.discretize.Linearizer` to reuse for the DARE terminal
    weight (one is built otherwise).
    """
    from idmpc.nmpc.slmpc import check_sizes, terminal_weight

    s = settings
    check_sizes(plant, s)
    n, m = plant.n, plant.m
    Q = _weight(s.Q, s.state_weight, n)
    R = _weight(s.R, s.input_weight, m)
    R_rate = _weight(None, s.rate_weight, m)
    P = terminal_weight(plant, s, lin, Q=Q, R=R + R_rate)
    lo_u, hi_u = (np.asarray(b, float).reshape(-1) for b in plant.u_bounds)
    u_scale = np.maximum(np.abs(np.where(np.isfinite(hi_u), hi_u, 1.0)), 1e-9)
    x_lo = x_hi = None
    if s.x_bounds is not None:
        x_lo, x_hi = (np.asarray(b, float).reshape(-1) for b in s.x_bounds)
    ow2 = None if s.output_weight is None else np.asarray(s.output_weight, float) ** 2
    return MPCProblem(n=n, m=m, horizon=int(s.horizon), Ts=float(s.Ts), Q=Q, R=R, R_rate=R_rate, P=P,
                      target=np.asarray(s.target, float), wrap=tuple(s.wrap), u_lower=lo_u, u_upper=hi_u,
                      du=None if s.du_bounds is None else np.asarray(s.du_bounds, float),
                      x_lower=x_lo, x_upper=x_hi, state_bounds=s.state_bound_penalty,
                      state_bound_weight=float(s.state_bound_weight), constraints=s.constraints,
                      terminal_lower=None if s.terminal_bounds is None else s.terminal_bounds[0],
                      terminal_upper=None if s.terminal_bounds is None else s.terminal_bounds[1],
                      x_scale=np.asarray(plant.x_scale, float), u_scale=u_scale,
                      output_weight2=ow2, output_reference=s.output_reference)
