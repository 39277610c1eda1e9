"""Linear MPC for FIR, ARX and state-space models (THEORY §8, thesis (4.16), (4.31)).

At sample k, with s₀ and d̂ from the observer (:mod:`idmpc.control.prediction`):

    minimize  Σ_{j=1}^{T} (C s_j + d̂ − r_{k+j})² + λ_u Σ_{j=0}^{T−1} u_j² + λ_Δ Σ_{j=0}^{T−1} (u_j − u_{j−1})²
              + ρ Σ_j (ε_j² + ε_j)                                   (soft output bounds)
    subject to s_{j+1} = A s_j + B u_j,  u_lo ≤ u_j ≤ u_hi,  Δ_lo ≤ u_j − u_{j−1} ≤ Δ_hi,
               y_lo − ε_j ≤ C s_j + d̂ ≤ y_hi + ε_j,  ε_j ≥ 0,

with u_{−1} the last applied input. Two solution paths, chosen automatically
and reported in :attr:`LinearMPC.path`:

* ``"feedback"`` (no finite bound): the minimizer is linear in
  (s₀, d̂, r, u_{−1}); the gains are computed once per model from the condensed
  form and each step is a few dot products.
* ``"kernel"`` (input and rate bounds, no output bounds, numba available): the same
  QP in stage form — state (s_j, u_{j−1}) — solved exactly by the compiled Riccati
  active-set solver of :mod:`idmpc.qp.riccati` (the nonlinear MPC's engine),
  warm-started from the shifted working set.
* ``"qp"``: the sparse QP in z = (s₁…s_T, u₀…u_{T−1}, ε₁…ε_T) is set up once in
  OSQP; each step changes only q, l and u (no refactorization) and warm-starts.

On either constrained path a QP whose hard input and rate bounds contradict is solved
again by OSQP with the rate bounds softened, and counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from idmpc import _checks
from idmpc.control.prediction import PredictionModel, prediction_model
from idmpc.errors import InputError, SolverError
from idmpc.qp import OSQPSolver, QPStatus

__all__ = ["LinearMPC", "MPCSettings", "QPLayout"]


def _bounds(value, name: str) -> tuple[float, float]:
    """(lower, upper) of one bound setting (±inf where absent), checked."""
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


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the linear MPC (a controller *specification*: ``design(model)``).

    Parameters
    ----------
    horizon : int
        Prediction horizon T ≥ 1.
    input_weight : float
        λ_u ≥ 0 on u² (the built-in scenarios: 0.01).
    rate_weight : float
        λ_Δ ≥ 0 on (Δu)².
    u_bounds, du_bounds, y_bounds : (float, float) or None
        Hard bounds on u and Δu; soft bounds on y (use ±inf for one-sided).
    soft_penalty : float
        ρ, weight of the output-bound slacks (quadratic and exact linear part).
    eps : float
        OSQP absolute and relative tolerance.
    max_iter : int
        OSQP iteration cap (a capped solve is a failure: the previous plan is used).
    polish : bool
        OSQP solution polishing. Off by default: on these problems it was seen to
        return a "successful" polish less accurate than the unpolished iterate.
    engine : {"auto", "kernel", "osqp"}
        Solver of the constrained QP: the compiled Riccati kernel (exact; "auto" uses it
        when numba works and there are no output bounds) or OSQP.
    """

    horizon: int = 10
    input_weight: float = 0.01
    rate_weight: float = 0.0
    u_bounds: tuple[float, float] | None = None
    du_bounds: tuple[float, float] | None = None
    y_bounds: tuple[float, float] | None = None
    soft_penalty: float = 1e4
    eps: float = 1e-8
    polish: bool = False
    max_iter: int = 4000
    engine: str = "auto"

    def __post_init__(self):
        if self.engine not in ("auto", "kernel", "osqp"):
            raise InputError(f"engine must be 'auto', 'kernel' or 'osqp', got {self.engine!r}",
                             field="engine")
        _checks.integer(self.horizon, "horizon", minimum=1)
        _checks.positive(self.input_weight, "input_weight", allow_zero=True)
        _checks.positive(self.rate_weight, "rate_weight", allow_zero=True)
        _checks.positive(self.soft_penalty, "soft_penalty")
        _checks.positive(self.eps, "eps")
        for name in ("u_bounds", "du_bounds", "y_bounds"):
            _bounds(getattr(self, name), name)
        lo, hi = _bounds(self.du_bounds, "du_bounds")
        if lo > 0 or hi < 0:
            raise InputError("du_bounds must contain 0 (holding the input is always allowed), "
                             f"got {self.du_bounds}", field="du_bounds")

    @property
    def constrained(self) -> bool:
        """True when any bound is finite (then the QP path runs)."""
        return any(np.any(np.isfinite(_bounds(getattr(self, n), n)))
                   for n in ("u_bounds", "du_bounds", "y_bounds"))

    def design(self, model) -> LinearMPC:
        """The MPC for ``model`` (at its θ)."""
        return LinearMPC(model, self)


@dataclass(frozen=True)
class QPLayout:
    """Which slice of the QP vector z is what: z = (s₁…s_T, u₀…u_{T−1}[, ε₁…ε_T]).

    The output slacks ε exist only when the settings have output bounds.
    """

    n: int
    T: int
    soft_outputs: bool = False

    @property
    def n_z(self) -> int:
        return self.T * (self.n + 1) + (self.T if self.soft_outputs else 0)

    def s(self, j: int) -> slice:
        """s_j, j = 1 … T."""
        return slice((j - 1) * self.n, j * self.n)

    @property
    def u(self) -> slice:
        return slice(self.T * self.n, self.T * (self.n + 1))

    @property
    def eps(self) -> slice:
        start = self.T * (self.n + 1)
        return slice(start, start + (self.T if self.soft_outputs else 0))


def _condensed(pm: PredictionModel, T: int):
    """Y = Φ s₀ + Γ U (+ d̂ 1): Φ (T, n), Γ (T, T) lower triangular Toeplitz."""
    n = pm.n_states
    Phi = np.zeros((T, n))
    Gam = np.zeros((T, T))
    Ak = np.eye(n)
    markov = np.zeros(T)
    for j in range(T):
        markov[j] = pm.C @ Ak @ pm.B  # C A^j B
        Ak = pm.A @ Ak
        Phi[j] = pm.C @ Ak            # C A^{j+1}
    for j in range(T):
        Gam[j, : j + 1] = markov[j::-1]
    return Phi, Gam


@dataclass
class _QPState:
    solver: OSQPSolver
    q0: np.ndarray
    l0: np.ndarray
    u0: np.ndarray
    n_z: int
    blocks: dict  # name -> (row slice, rows per stage) for the shifted warm start
    z: np.ndarray | None = None
    dual: np.ndarray | None = None


class LinearMPC:
    """A linear MPC designed for one model. Use ``MPCSettings.design(model)``.

    The controller has no hidden clock: the simulation owns the memory vector
    (``initial_memory()``) and passes it to :meth:`step`, which writes the updated
    memory into it and returns u_k.

    Attributes
    ----------
    path : str
        "feedback" or "qp" (see the module docstring).
    stats : dict
        QP path counters: solves, iterations, fallbacks (softened rate bounds),
        failures (solver status not ok; the previous plan's next input was used).
    """

    def __init__(self, model, settings: MPCSettings):
        self.model = model
        self.settings = settings
        self.pm = prediction_model(model)
        T = settings.horizon
        self.layout = QPLayout(self.pm.n_states, T,
                               soft_outputs=bool(np.any(np.isfinite(_bounds(settings.y_bounds, "y_bounds")))))
        self.Phi, self.Gam = _condensed(self.pm, T)
        lu, ld = settings.input_weight, settings.rate_weight
        Dm = np.eye(T) - np.eye(T, k=-1)  # ΔU = Dm U − e₁ u₋₁
        self._H = self.Gam.T @ self.Gam + lu * np.eye(T) + ld * Dm.T @ Dm
        cond = np.linalg.cond(self._H)
        if not np.isfinite(cond) or cond > 1e12:
            raise InputError(
                f"the MPC problem is ill-posed (condensed Hessian condition {cond:.2g}): inputs at "
                "the end of the horizon do not affect the predicted outputs. Set input_weight > 0 "
                "or rate_weight > 0"
            )
        self._Dm = Dm
        self.path = self._choose_path()
        self.stats = {"solves": 0, "iterations": 0, "fallbacks": 0, "failures": 0}
        self._gains()
        self._qp = self._build_qp(soft_rate=False) if self.path == "qp" else None
        self._qp_soft = None
        self._lq = self._build_lq() if self.path == "kernel" else None

    def _choose_path(self) -> str:
        s = self.settings
        if not s.constrained:
            return "feedback"
        if s.engine == "osqp":
            return "qp"
        from idmpc._jit import numba_available, numba_reason

        why = ("output bounds are soft constraints on the state" if self.layout.soft_outputs
               else "" if numba_available() else f"numba is not available ({numba_reason()})")
        if not why:
            return "kernel"
        if s.engine == "kernel":
            raise InputError(f"engine 'kernel': {why}; use engine 'osqp' or 'auto'")
        return "qp"

    # ------------------------------------------------------------- feedback
    def _gains(self) -> None:
        """u₀ = k_s·s₀ + k_d d̂ + k_r·R + k_u u₋₁ (first row of the unconstrained minimizer)."""
        T = self.settings.horizon
        Hinv_row = np.linalg.solve(self._H, np.eye(T)[:, 0])  # H symmetric: e₁ᵀ H⁻¹
        G = self.Gam
        # H U = −Γᵀ(Φ s₀ + 1 d̂ − R) + λ_Δ Dmᵀ e₁ u₋₁
        self.k_s = -(Hinv_row @ G.T) @ self.Phi
        self.k_d = float(-(Hinv_row @ G.T) @ np.ones(T))
        self.k_r = Hinv_row @ G.T
        self.k_u = float(self.settings.rate_weight * Hinv_row @ self._Dm.T[:, 0])

    def linear_form(self):
        """The unconstrained MPC as an LTI controller with inputs (y_k, ρ_k), ρ_k = k_r·R_k.

        Returns (Ac, Bc, Cc, Dc) with m_{k+1} = Ac m_k + Bc [y_k, ρ_k], u_k = Cc m_k + Dc [y_k, ρ_k].
        """
        pm = self.pm
        e_u = np.zeros(pm.n_memory)
        e_u[pm.uprev] = self.k_u
        Cc = self.k_s @ pm.Sm + self.k_d * pm.Dm + e_u
        Dy = self.k_s @ pm.Sy + self.k_d * pm.Dy
        Dc = np.array([Dy, 1.0])
        Ac = pm.Am + np.outer(pm.Bmu, Cc)
        Bc = np.column_stack([pm.Bmy + pm.Bmu * Dy, pm.Bmu])
        return Ac, Bc, Cc[None, :], Dc[None, :]

    # ------------------------------------------------------------------- QP
    def _build_qp(self, *, soft_rate: bool) -> _QPState:
        """Assemble P, A, l, u once; rows are grouped in blocks, each stage-major."""
        s, pm, L = self.settings, self.pm, self.layout
        T, n = s.horizon, pm.n_states
        nz = L.n_z + (T if soft_rate else 0)  # + rate slacks δ in the softened form
        rate_slack = slice(L.n_z, nz)
        P = sp.lil_matrix((nz, nz))
        CtC = np.outer(pm.C, pm.C)
        for j in range(1, T + 1):
            P[L.s(j), L.s(j)] = 2.0 * CtC  # Σ (C s_j + d − r_j)²
        P[L.u, L.u] = 2.0 * (s.input_weight * np.eye(T) + s.rate_weight * self._Dm.T @ self._Dm)
        q0 = np.zeros(nz)
        if L.soft_outputs:
            P[L.eps, L.eps] = 2.0 * s.soft_penalty * np.eye(T)
            q0[L.eps] = s.soft_penalty
        if soft_rate:
            P[rate_slack, rate_slack] = 2.0 * s.soft_penalty * np.eye(T)
            q0[rate_slack] = s.soft_penalty
        blocks, rows, lo, hi = {}, [], [], []

        def add(name, M, lower, upper, per_stage):
            start = sum(r.shape[0] for r in rows)
            rows.append(sp.csc_matrix(M))
            lo.append(lower)
            hi.append(upper)
            blocks[name] = (slice(start, start + M.shape[0]), per_stage)

        # dynamics: s₁ − B u₀ = A s₀;  s_{j+1} − A s_j − B u_j = 0
        Adyn = sp.lil_matrix((T * n, nz))
        for j in range(1, T + 1):
            Adyn[(j - 1) * n : j * n, L.s(j)] = np.eye(n)
            Adyn[(j - 1) * n : j * n, L.u.start + j - 1] = -pm.B[:, None]
            if j > 1:
                Adyn[(j - 1) * n : j * n, L.s(j - 1)] = -pm.A
        add("dyn", Adyn, np.zeros(T * n), np.zeros(T * n), n)
        ulo, uhi = _bounds(s.u_bounds, "u_bounds")
        if np.isfinite(ulo) or np.isfinite(uhi):
            Au = sp.lil_matrix((T, nz))
            Au[:, L.u] = np.eye(T)
            add("u", Au, np.full(T, ulo), np.full(T, uhi), 1)
        dlo, dhi = _bounds(s.du_bounds, "du_bounds")
        if np.isfinite(dlo) or np.isfinite(dhi):
            Ad = sp.lil_matrix((T, nz))
            Ad[:, L.u] = self._Dm  # ΔU = Dm U − e₁ u₋₁
            if soft_rate:  # Δ_lo − δ ≤ Δu ≤ Δ_hi + δ, δ ≥ 0
                Ad_hi, Ad_lo = Ad.copy(), Ad.copy()
                Ad_hi[:, rate_slack] = -np.eye(T)
                Ad_lo[:, rate_slack] = np.eye(T)
                add("du", Ad_hi, np.full(T, -np.inf), np.full(T, dhi), 1)
                add("du_lo", Ad_lo, np.full(T, dlo), np.full(T, np.inf), 1)
                Apos = sp.lil_matrix((T, nz))
                Apos[:, rate_slack] = np.eye(T)
                add("delta", Apos, np.zeros(T), np.full(T, np.inf), 1)
            else:
                add("du", Ad, np.full(T, dlo), np.full(T, dhi), 1)
        if L.soft_outputs:  # C s_j + ε_j ≥ y_lo − d̂ ;  C s_j − ε_j ≤ y_hi − d̂ ;  ε ≥ 0
            ylo, yhi = _bounds(s.y_bounds, "y_bounds")
            Aylo, Ayhi = sp.lil_matrix((T, nz)), sp.lil_matrix((T, nz))
            for j in range(1, T + 1):
                Aylo[j - 1, L.s(j)] = pm.C
                Ayhi[j - 1, L.s(j)] = pm.C
            Aylo[:, L.eps] = np.eye(T)
            Ayhi[:, L.eps] = -np.eye(T)
            Aeps = sp.lil_matrix((T, nz))
            Aeps[:, L.eps] = np.eye(T)
            add("ylo", Aylo, np.full(T, ylo), np.full(T, np.inf), 1)
            add("yhi", Ayhi, np.full(T, -np.inf), np.full(T, yhi), 1)
            add("eps", Aeps, np.zeros(T), np.full(T, np.inf), 1)
        A = sp.vstack(rows).tocsc()
        l0, u0 = np.concatenate(lo), np.concatenate(hi)
        solver = OSQPSolver(P.tocsc(), q0, A, l0, u0, eps_abs=s.eps, eps_rel=s.eps, polish=s.polish,
                            max_iter=s.max_iter)
        return _QPState(solver, q0, l0, u0, nz, blocks)

    def _build_lq(self) -> dict:
        """The stage form for the Riccati kernel: state (s_j, u_{j−1}), input u_j.

        Stage cost (C s_j + d̂ − r_j)² + λ_u u_j² + λ_Δ (u_j − u_{j−1})² for j = 0…T−1 and
        the output term at s_T; the j = 0 output term is a constant (s₀ is given).
        """
        from idmpc.qp.riccati import lq_workspace

        s, pm = self.settings, self.pm
        T, n = s.horizon, pm.n_states
        nx = n + 1
        A = np.zeros((T, nx, nx))
        A[:, :n, :n] = pm.A
        B = np.zeros((T, nx, 1))
        B[:, :n, 0] = pm.B
        B[:, n, 0] = 1.0
        Q = np.zeros((T + 1, nx, nx))
        Q[:, :n, :n] = 2.0 * np.outer(pm.C, pm.C)
        Q[:T, n, n] = 2.0 * s.rate_weight
        M = np.zeros((T, nx, 1))
        M[:, n, 0] = -2.0 * s.rate_weight
        R = np.full((T, 1, 1), 2.0 * (s.input_weight + s.rate_weight))
        ulo, uhi = _bounds(s.u_bounds, "u_bounds")
        dlo, dhi = _bounds(s.du_bounds, "du_bounds")
        return {"x0": np.zeros(nx), "A": A, "B": B, "c": np.zeros((T, nx)), "Q": Q, "M": M, "R": R,
                "q": np.zeros((T + 1, nx)), "r": np.zeros((T, 1)), "lo": np.full((T, 1), ulo),
                "hi": np.full((T, 1), uhi), "dlo": np.array([dlo]), "dhi": np.array([dhi]), "iu": n,
                "u": np.zeros((T, 1)), "x": np.zeros((T + 1, nx)), "Wb": np.zeros((T, 1), np.int64),
                "Wr": np.zeros((T, 1), np.int64), "ws": lq_workspace(T, nx, 1), "started": False}

    def qp_data(self, s0, d, R, u_prev, *, soft_rate: bool = False):
        """(q, l, u) of the step's QP (for tests and external solvers)."""
        qp = self._qp_for(soft_rate)
        return self._vectors(qp, s0, d, R, u_prev)

    def _qp_for(self, soft_rate: bool) -> _QPState:
        if not soft_rate:
            if self._qp is None:
                self._qp = self._build_qp(soft_rate=False)
            return self._qp
        if self._qp_soft is None:
            self._qp_soft = self._build_qp(soft_rate=True)
        return self._qp_soft

    def _vectors(self, qp: _QPState, s0, d, R, u_prev):
        """The step's data: only q, l and u change (no refactorization)."""
        L, pm, s = self.layout, self.pm, self.settings
        q = qp.q0.copy()
        q[: L.T * L.n] = np.outer(2.0 * (d - R), pm.C).ravel()  # 2 Cᵀ (d̂ − r_j)
        q[L.u.start] -= 2.0 * s.rate_weight * u_prev
        l, u = qp.l0.copy(), qp.u0.copy()
        dyn = qp.blocks["dyn"][0]
        As0 = pm.A @ s0
        l[dyn.start : dyn.start + L.n] = As0
        u[dyn.start : dyn.start + L.n] = As0
        for name in ("du", "du_lo"):
            if name in qp.blocks:  # first rate row: u₀ − u₋₁
                row = qp.blocks[name][0].start
                l[row] += u_prev
                u[row] += u_prev
        if "ylo" in qp.blocks:
            l[qp.blocks["ylo"][0]] -= d
            u[qp.blocks["yhi"][0]] -= d
        return q, l, u

    def _shifted(self, qp: _QPState):
        """Previous primal/dual solution advanced one stage (last stage repeated)."""
        L = self.layout
        z = qp.z.copy()
        n, T = L.n, L.T
        if T > 1:
            z[: (T - 1) * n] = qp.z[n : T * n]
            u = qp.z[L.u]
            z[L.u.start : L.u.stop - 1] = u[1:]
            if L.soft_outputs:
                e = qp.z[L.eps]
                z[L.eps.start : L.eps.stop - 1] = e[1:]
        y = qp.dual.copy()
        for rows, per in qp.blocks.values():
            blk = qp.dual[rows]
            y[rows.start : rows.stop - per] = blk[per:]
        return z, y

    # ------------------------------------------------------------- stepping
    def initial_memory(self, u_prev: float = 0.0) -> np.ndarray:
        """A fresh controller memory (plant and controller at rest)."""
        m = np.zeros(self.pm.n_memory)
        m[self.pm.uprev] = u_prev
        return m

    def preview(self, r, k: int) -> np.ndarray:
        """R_k = (r_{k+1} … r_{k+T}), holding the last value past the end."""
        T = self.settings.horizon
        idx = np.minimum(np.arange(k + 1, k + T + 1), len(r) - 1)
        return np.asarray(r)[idx]

    def reference_signal(self, r) -> np.ndarray:
        """ρ_k = k_r · R_k for every k: the reference's input to :meth:`linear_form`."""
        r = np.asarray(r, dtype=float)
        T = self.settings.horizon
        idx = np.minimum(np.arange(1, T + 1)[None, :] + np.arange(r.size)[:, None], r.size - 1)
        return r[idx] @ self.k_r

    def step(self, memory: np.ndarray, y: float, R: np.ndarray) -> float:
        """u_k from the measurement y_k and the preview R (length T); updates ``memory``."""
        pm = self.pm
        s0 = pm.Sm @ memory + pm.Sy * y
        d = float(pm.Dm @ memory + pm.Dy * y)
        u_prev = float(memory[pm.uprev])
        if self.path == "feedback":
            u = float(self.k_s @ s0 + self.k_d * d + self.k_r @ R + self.k_u * u_prev)
        elif self.path == "kernel":
            u = self._solve_lq(s0, d, R, u_prev)
        else:
            u = self._solve(s0, d, R, u_prev)
        memory[:] = pm.Am @ memory + pm.Bmy * y + pm.Bmu * u
        return u

    def _solve_lq(self, s0, d, R, u_prev) -> float:
        from idmpc.control._loop import lq_mpc_sample
        from idmpc.qp.riccati import LQ_CAPPED, LQ_SOLVED

        p = self._lq
        u, Wb, Wr = p["u"], p["Wb"], p["Wr"]
        status, it = lq_mpc_sample(
            np.asarray(s0, float), float(u_prev), float(d), np.asarray(R, float), self.pm.C, p["started"],
            p["x0"], p["A"], p["B"], p["c"], p["Q"], p["M"], p["R"], p["q"], p["r"], p["lo"], p["hi"],
            p["dlo"], p["dhi"], p["iu"], u, p["x"], Wb, Wr, p["ws"], self.settings.max_iter)
        self.stats["solves"] += 1
        self.stats["iterations"] += it
        if status == LQ_SOLVED or status == LQ_CAPPED:
            p["started"] = True
            return float(u[0, 0])
        # contradicting hard bounds (or a singular problem): OSQP with softened rate bounds
        Wb[:] = 0
        Wr[:] = 0
        res = self._solve_softened(s0, d, R, u_prev)
        if not res.status.ok:
            self.stats["failures"] += 1
            raise SolverError(f"MPC QP failed: kernel status {status}, softened QP {res.status.value}")
        return float(res.z[self.layout.u.start])

    def _solve_softened(self, s0, d, R, u_prev):
        """The step's QP with the rate bounds softened (OSQP), counted as a fallback."""
        self.stats["fallbacks"] += 1
        soft = self._qp_for(True)
        q, l, u = self._vectors(soft, s0, d, R, u_prev)
        soft.solver.update(q=q, l=l, u=u)
        return soft.solver.solve()

    def run_compiled(self, A0, B0, C0, r, v, scale):
        """The whole closed loop in one compiled call (kernel path; a fresh plan).

        Returns (y, u, stable), or None when a QP of the loop was infeasible or failed —
        then the caller runs it step by step (the softened-QP fallback lives there).
        """
        from idmpc.control._loop import lq_mpc_closed_loop

        p, pm = self._lq, self.pm
        N = v.shape[0]
        y, u = np.full(N, np.inf), np.full(N, np.inf)
        p["u"][:] = 0.0
        p["Wb"][:] = 0
        p["Wr"][:] = 0
        code, k, it = lq_mpc_closed_loop(
            A0, B0, C0, v, r, pm.Sm, pm.Sy, pm.Dm, float(pm.Dy), pm.Am, pm.Bmy, pm.Bmu, int(pm.uprev),
            pm.C, float(scale), p["x0"], p["A"], p["B"], p["c"], p["Q"], p["M"], p["R"], p["q"], p["r"],
            p["lo"], p["hi"], p["dlo"], p["dhi"], p["iu"], p["u"], p["x"], p["Wb"], p["Wr"], p["ws"],
            self.settings.max_iter, y, u)
        p["started"] = False
        if code == 2:
            return None
        self.stats["solves"] += k
        self.stats["iterations"] += it
        return y, u, code == 0

    def _solve(self, s0, d, R, u_prev) -> float:
        qp = self._qp
        q, l, u = self._vectors(qp, s0, d, R, u_prev)
        try:
            qp.solver.update(q=q, l=l, u=u)
        except SolverError:
            self.stats["failures"] += 1
            if qp.z is None:
                raise
            return float(qp.z[self.layout.u][min(1, self.settings.horizon - 1)])
        if qp.z is not None:
            qp.solver.warm_start(*self._shifted(qp))
        res = qp.solver.solve()
        self.stats["solves"] += 1
        self.stats["iterations"] += res.iterations
        if res.status is QPStatus.PRIMAL_INFEASIBLE:
            res = self._solve_softened(s0, d, R, u_prev)
        if not res.status.ok:
            self.stats["failures"] += 1
            if qp.z is None:
                raise SolverError(f"MPC QP failed at the first step: {res.status.value}")
            # the previous plan's next input
            return float(qp.z[self.layout.u][min(1, self.settings.horizon - 1)])
        if res.z.shape[0] == qp.solver.n:  # not the softened fallback
            qp.z, qp.dual = res.z.copy(), res.dual.copy()
        return float(res.z[self.layout.u.start])
