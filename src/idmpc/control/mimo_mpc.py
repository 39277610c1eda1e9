"""Offset-free MPC for a multivariable state-space prediction model, with optional input,
rate and output bounds.

At each sample the controller estimates the model's state with its one-step predictor
(the innovations gain K; output error: the open-loop state) and an output disturbance
d̂ = y − C x̂ − D u_prev held constant over the horizon (which removes steady-state offset
under model error), predicts the outputs over ``horizon`` samples as an affine function
of the input moves ΔU, and minimizes

    Σ_{j=1}^{Hp} ‖r(t + j) − ŷ(t + j)‖²_Q + Σ_{j=0}^{Hu−1} ‖Δu(t + j)‖²_R

in closed form (Hu = Hp: every move is free). The first move is applied. This is the
application whose performance an identified model must keep, as in the SISO designs.

With bounds (in the model's deviation units) the same cost is minimized subject to

    u_lo ≤ u(t + j) ≤ u_hi,   |Δu(t + j)| ≤ du,   y_lo ≤ ŷ(t + j) ≤ y_hi

as a dense QP in ΔU solved by OSQP (polished: an exact active set), warm-started from the
shifted previous plan. The output bounds are the ones a disturbance can make infeasible:
a sample whose QP has no solution is solved again without them (input and rate bounds are
always feasible from a feasible u_prev) and counted in the state's ``relaxed``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, SolverError
from idmpc.models.innovations import InnovationsModel
from idmpc.qp.osqp_backend import OSQPSolver

__all__ = ["MIMOMPC", "MIMOMPCRule", "MIMOMPCState"]


@dataclass(frozen=True)
class MIMOMPCState:
    """The controller's memory: the predictor state and the last input.

    Attributes
    ----------
    x : ndarray, shape (n,)
    u : ndarray, shape (nu,)
    relaxed : int
        Samples so far whose output bounds had to be dropped (their QP was infeasible).
    """

    x: np.ndarray
    u: np.ndarray
    relaxed: int = 0


@dataclass(frozen=True)
class MIMOMPCRule:
    """How the application builds its MPC from a model (picklable: parallel V_app evaluations).

    Attributes
    ----------
    horizon : int
        Hp ≥ 1 [samples].
    output_weight : float or tuple of float
        Q's diagonal (one number: every output), ≥ 0 and not all zero.
    move_weight : float or tuple of float
        R's diagonal (weights of Δu), > 0: the QP stays definite.
    u_bounds, y_bounds : tuple of (lower, upper), optional
        Per input, per output [deviation units from the operating point]; ±inf where
        absent. The input bounds must contain 0 (the operating point).
    du_bounds : tuple of float, optional
        |Δu| per sample of each input, > 0.
    """

    horizon: int = 20
    output_weight: float | tuple = 1.0
    move_weight: float | tuple = 0.1
    u_bounds: tuple | None = None
    du_bounds: tuple | None = None
    y_bounds: tuple | None = None

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731  (frozen)
        set_("horizon", _checks.integer(self.horizon, "horizon", minimum=1))
        for name, strict in (("output_weight", False), ("move_weight", True)):
            w = _weights(getattr(self, name), name)
            if strict and np.any(w <= 0):
                raise InputError(f"{name} must be > 0 for every input (the move penalty keeps the QP "
                                 f"definite), got {w.tolist()}", field=name)
            if not strict and (np.any(w < 0) or not np.any(w > 0)):
                raise InputError(f"{name} must be ≥ 0 and not all zero, got {w.tolist()}", field=name)
            set_(name, float(w) if w.ndim == 0 else tuple(w.tolist()))
        # the controller's own bound checks, now: one channel per entry given
        count = lambda v: None if v is None else (len(v) if isinstance(v, list | tuple) else 1)  # noqa: E731
        nu, ny = count(self.u_bounds) or count(self.du_bounds) or 1, count(self.y_bounds) or 1
        b = _bounds(nu, ny, self.u_bounds, self.du_bounds, self.y_bounds)
        if b is not None:
            u_lo, u_hi, du, y_lo, y_hi = b
            pairs = lambda lo, hi: tuple(zip(lo.tolist(), hi.tolist(), strict=True))  # noqa: E731
            set_("u_bounds", None if self.u_bounds is None else pairs(u_lo, u_hi))
            set_("y_bounds", None if self.y_bounds is None else pairs(y_lo, y_hi))
            set_("du_bounds", None if self.du_bounds is None else tuple(du.tolist()))

    @property
    def weight(self):
        """The degradation's output weight: the MPC's own Q."""
        return self.output_weight

    def build(self, model: InnovationsModel) -> MIMOMPC:
        """The MPC on ``model``.

        Parameters
        ----------
        model : InnovationsModel
            The prediction model (and its Kalman gain, the observer).

        Returns
        -------
        MIMOMPC
            The controller, with its QP built once.
        """
        return MIMOMPC(model, self.horizon, self.output_weight, self.move_weight, u_bounds=self.u_bounds,
                       du_bounds=self.du_bounds, y_bounds=self.y_bounds)


def _weights(value, name: str, *, inf_ok: bool = False) -> np.ndarray:
    """A number or a 1-D array of numbers (finite unless ``inf_ok``), named in errors."""
    try:
        w = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or an array of numbers, got {value!r}",
                         field=name) from None
    if w.ndim > 1 or w.size == 0:
        raise DimensionError(f"{name} must be a number or one value per channel, got shape {w.shape}",
                             field=name)
    if np.any(np.isnan(w)) or (not inf_ok and not np.all(np.isfinite(w))):
        raise InputError(f"{name} must be finite, got {w.tolist()}", field=name)
    return w


class MIMOMPC:
    """Offset-free MPC of an :class:`InnovationsModel` (see the module docstring).

    Parameters
    ----------
    model : InnovationsModel
        The prediction model (an estimate).
    horizon : int
        Hp, the prediction (and move) horizon [samples].
    output_weight : array_like, shape (ny,)
        Q's diagonal.
    move_weight : array_like, shape (nu,)
        R's diagonal (weights of Δu).
    u_bounds : array_like, shape (nu, 2), optional
        (lower, upper) of each input [deviation units]; ±inf where absent.
    du_bounds : array_like, shape (nu,), optional
        |Δu| per sample of each input.
    y_bounds : array_like, shape (ny, 2), optional
        (lower, upper) of each predicted output.
    """

    def __init__(self, model: InnovationsModel, horizon: int, output_weight, move_weight, *,
                 u_bounds=None, du_bounds=None, y_bounds=None):
        if not isinstance(model, InnovationsModel):
            raise DimensionError(f"MIMOMPC takes an InnovationsModel, got {type(model).__name__}",
                                 field="model")
        self.model = model
        self.horizon = Hp = _checks.integer(horizon, "horizon", minimum=1)
        q = np.broadcast_to(np.asarray(output_weight, dtype=float), (model.ny,))
        r = np.broadcast_to(np.asarray(move_weight, dtype=float), (model.nu,))
        A, B, C, D = model.A, model.B, model.C, model.D
        n, nu, ny = model.order, model.nu, model.ny
        # ŷ(t+j) = C A^j x + Σ_{i<j} C A^{j−1−i} B u(t+i) + D u(t+j) + d̂, with u(t+i) = u_prev + Σ_{l≤i} Δu(l)
        Apow = [np.eye(n)]
        for _ in range(Hp):
            Apow.append(A @ Apow[-1])
        self._Fx = np.vstack([C @ Apow[j] for j in range(1, Hp + 1)])              # (Hp ny, n)
        G = np.zeros((Hp * ny, Hp * nu))            # effect of u(t+i), i = 0 … Hp−1, on ŷ(t+j)
        for j in range(1, Hp + 1):
            for i in range(j):
                G[(j - 1) * ny:j * ny, i * nu:(i + 1) * nu] = C @ Apow[j - 1 - i] @ B
            if j < Hp:
                G[(j - 1) * ny:j * ny, j * nu:(j + 1) * nu] += D
        S = np.kron(np.tril(np.ones((Hp, Hp))), np.eye(nu))                       # u = u_prev + S ΔU
        self._Phi = G @ S
        self._Fu = G @ np.kron(np.ones((Hp, 1)), np.eye(nu))                       # u_prev's effect
        Qb = np.kron(np.eye(Hp), np.diag(q))
        H = self._Phi.T @ Qb @ self._Phi + np.kron(np.eye(Hp), np.diag(r))
        self._gain = np.linalg.solve(H, self._Phi.T @ Qb)[:nu]                     # first move only
        self._K = model.K if model.K is not None else np.zeros((n, ny))
        self._S, self._Qb = S, Qb
        self.bounds = _bounds(nu, ny, u_bounds, du_bounds, y_bounds)
        self._qp = None if self.bounds is None else self._setup_qp(H)

    def _setup_qp(self, H):
        """The QP's rows [I (rates); S (inputs); Φ (outputs)] over ΔU and an OSQP solver."""
        Hp, nu = self.horizon, self.model.nu
        lo_u, hi_u, du, lo_y, hi_y = self.bounds
        rows = [sp.eye(Hp * nu), sp.csc_matrix(self._S), sp.csc_matrix(self._Phi)]
        A = sp.vstack(rows, format="csc")
        # the rows' bounds over the horizon, tiled once: a step shifts them by u_prev and ŷ_free
        l = np.concatenate([-np.tile(du, Hp), np.tile(lo_u, Hp), np.tile(lo_y, Hp)])
        u = np.concatenate([np.tile(du, Hp), np.tile(hi_u, Hp), np.tile(hi_y, Hp)])
        self._rows = (l, u)
        return OSQPSolver(sp.csc_matrix(H), np.zeros(Hp * nu), A, l, u, eps_abs=1e-10, eps_rel=1e-10,
                          polish=True)

    def _constrained_move(self, state, r, free):
        """The first move of the bounded QP (its output rows dropped when infeasible)."""
        Hp, nu = self.horizon, self.model.nu
        q = -self._Phi.T @ self._Qb @ (r - free)
        shift = np.concatenate([np.zeros(Hp * nu), np.tile(state.u, Hp), free])
        l, h = self._rows[0] - shift, self._rows[1] - shift
        self._qp.update(q=q, l=l, u=h)
        res = self._qp.solve()
        relaxed = 0
        if not res.status.ok:
            ny_rows = Hp * self.model.ny
            l[-ny_rows:], h[-ny_rows:] = -np.inf, np.inf
            self._qp.update(l=l, u=h)
            res = self._qp.solve()
            relaxed = 1
        if not res.status.ok or not np.all(np.isfinite(res.z)):
            raise SolverError(f"the MPC's QP is {res.status.value} even without its output bounds "
                              "(is u_prev within the input bounds?)", field="u_bounds")
        return res.z[:nu], relaxed

    def initial_state(self, u0=None) -> MIMOMPCState:
        """Memory at rest (x̂ = 0) with the last input ``u0`` (zero by default).

        Parameters
        ----------
        u0 : array_like, shape (nu,), optional
            The input applied before the first sample.

        Returns
        -------
        MIMOMPCState
            The predictor's state x̂ = 0 and the last input.
        """
        u = np.zeros(self.model.nu) if u0 is None else np.asarray(u0, dtype=float).reshape(-1)
        return MIMOMPCState(np.zeros(self.model.order), u)

    def step(self, state: MIMOMPCState, y, reference):
        """One sample: the input to apply and the next memory.

        Parameters
        ----------
        state : MIMOMPCState
        y : array_like, shape (ny,)
            The measured output at t.
        reference : array_like, shape (Hp, ny) or (ny,)
            r(t + 1) … r(t + Hp) (a constant set point may be given once).

        Returns
        -------
        u : ndarray, shape (nu,)
        state : MIMOMPCState
        record : None
            (the samples whose output bounds were dropped are counted in ``state.relaxed``)
        """
        m = self.model
        y = np.asarray(y, dtype=float).reshape(-1)
        r = np.broadcast_to(np.asarray(reference, dtype=float), (self.horizon, m.ny)).reshape(-1)
        d_hat = y - m.C @ state.x - m.D @ state.u            # output disturbance (offset-free)
        free = self._Fx @ state.x + self._Fu @ state.u + np.tile(d_hat, self.horizon)
        relaxed = 0
        if self._qp is None:
            du = self._gain @ (r - free)
        else:
            du, relaxed = self._constrained_move(state, r, free)
        u = state.u + du
        # the predictor, driven by the applied u; its innovation is the disturbance estimate
        x_next = m.A @ state.x + m.B @ u + self._K @ d_hat
        return u, MIMOMPCState(x_next, u, state.relaxed + relaxed), None


def _pairs(value, count: int, name: str) -> np.ndarray:
    """(count, 2) of (lower, upper), lower ≤ upper, ±inf allowed."""
    try:
        b = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        b = np.zeros(0)
    if b.shape != (count, 2) or np.any(np.isnan(b)) or np.any(b[:, 0] > b[:, 1]):
        raise InputError(f"{name} must be {count} pairs (lower, upper) with lower ≤ upper, got "
                         f"{np.asarray(value).tolist()}", field=name)
    return b


def _bounds(nu: int, ny: int, u_bounds, du_bounds, y_bounds):
    """(u_lo, u_hi, du, y_lo, y_hi), or None when no bound is given (the closed form)."""
    if u_bounds is None and du_bounds is None and y_bounds is None:
        return None
    U = np.tile([-np.inf, np.inf], (nu, 1)) if u_bounds is None else _pairs(u_bounds, nu, "u_bounds")
    Y = np.tile([-np.inf, np.inf], (ny, 1)) if y_bounds is None else _pairs(y_bounds, ny, "y_bounds")
    try:
        du = np.full(nu, np.inf) if du_bounds is None else np.asarray(du_bounds, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        du = np.zeros(0)
    if du.shape != (nu,) or not np.all(du > 0):
        raise InputError(f"du_bounds must be {nu} positive rate bounds, got {du_bounds!r}", field="du_bounds")
    if np.any((U[:, 0] > 0) | (U[:, 1] < 0)):
        raise InputError("u_bounds must contain 0 (the operating point the model is linearized at)",
                         field="u_bounds")
    return U[:, 0], U[:, 1], du, Y[:, 0], Y[:, 1]
