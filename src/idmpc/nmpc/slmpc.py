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
from idmpc.nmpc.osqp_pattern import qp_pattern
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

    Parameters
    ----------
    plant : Plant
        The plant (its model is the controller's).
    settings : NMPCSettings
        The MPC's settings.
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
        self.pat = qp_pattern(pb, s, n, m, T)      # the QP's fixed sparsity, scaling and index maps
        self.nz, self.n_con = self.pat.nz, self.pat.n_con
        self._solver = None
        self.stats = {"steps": 0, "qp_failures": 0, "fallbacks": 0, "softened": 0, "relinearized": 0}
        self._lti_now = s.linearization == "lti"
        self._monitor = LTIMonitor(plant, s) if s.lti_checked else None

    # ---------------------------------------------------------------- setup
    def _output_function(self):
        import casadi as ca

        x, u, _ = self.plant.symbolic()
        y = self.plant.h(x, u)
        return ca.Function("y", [x, u], [y, ca.jacobian(y, x), ca.jacobian(y, u)]).map(self.T + 1, "serial")

    # ------------------------------------------------------------ per step
    def with_parameters(self, **changes) -> SLMPC:
        """The same controller for the plant with some parameters changed (as
        :meth:`KernelMPC.with_parameters <idmpc.nmpc.kernel.KernelMPC.with_parameters>`).

        Parameters
        ----------
        changes : float
            New values of the plant's parameters, by name.

        Returns
        -------
        SLMPC
        """
        return SLMPC(self.plant.with_parameters(**changes), self.settings)

    def initial_state(self, x0, u_prev=None) -> SLMPCState:
        """Start: hold x₀ and u_{−1} over the horizon.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The initial state.
        u_prev : array_like, shape (m,), optional
            The input applied before (default zero).

        Returns
        -------
        SLMPCState
        """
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
        reads_u = self.problem.output_reads_input
        if self._output is not None:     # the outputs and their Jacobians along the plan
            # (the stage-T outputs read the last input, held: only without u are they used)
            ub1 = np.vstack([ubar, ubar[-1:]])
            Y, J, D = (np.asarray(v) for v in self._output(xbar.T, ub1.T))
            ny = Y.shape[0]
            J = J.reshape(ny, T + 1, n).transpose(1, 0, 2)
            D = D.reshape(ny, T + 1, m).transpose(1, 0, 2)
            Y = Y.T
        gu = np.zeros((T, m))
        if self.pat.cross:        # 2 (x − x_ref)ᵀ S u: −2 Sᵀ x_ref on u_k
            gu[:] = -2 * ref[:T] @ self.problem.S
        if self.settings.output_weight is None:
            Pv = self.pat.Pv_const  # the tracking Hessian does not change: values (and order) fixed
        else:
            Pv = self._output_cost(k, xbar, ubar, Y, J, D, gx, gu)
        q = self.pat.q_buf
        nx = (T + 1) * n
        q[:nx] = gx.ravel()
        q[nx : nx + T * m] = gu.ravel()
        q[nx : nx + m] -= 2 * self.wd2 * u_prev
        q = q * self.pat.scale
        # A values straight into CSC order, scaled: only the A_k, B_k entries change
        Avals = self.pat.Av_csc.copy()
        Avals[self.pat.ia_csc] = A.ravel() * self.pat.Afac_a
        Avals[self.pat.ib_csc] = B.ravel() * self.pat.Afac_b
        if self.pat.yrows:      # output bounds: y ≈ Y + J (x − x̄) + D (u − ū) along the plan
            yk = self.pat.y_k
            Jr = J[yk, self.pat.y_a]                                 # (rows, n)
            lin = Y[yk, self.pat.y_a] - np.einsum("ri,ri->r", Jr, xbar[yk])
            if reads_u:         # (their stages are 0…T−1)
                Dr = D[yk, self.pat.y_a]
                Jr = np.concatenate([Jr, Dr], axis=1)
                lin -= np.einsum("ri,ri->r", Dr, ubar[yk])
            Avals[self.pat.y_csc] = np.concatenate([Jr, Jr], axis=1) * self.pat.y_fac
        lo, hi = self.pat.lo_buf, self.pat.hi_buf
        lo[:n] = x_meas
        hi[:n] = x_meas
        cr = c.ravel()
        lo[n : n + T * n] = cr
        hi[n : n + T * n] = cr
        if self.du is not None:
            r0 = self.pat.row_du
            lo[r0 : r0 + m] = self.pat.dlo_T[:m] + u_prev
            hi[r0 : r0 + m] = self.pat.dhi_T[:m] + u_prev
        if self.pat.yrows:
            hi[self.pat.y_hi_rows] = self.pat.y_hi - lin
            lo[self.pat.y_hi_rows + 1] = self.pat.y_lo - lin
        lo_s, hi_s = lo * self.pat.row_scale, hi * self.pat.row_scale
        return Pv, q, Avals, lo_s, hi_s, t_lin

    def _output_cost(self, k, xbar, ubar, Y, J, D, gx, gu):
        """P's values (CSC order, scaled) with the Gauss–Newton output cost along the plan,
        its gradient added to gx, gu in place: y ≈ Y + J (x − x̄) + D (u − ū)."""
        n, m, T = self.n, self.m, self.T
        reads_u = self.problem.output_reads_input
        Hx = np.zeros((T + 1, n, n))
        Hx[:T] = 2 * self.problem.Q
        Hx[T] = 2 * self.P_T
        ks = self.problem.output_cost_stages
        ks = slice(ks.start, ks.stop)
        yref = np.array([self.settings.output_reference((k + j) * self.settings.Ts) for j in range(T + 1)])
        r = Y - yref - np.einsum("tij,tj->ti", J, xbar)
        if reads_u:
            r[:T] -= np.einsum("tij,tj->ti", D[:T], ubar)
        Hx[ks] += 2 * np.einsum("tji,j,tjk->tik", J[ks], self.wy2, J[ks])
        gx[ks] += 2 * np.einsum("tji,j,tj->ti", J[ks], self.wy2, r[ks])
        Hx_upper = Hx[:, self.pat.triu_n[0], self.pat.triu_n[1]].ravel()
        Pu = self.pat.Pu
        if reads_u:           # the terms in u_k: 2 Dᵀ W D on u_k, 2 Jᵀ W D on x_k × u_k
            Dk, Jk = D[:T], J[:T]
            Pu = Pu.copy()
            iu = np.triu_indices(m)
            Pu[self.pat.Pu_uu] += (2 * np.einsum("tji,j,tjk->tik", Dk, self.wy2, Dk))[:, iu[0], iu[1]]
            Pu[self.pat.Pu_xu] += (2 * np.einsum("tji,j,tjk->tik", Jk, self.wy2, Dk)).reshape(T, n * m)
            gu += 2 * np.einsum("tji,j,tj->ti", Dk, self.wy2, r[:T])
        return (np.concatenate([Hx_upper, Pu, self.pat.Ps]) * self.pat.Pfac)[self.pat.Pperm]

    def qp_matrices(self, Pv, Av, *, upper: bool = False):
        """The full symmetric P (its upper triangle with ``upper``) and the A of a step's QP
        (scaled), from their values.

        Parameters
        ----------
        Pv : array_like
            The nonzero values of P's upper triangle, in the pattern's order.
        Av : array_like
            The nonzero values of A.
        upper : bool
            Return P's upper triangle only.

        Returns
        -------
        P, A : scipy.sparse.csc_matrix
        """
        P = self.pat.Pshape_csc.copy()
        P.data = np.asarray(Pv, dtype=float).copy()
        A = sp.csc_matrix((np.ones(self.pat.Arows.size), (self.pat.Arows, self.pat.Acols)),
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
                blocks = [(n, n + T * n, n), (self.pat.row_u, self.pat.row_u + T * m, m)]
                if self.du is not None:
                    blocks.append((self.pat.row_du, self.pat.row_du + T * m, m))
                if nb:
                    blocks.append((self.pat.row_xb, self.pat.row_xb + 3 * T * nb, 3 * nb))
                dual = y.copy()
                for a, b, w in blocks:
                    dual[a : b - w] = y[a + w : b]
            warm = (z, dual)
        return xp, up, warm

    def step(self, state: SLMPCState, x) -> tuple[np.ndarray, SLMPCState, StepRecord]:
        """u_t for the measured state x; returns (u, next state, record).

        Parameters
        ----------
        state : SLMPCState
            The controller's state.
        x : array_like, shape (n,)
            The measured state.

        Returns
        -------
        u : ndarray, shape (m,)
        state : SLMPCState
        record : StepRecord
        """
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
            if self.pat.hard and not res.status.ok:
                hi = hi.copy()
                hi[self.pat.slack_rows] = np.inf     # the hard bounds admit no point: soften them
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
                zprev = z / self.pat.scale
                step = zs - zprev
                big = float(np.max(np.abs(step)))
                if big > self.settings.trust_region:
                    zs = zprev + (self.settings.trust_region / big) * step
            z = zs * self.pat.scale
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
