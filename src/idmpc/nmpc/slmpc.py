"""Successive-linearization MPC: one sparse convex QP per sample (theory §8).

At each sample: take the previous predicted trajectory shifted by one step
(first step: hold x_t and u_{t−1}), linearize and discretize the dynamics along it
(:class:`~idmpc.nmpc.discretize.Linearizer`, or once at (x_t, u_{t−1}) for the
thesis's LTI variant), linearize non-convex cost terms (Gauss–Newton on residuals),
and solve the QP in z = (x₀…x_T, u₀…u_{T−1}), scaled to order one, with OSQP. The
QP's sparsity never changes: P and A values are updated in place (a numeric
refactorization), q, l, u too, and the solver is warm-started from the shifted
solution. Optionally iterate (SQP) with a trust region on the step. A failed step falls back
on the shifted plan, its states rolled out again (records.rolled_out).

Cost (states with angle wrapping where asked):
  Σ_{k<T} ‖W_x(x_k − x_ref)‖² + ‖W_u u_k‖² + ‖W_Δ(u_k − u_{k−1})‖² + ‖W_y(y(x_k) − y_ref,k)‖²
  + (x_T − x_ref)ᵀ P_T (x_T − x_ref) + ‖W_y(y(x_T) − y_ref,T)‖²,
with P_T from the DARE at the target (when it is an equilibrium) and y(x) the plant's
output map (e.g. the arm's end-effector position, non-convex in θ).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp

from idmpc.errors import NotFiniteError, SolverError
from idmpc.nmpc.discretize import Linearizer
from idmpc.nmpc.lti import LTIMonitor
from idmpc.nmpc.problem import mpc_problem
from idmpc.nmpc.records import SLMPCState, StepRecord, plan_fault, rolled_out
from idmpc.nmpc.settings import NMPCSettings, check_sizes, terminal_weight, wrap_angle
from idmpc.qp import OSQPSolver
from idmpc.status import Status

__all__ = ["SLMPC", "NMPCSettings", "SLMPCState", "StepRecord", "check_sizes", "terminal_weight",
           "wrap_angle"]


class SLMPC:
    """Successive-linearization MPC for a :class:`~idmpc.plants.Plant`.

    Use ``state = mpc.initial_state(x0)`` and then, each sample,
    ``u, state, record = mpc.step(state, x)``. This is the OSQP engine; the compiled
    one is :class:`~idmpc.nmpc.kernel.KernelMPC` (:func:`~idmpc.nmpc.make_controller`).
    """

    engine = "osqp"
    engine_note = ""        # why "auto" chose it over a preferred engine (make_controller)
    load_seconds = None     # nothing to load: the QP is set up in the constructor

    def __init__(self, plant, settings: NMPCSettings):
        s = settings
        n, m, T = plant.n, plant.m, int(s.horizon)
        self.plant, self.settings = plant, s
        self.n, self.m, self.T = n, m, T
        self.lin = Linearizer(plant, s.Ts, method=s.discretization, substeps=s.substeps, horizon=T,
                              jit=s.jit)
        self.problem = pb = mpc_problem(plant, s, self.lin)   # (checks the sizes)
        self.wd2 = np.diag(pb.R_rate).copy()
        self.ulo, self.uhi = pb.u_lower, pb.u_upper
        self.du = None if pb.du_lower is None else (pb.du_lower, pb.du_upper)
        if pb.x_lower is None:
            self.xlo, self.xhi = np.full(n, -np.inf), np.full(n, np.inf)
        else:
            self.xlo, self.xhi = pb.x_lower, pb.x_upper
        self.bounded_states = pb.bounded_states
        self._output = None
        if s.output_weight is not None or pb.bounded_outputs.size:
            self._output = self._output_function()
        if s.output_weight is not None:
            self.wy2 = pb.output_weight2
        self.P_T = pb.P
        # scaling: z = S z̃
        self.sx, self.su = pb.x_scale, pb.u_scale
        self._build_pattern()
        self._solver = None
        self.stats = {"steps": 0, "qp_failures": 0, "fallbacks": 0, "softened": 0, "relinearized": 0}
        self._lti_now = s.linearization == "lti"
        self._monitor = LTIMonitor(plant, s) if self._lti_now and s.lti_tolerance < np.inf else None

    # ---------------------------------------------------------------- setup
    def _output_function(self):
        import casadi as ca

        x, _, _ = self.plant.symbolic()
        y = ca.vertcat(*self.plant.output(x, self.plant.parameters))
        return ca.Function("y", [x], [y, ca.jacobian(y, x)]).map(self.T + 1, "serial")

    def _build_pattern(self):
        """Fixed sparsity of P (upper) and A, with index maps from block values to CSC data."""
        n, m, T = self.n, self.m, self.T
        nx = (T + 1) * n
        nb = self.bounded_states.size
        self._gen = self.problem.general_rows()     # linear constraints, terminal bounds
        # output bounds: general rows whose coefficients and sides are the outputs
        # linearized along each sample's plan (written in _qp_data)
        self._yrows = []
        for k, a, lo, hi in self.problem.output_rows():
            self._yrows.append((len(self._gen), k, a))
            self._gen.append((k, np.zeros(n), np.zeros(m), lo, hi, 1.0))
        ng = len(self._gen)
        # states, inputs, state-bound slacks (stages 1…T), slacks of the general rows
        self.nz = nx + T * m + T * nb + ng
        self._gen_s0 = nx + T * m + T * nb
        ix = lambda k: np.arange(k * n, (k + 1) * n)  # noqa: E731
        isl = lambda k: nx + T * m + np.arange((k - 1) * nb, k * nb)  # noqa: E731
        iu = lambda k: nx + np.arange(k * m, (k + 1) * m)  # noqa: E731
        # P entries (upper triangle): dense n×n per stage x-block; u blocks with Δu coupling
        rows, cols = [], []
        for k in range(T + 1):
            r, c = np.triu_indices(n)
            rows.append(ix(k)[r])
            cols.append(ix(k)[c])
        for k in range(T):
            r, c = np.triu_indices(m)
            rows.append(iu(k)[r])
            cols.append(iu(k)[c])
            if k + 1 < T:
                rr, cc = np.meshgrid(iu(k), iu(k + 1), indexing="ij")
                rows.append(rr.ravel())
                cols.append(cc.ravel())
        self._cross = self.problem.has_cross
        if self._cross:      # the cross weight: x_k × u_k blocks (x before u: upper triangle)
            for k in range(T):
                rr, cc = np.meshgrid(ix(k), iu(k), indexing="ij")
                rows.append(rr.ravel())
                cols.append(cc.ravel())
        for k in range(1, T + 1):
            rows.append(isl(k))
            cols.append(isl(k))
        rows.append(self._gen_s0 + np.arange(ng))
        cols.append(self._gen_s0 + np.arange(ng))
        self._Prows, self._Pcols = np.concatenate(rows), np.concatenate(cols)
        self._Pperm, self._Pshape_csc = self._csc_perm(self._Prows, self._Pcols, (self.nz, self.nz))
        # A rows: x0 = x_meas (n); dynamics (T n); u bounds (T m); Δu bounds (T m)
        rows, cols = [np.arange(n)], [ix(0)]
        for k in range(T):
            base = n + k * n
            rr, cc = np.meshgrid(base + np.arange(n), ix(k), indexing="ij")   # −A_k
            rows += [base + np.arange(n), rr.ravel()]
            cols += [ix(k + 1), cc.ravel()]
            rr, cc = np.meshgrid(base + np.arange(n), iu(k), indexing="ij")   # −B_k
            rows.append(rr.ravel())
            cols.append(cc.ravel())
        self._row_u = n + T * n
        rows.append(self._row_u + np.arange(T * m))
        cols.append(nx + np.arange(T * m))
        self._row_du = self._row_u + T * m
        if self.du is not None:
            rows.append(self._row_du + np.arange(T * m))
            cols.append(nx + np.arange(T * m))
            rows.append(self._row_du + m + np.arange((T - 1) * m))
            cols.append(nx + np.arange((T - 1) * m))
        self._row_xb = self._row_du + (T * m if self.du is not None else 0)
        # soft state bounds: x_k,i − s ≤ hi, x_k,i + s ≥ lo, s ≥ 0   (k = 1 … T)
        for k in range(1, T + 1):
            base = self._row_xb + (k - 1) * 3 * nb
            rows += [base + np.arange(nb), base + np.arange(nb),
                     base + nb + np.arange(nb), base + nb + np.arange(nb),
                     base + 2 * nb + np.arange(nb)]
            xb = ix(k)[self.bounded_states]
            cols += [xb, isl(k), xb, isl(k), isl(k)]
        # general rows g = c x_k + d u_k: g − s ≤ hi, g + s ≥ lo, s ≥ 0 (s fixed at 0 when hard)
        self._row_gen = self._row_xb + 3 * T * nb
        gen_vals = []
        for j, (k, cx, du, _, _, _) in enumerate(self._gen):
            base = self._row_gen + 3 * j
            sj = np.array([self._gen_s0 + j])
            xu_cols = np.concatenate([ix(k), iu(k) if k < T else np.zeros(0, int)])
            xu_vals = np.concatenate([cx, du if k < T else np.zeros(0)])
            rows += [np.full(xu_cols.size, base), [base], np.full(xu_cols.size, base + 1), [base + 1],
                     [base + 2]]
            cols += [xu_cols, sj, xu_cols, sj, sj]
            gen_vals += [xu_vals, [-1.0], xu_vals, [1.0], [1.0]]
        self.n_con = self._row_gen + 3 * ng
        self._Arows, self._Acols = np.concatenate(rows), np.concatenate(cols)
        self._Aperm, _ = self._csc_perm(self._Arows, self._Acols, (self.n_con, self.nz))
        # scale factors per entry: P̃ = S P S, Ã = D A S (rows scaled like their variable)
        sb = self.sx[self.bounded_states]
        sg = np.array([g[5] for g in self._gen], float)      # a general row's unit
        scale = np.concatenate([np.tile(self.sx, T + 1), np.tile(self.su, T), np.tile(sb, T), sg])
        self._scale = scale
        row_scale = np.concatenate([1.0 / self.sx, np.tile(1.0 / self.sx, T), 1.0 / np.tile(self.su, T),
                                    1.0 / np.tile(self.su, T) if self.du is not None else np.zeros(0),
                                    np.tile(np.concatenate([1 / sb, 1 / sb, 1 / sb]), T),
                                    np.repeat(1.0 / sg, 3)])
        self._row_scale = row_scale
        self._Pfac = scale[self._Prows] * scale[self._Pcols]
        self._Afac = row_scale[self._Arows] * scale[self._Acols]
        # value templates in entry order: constant parts filled once, A_k, B_k and the
        # state-cost blocks written through index arrays every step
        Av, ia, ib = [np.ones(n)], [], []
        pos = n
        for _ in range(T):
            Av.append(np.ones(n))
            pos += n
            ia.append(np.arange(pos, pos + n * n))
            Av.append(np.zeros(n * n))
            pos += n * n
            ib.append(np.arange(pos, pos + n * m))
            Av.append(np.zeros(n * m))
            pos += n * m
        Av.append(np.ones(T * m))
        if self.du is not None:
            Av += [np.ones(T * m), -np.ones((T - 1) * m)]
        for _ in range(T):
            Av += [np.ones(nb), -np.ones(nb), np.ones(nb), np.ones(nb), np.ones(nb)]
        Av += [np.asarray(v, float) for v in gen_vals]
        self._Av0 = np.concatenate(Av)
        # where each output row's x-coefficients sit in the entry order (two copies: the
        # rows g − s ≤ hi and g + s ≥ lo)
        pos = self._Av0.size - sum(np.asarray(v).size for v in gen_vals)
        y_pos = {}
        for j, (k, _, _, _, _, _) in enumerate(self._gen):
            L = n + (m if k < T else 0)
            y_pos[j] = np.concatenate([pos + np.arange(n), pos + L + 1 + np.arange(n)])
            pos += 2 * L + 3
        self._y_entries = (np.array([y_pos[j] for j, _, _ in self._yrows], int).reshape(-1, 2 * n)
                           if self._yrows else np.zeros((0, 2 * n), int))
        # slack cost ρ(s̃² + s̃) ("exact") or ρ s̃² ("quadratic") in the scaled slack s̃ = s / scale
        rho = self.settings.state_bound_weight
        ssl = np.concatenate([np.tile(sb, T), sg])            # every slack's unit
        self._Ps = np.full(ssl.size, 2 * rho) / ssl**2
        self._qs = np.full(ssl.size, rho) / ssl
        if self.settings.state_bound_penalty == "quadratic":
            self._qs[:] = 0.0
        inf = np.full(nb, np.inf)
        # hard bounds: the slacks fixed at 0 (s ≤ 0 beside s ≥ 0); a step whose QP is then
        # infeasible opens them again (the exact penalty) and says so
        self._hard = self.settings.state_bound_penalty == "hard" and nb + ng > 0
        s_hi = np.zeros(nb) if self._hard else inf
        self._xb_lo = np.tile(np.concatenate([-inf, self.xlo[self.bounded_states], np.zeros(nb)]), T)
        self._xb_hi = np.tile(np.concatenate([self.xhi[self.bounded_states], inf, s_hi]), T)
        g_lo = np.array([[-np.inf, g[3], 0.0] for g in self._gen]).ravel()
        g_hi = np.array([[g[4], np.inf, 0.0 if self._hard else np.inf] for g in self._gen]).ravel()
        self._slack_rows = np.concatenate([
            (self._row_xb + np.arange(T)[:, None] * 3 * nb + 2 * nb + np.arange(nb)[None, :]).ravel(),
            self._row_gen + 3 * np.arange(ng) + 2])
        # per-step buffers: constant parts filled once, the changing slices written in place
        self._q_buf = np.zeros(self.nz)
        self._q_buf[nx + T * m :] = self._qs  # slack penalty: constant
        lo0 = [np.zeros(n), np.zeros(T * n), np.tile(self.ulo, T)]
        hi0 = [np.zeros(n), np.zeros(T * n), np.tile(self.uhi, T)]
        if self.du is not None:
            lo0.append(np.tile(self.du[0], T))
            hi0.append(np.tile(self.du[1], T))
        lo0 += [self._xb_lo, g_lo]
        hi0 += [self._xb_hi, g_hi]
        self._lo_buf, self._hi_buf = np.concatenate(lo0), np.concatenate(hi0)
        self._ia, self._ib = np.concatenate(ia), np.concatenate(ib)
        r, c = np.triu_indices(n)
        self._triu_n = (r, c)
        ju = np.triu_indices(m)
        R = self.problem.R
        Hu = 2 * (R + np.diag(2 * self.wd2))
        Hu_last = 2 * (R + np.diag(self.wd2))
        off = -2 * np.diag(self.wd2).ravel()
        u_vals = []
        for kk in range(T):
            u_vals.append((Hu_last if kk == T - 1 else Hu)[ju])
            if kk + 1 < T:
                u_vals.append(off)
        if self._cross:
            u_vals.append(np.tile(2 * self.problem.S.ravel(), T))
        self._Pu = np.concatenate(u_vals)
        self._ulo_T, self._uhi_T = np.tile(self.ulo, T), np.tile(self.uhi, T)
        if self.du is not None:
            self._dlo_T, self._dhi_T = np.tile(self.du[0], T), np.tile(self.du[1], T)

        Hx = np.zeros((T + 1, n, n))
        Hx[:T] = 2 * self.problem.Q
        Hx[T] = 2 * self.P_T
        Hx_upper = Hx[:, self._triu_n[0], self._triu_n[1]].ravel()
        self._Pv_const = (np.concatenate([Hx_upper, self._Pu, self._Ps]) * self._Pfac)[self._Pperm]
        # A in CSC order: the constant entries scaled once; where each A_k, B_k entry goes
        inv = np.empty_like(self._Aperm)
        inv[self._Aperm] = np.arange(self._Aperm.size)  # entry order → CSC position
        self._Av_csc = (self._Av0 * self._Afac)[self._Aperm]
        self._ia_csc, self._ib_csc = inv[self._ia], inv[self._ib]
        self._y_csc, self._y_fac = inv[self._y_entries], self._Afac[self._y_entries]
        self._y_k = np.array([k for _, k, _ in self._yrows], int)
        self._y_a = np.array([a for _, _, a in self._yrows], int)
        self._y_hi_rows = self._row_gen + 3 * np.array([j for j, _, _ in self._yrows], int)
        if self._yrows:
            pb = self.problem
            self._y_lo, self._y_hi = pb.output_lower[self._y_a], pb.output_upper[self._y_a]
        self._Afac_a, self._Afac_b = -self._Afac[self._ia], -self._Afac[self._ib]

    @staticmethod
    def _csc_perm(rows, cols, shape):
        M = sp.coo_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape).tocsc()
        M.sort_indices()
        return (M.data.astype(int) - 1), M

    # ------------------------------------------------------------ per step
    def with_parameters(self, **changes) -> SLMPC:
        """The same controller for the plant with some parameters changed (as
        :meth:`KernelMPC.with_parameters <idmpc.nmpc.kernel.KernelMPC.with_parameters>`)."""
        return SLMPC(self.plant.with_parameters(**changes), self.settings)

    def initial_state(self, x0, u_prev=None) -> SLMPCState:
        """Start: hold x₀ and u_{−1} over the horizon."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n or not np.all(np.isfinite(x0)):
            raise NotFiniteError(f"x0 must be {self.n} finite numbers, got {x0}")
        up = np.zeros(self.m) if u_prev is None else np.asarray(u_prev, float).reshape(-1)
        # a new run starts OSQP afresh: its warm start and step-size adaptation are the last
        # run's otherwise, and the same run twice would differ in the solver's last digits
        self._solver = None
        return SLMPCState(np.tile(x0, (self.T + 1, 1)), np.tile(up, (self.T, 1)), up)

    def _refs(self, k: int, xbar: np.ndarray):
        """x_ref per stage with angles wrapped to the nearest copy of the target."""
        return self.problem.references(xbar)

    def _qp_data(self, xbar, ubar, x_meas, u_prev, k):
        n, m, T = self.n, self.m, self.T
        t0 = time.perf_counter()
        if self._lti_now:
            A1, B1, c1 = self.lin(x_meas[None, :], u_prev[None, :])
            # affine offset at the point: x+ ≈ A x + B u + c with c evaluated at (x_t, u_{t−1})
            A, B, c = np.repeat(A1, T, 0), np.repeat(B1, T, 0), np.repeat(c1, T, 0)
        else:
            A, B, c = self.lin(xbar[:T], ubar)
        t_lin = time.perf_counter() - t0
        ref = self._refs(k, xbar)
        self.last_linearization = (A, B, c, ref)  # for inspection and the cvxpy comparison
        # ---- cost: blocks (Gauss–Newton) and gradient
        gx = np.empty((T + 1, n))
        gx[:T] = -2 * ref[:T] @ self.problem.Q
        gx[T] = -2 * self.P_T @ ref[T]
        if self._output is not None:     # the outputs and their Jacobians along the plan
            Y, J = (np.asarray(v) for v in self._output(xbar.T))
            ny = Y.shape[0]
            J = J.reshape(ny, T + 1, n).transpose(1, 0, 2)
            Y = Y.T
        if self.settings.output_weight is None:
            Pv = self._Pv_const  # the tracking Hessian does not change: values (and order) fixed
        else:
            Hx = np.zeros((T + 1, n, n))
            Hx[:T] = 2 * self.problem.Q
            Hx[T] = 2 * self.P_T
            yref = np.array([self.settings.output_reference((k + j) * self.settings.Ts)
                             for j in range(T + 1)])
            r = Y - yref - np.einsum("tij,tj->ti", J, xbar)  # y ≈ Y + J (x − x̄)
            Hx += 2 * np.einsum("tji,j,tjk->tik", J, self.wy2, J)
            gx += 2 * np.einsum("tji,j,tj->ti", J, self.wy2, r)
            Hx_upper = Hx[:, self._triu_n[0], self._triu_n[1]].ravel()
            Pv = (np.concatenate([Hx_upper, self._Pu, self._Ps]) * self._Pfac)[self._Pperm]
        q = self._q_buf
        nx = (T + 1) * n
        q[:nx] = gx.ravel()
        if self._cross:        # 2 (x − x_ref)ᵀ S u: −2 Sᵀ x_ref on u_k
            q[nx : nx + T * m] = (-2 * ref[:T] @ self.problem.S).ravel()
            q[nx : nx + m] -= 2 * self.wd2 * u_prev
        else:
            q[nx : nx + m] = -2 * self.wd2 * u_prev
        q = q * self._scale
        # A values straight into CSC order, scaled: only the A_k, B_k entries change
        Avals = self._Av_csc.copy()
        Avals[self._ia_csc] = A.ravel() * self._Afac_a
        Avals[self._ib_csc] = B.ravel() * self._Afac_b
        if self._yrows:      # output bounds: y ≈ Y + J (x − x̄) along the plan
            Jr = J[self._y_k, self._y_a]                       # (rows, n)
            Avals[self._y_csc] = np.concatenate([Jr, Jr], axis=1) * self._y_fac
            lin = Y[self._y_k, self._y_a] - np.einsum("ri,ri->r", Jr, xbar[self._y_k])
        lo, hi = self._lo_buf, self._hi_buf
        lo[:n] = x_meas
        hi[:n] = x_meas
        cr = c.ravel()
        lo[n : n + T * n] = cr
        hi[n : n + T * n] = cr
        if self.du is not None:
            r0 = self._row_du
            lo[r0 : r0 + m] = self._dlo_T[:m] + u_prev
            hi[r0 : r0 + m] = self._dhi_T[:m] + u_prev
        if self._yrows:
            hi[self._y_hi_rows] = self._y_hi - lin
            lo[self._y_hi_rows + 1] = self._y_lo - lin
        lo_s, hi_s = lo * self._row_scale, hi * self._row_scale
        return Pv, q, Avals, lo_s, hi_s, t_lin

    def qp_matrices(self, Pv, Av, *, upper: bool = False):
        """The full symmetric P (its upper triangle with ``upper``) and the A of a step's QP
        (scaled), from their values."""
        P = self._Pshape_csc.copy()
        P.data = np.asarray(Pv, dtype=float).copy()
        A = sp.csc_matrix((np.ones(self._Arows.size), (self._Arows, self._Acols)),
                          shape=(self.n_con, self.nz))
        A.sort_indices()
        A.data = np.asarray(Av, dtype=float).copy()
        return (P if upper else (P + P.T - sp.diags(P.diagonal())).tocsc()), A

    def _solve(self, Pv, q, Av, lo, hi, warm):
        if self._solver is None:
            P, A = self.qp_matrices(Pv, Av, upper=True)
            self._solver = OSQPSolver(P, q, A, lo, hi, eps_abs=self.settings.eps,
                                      eps_rel=self.settings.eps, max_iter=self.settings.max_iter,
                                      polish=False, **self.settings.osqp)
        else:
            # P changes only with a Gauss–Newton output cost; A (the dynamics) every step
            self._solver.update(Px=Pv if self._output is not None else None, Ax=Av, q=q, l=lo, u=hi)
        if warm is not None:
            self._solver.warm_start(*warm)
        return self._solver.solve()

    def _shift(self, state: SLMPCState, x_meas):
        xp = np.vstack([state.x_plan[1:], state.x_plan[-1:]])
        up = np.vstack([state.u_plan[1:], state.u_plan[-1:]])
        xp[0] = x_meas
        warm = None
        if state.z is not None:
            zs = state.z
            nx = (self.T + 1) * self.n
            nu = nx + self.T * self.m
            nb = self.bounded_states.size
            ns = nu + self.T * nb     # (the general rows' slacks after it: not shifted)
            z = np.concatenate([zs[self.n : nx], zs[nx - self.n : nx], zs[nx + self.m : nu],
                                zs[nu - self.m : nu], zs[nu + nb : ns], zs[ns - nb : ns], zs[ns:]])
            y = state.dual
            dual = None
            if y is not None:  # multipliers shifted by one stage, block by block
                n, m, T = self.n, self.m, self.T
                blocks = [(n, n + T * n, n), (self._row_u, self._row_u + T * m, m)]
                if self.du is not None:
                    blocks.append((self._row_du, self._row_du + T * m, m))
                if nb:
                    blocks.append((self._row_xb, self._row_xb + 3 * T * nb, 3 * nb))
                dual = y.copy()
                for a, b, w in blocks:
                    dual[a : b - w] = y[a + w : b]
            warm = (z, dual)
        return xp, up, warm

    def step(self, state: SLMPCState, x) -> tuple[np.ndarray, SLMPCState, StepRecord]:
        """u_t for the measured state x; returns (u, next state, record)."""
        if self._monitor is None:
            return self._step_once(state, x)
        t0 = time.perf_counter()
        u, new, rec = self._step_once(state, x)
        relin = False
        if not rec.fallback and not self._monitor.valid(np.asarray(x, float).reshape(-1), rec.u_plan,
                                                        rec.x_plan):
            self._lti_now = False          # this sample along the trajectory instead
            try:
                u, new, rec = self._step_once(state, x)
            finally:
                self._lti_now = True
            self.stats["steps"] -= 1
            self.stats["relinearized"] += 1
            relin = True
        # the check and a re-solve belong to the sample's time
        return u, new, dataclasses.replace(rec, relinearized=relin, total_seconds=time.perf_counter() - t0)

    def _step_once(self, state: SLMPCState, x) -> tuple[np.ndarray, SLMPCState, StepRecord]:
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.n or not np.all(np.isfinite(x)):
            raise NotFiniteError(f"the measured state must be {self.n} finite numbers, got {x}")
        if state.k > 0:
            xbar, ubar, warm = self._shift(state, x)
        else:
            xbar, ubar, warm = state.x_plan.copy(), state.u_plan.copy(), None
        xbar[0] = x
        t_lin = t_qp = 0.0
        qp_iters = 0
        status, detail = Status.SOLVED, ""
        z = None
        it = 0
        softened = False
        for it in range(self.settings.iterations):
            Pv, q, Av, lo, hi, tl = self._qp_data(xbar, ubar, x, state.u_prev, state.k)
            t_lin += tl
            try:
                res = self._solve(Pv, q, Av, lo, hi, warm)
            except SolverError as exc:  # non-finite linearization: use the shifted plan
                status, detail = Status.NOT_FINITE, str(exc)
                break
            if self._hard and not res.status.ok:
                hi = hi.copy()
                hi[self._slack_rows] = np.inf     # the hard bounds admit no point: soften them
                res = self._solve(Pv, q, Av, lo, hi, warm)
                softened = True
            self.last_qp = (Pv, q, Av, lo, hi, res)  # for inspection (KKT checks, debugging)
            t_qp += res.solve_seconds
            qp_iters += res.iterations
            if not res.status.ok:
                if z is None:
                    status = res.status
                break  # an SQP iteration after the first failed: keep the previous iterate
            zs = res.z
            if it > 0:
                # trust region on the SQP step, in the scaled variables (∞-norm): a long
                # step leaves the region where the linearization is trustworthy
                zprev = z / self._scale
                step = zs - zprev
                big = float(np.max(np.abs(step)))
                if big > self.settings.trust_region:
                    zs = zprev + (self.settings.trust_region / big) * step
            z = zs * self._scale
            nx = (self.T + 1) * self.n
            xbar = z[:nx].reshape(self.T + 1, self.n)
            ubar = z[nx : nx + self.T * self.m].reshape(self.T, self.m)
            warm = (res.z, res.dual)
        if z is not None and (why := plan_fault(xbar, ubar, self.plant.x_scale)):
            status, detail, z = Status.DIVERGED, why, None    # solved, but not a plan to act on
        self.stats["steps"] += 1
        fallback = z is None
        if fallback:
            # the shifted previous plan: its next input, clipped to the bounds
            self.stats["qp_failures"] += 1
            self.stats["fallbacks"] += 1
            xbar, ubar, _ = self._shift(state, x)
            xbar = rolled_out(self.lin, xbar, ubar, self.plant.x_scale)
            u = np.clip(ubar[0], self.ulo, self.uhi)
            new = SLMPCState(xbar, ubar, u, None, None, state.k + 1)
        else:
            u = np.clip(ubar[0], self.ulo, self.uhi)
            new = SLMPCState(xbar, ubar, u, res.z, res.dual, state.k + 1)
        if softened:
            self.stats["softened"] += 1
        rec = StepRecord(status, it + 1, qp_iters, t_lin, t_qp, time.perf_counter() - t0, fallback,
                         xbar, ubar, softened, detail=detail)
        return u, new, rec
