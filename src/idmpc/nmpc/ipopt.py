"""The reference: full nonlinear MPC by CasADi + IPOPT, multiple shooting (theory §8).

Same discrete model (RK4 with the controller's substeps), same cost (without
Gauss–Newton: the exact nonlinear output cost), same bounds as the SLMPC, solved
to convergence every sample and warm-started from the shifted solution. Imported
lazily: only this module needs IPOPT.
"""

from __future__ import annotations

import time

import numpy as np

from idmpc.errors import NotFiniteError
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.problem import mpc_problem
from idmpc.nmpc.records import SLMPCState, StepRecord, plan_fault
from idmpc.status import Status, from_ipopt

__all__ = ["IpoptMPC"]


class IpoptMPC:
    """Nonlinear MPC with IPOPT; the same ``initial_state`` / ``step`` interface as SLMPC.

    Parameters
    ----------
    plant : Plant
        The plant (its model is the controller's).
    settings : NMPCSettings
        The MPC's settings.
    tol : float
        IPOPT's tolerance.
    max_iter : int
        IPOPT's iteration cap per sample.
    """

    engine = "ipopt"
    engine_note = ""
    load_seconds = None

    def __init__(self, plant, settings, *, tol: float = 1e-8, max_iter: int = 500):
        import casadi as ca

        self.plant, self.settings = plant, settings
        s = settings
        n, m, T = plant.n, plant.m, int(s.horizon)
        self.n, self.m, self.T = n, m, T
        # the problem every engine reads: weights, terminal cost, bounds and scaling
        self.problem = pb = mpc_problem(plant, settings)
        self.P_T, sx, su = pb.P, pb.x_scale, pb.u_scale
        F = rk4_function(plant, s.Ts, s.substeps)
        X = ca.MX.sym("X", n, T + 1)
        U = ca.MX.sym("U", m, T)
        x0 = ca.MX.sym("x0", n)
        up = ca.MX.sym("up", m)
        ref = ca.MX.sym("ref", n, T + 1)
        yref = ca.MX.sym("yref", len(s.output_weight) if s.output_weight is not None else 0, T + 1)
        J, g = _tracking(plant, pb, s, F, X, U, x0, up, ref, yref)
        if s.du_bounds is not None:
            du_all = ca.horzcat(U[:, 0] - up, U[:, 1:] - U[:, :-1])
            g.append(ca.vec(du_all))
        ib = pb.bounded_states
        hard = s.state_bound_penalty == "hard"
        nb = 0 if hard else ib.size      # hard bounds are bounds on X (stages 1…T), no slacks
        S = ca.MX.sym("S", nb, T)
        rho = s.state_bound_weight
        linear = 0.0 if s.state_bound_penalty == "quadratic" else 1.0
        if nb:  # soft state bounds, the same penalty as the SLMPC's: ρ(s̃² + s̃) ("exact") or
            #     ρ s̃² ("quadratic"), s̃ = s/scale
            sb = sx[ib]
            for k in range(T):
                sk = S[:, k] / sb
                J += rho * (ca.sumsqr(sk) + linear * ca.sum1(sk))
                g.append(X[ib.tolist(), k + 1] - S[:, k])
                g.append(X[ib.tolist(), k + 1] + S[:, k])
        # the general rows (linear constraints, terminal bounds), hard or with one slack each
        # and the output bounds on h(x_k, u_k) itself (the QP engines linearize it)
        gen = [(ca.mtimes(ca.DM(cx).T, X[:, k]) + (ca.mtimes(ca.DM(du_).T, U[:, k]) if k < T else 0),
                lo, hi, unit) for k, cx, du_, lo, hi, unit in pb.general_rows()]
        ys = {}
        for k, a, lo, hi in pb.output_rows():
            if k not in ys:
                ys[k] = plant.h(X[:, k], U[:, k] if k < T else None)
            gen.append((ys[k][a], lo, hi, 1.0))
        ngr = 0 if hard else len(gen)
        SG = ca.MX.sym("SG", ngr)
        sg = np.array([row[3] for row in gen], float)
        gen_lo, gen_hi = [], []
        for j, (expr, lo, hi, _) in enumerate(gen):
            if hard:
                g.append(expr)
                gen_lo.append(lo)
                gen_hi.append(hi)
            else:
                sj = SG[j] / sg[j]
                J += rho * (sj**2 + linear * sj)
                g += [expr - SG[j], expr + SG[j]]
                gen_lo += [-np.inf, lo]
                gen_hi += [hi, np.inf]
        # decision variables scaled to order one: X = Xs · sx, U = Us · su, S = Ss · sb
        Xs = ca.MX.sym("Xs", n, T + 1)
        Us = ca.MX.sym("Us", m, T)
        Ss = ca.MX.sym("Ss", nb, T)
        SGs = ca.MX.sym("SGs", ngr)
        subst = ca.Function("sub", [X, U, S, SG, x0, up, ref, yref], [J, ca.vertcat(*g)])
        Xr = Xs * np.tile(sx[:, None], (1, T + 1))
        Ur = Us * np.tile(su[:, None], (1, T))
        Sr = Ss * np.tile(sx[ib][:, None], (1, T)) if nb else Ss
        SGr = SGs * sg if ngr else SGs
        Jw, gw = subst(Xr, Ur, Sr, SGr, x0, up, ref, yref)
        wvar = ca.vertcat(ca.vec(Xs), ca.vec(Us), ca.vec(Ss), SGs)
        nlp = {"x": wvar, "p": ca.vertcat(x0, up, ca.vec(ref), ca.vec(yref)), "f": Jw, "g": gw}
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": tol, "ipopt.max_iter": max_iter,
                "ipopt.sb": "yes", "ipopt.warm_start_init_point": "yes"}
        self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._ng_dyn = n * (T + 1)
        self._lbx, self._ubx, self._lbg, self._ubg = _bounds(pb, s, n, m, T, nb, ngr, gen_lo, gen_hi)
        self._nb, self._ngr = nb, ngr
        self._sx, self._su = sx, su
        self.stats = {"steps": 0, "qp_failures": 0, "fallbacks": 0}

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
        return SLMPCState(np.tile(x0, (self.T + 1, 1)), np.tile(up, (self.T, 1)), up)

    def step(self, state: SLMPCState, x):
        """u_t for the measured state x: the NLP solved from the shifted previous solution.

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
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(-1)
        n, m, T = self.n, self.m, self.T
        xp = np.vstack([state.x_plan[1:], state.x_plan[-1:]]) if state.k else state.x_plan.copy()
        up = np.vstack([state.u_plan[1:], state.u_plan[-1:]]) if state.k else state.u_plan.copy()
        xp[0] = x
        ref = self.problem.references(xp)
        s = self.settings
        if s.output_weight is not None:
            yref = np.array([s.output_reference((state.k + j) * s.Ts) for j in range(T + 1)]).T
        else:
            yref = np.zeros((0, T + 1))
        w0 = np.concatenate([(xp / self._sx).ravel(), (up / self._su).ravel(),
                             np.zeros(self._nb * T + self._ngr)])
        par = np.concatenate([x, state.u_prev, ref.ravel(), yref.T.ravel()])
        # CasADi vec is column-major: X (n, T+1) → stage-major order = xp.ravel() (row-major of (T+1, n))
        res = self._solver(x0=w0, p=par, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        st = self._solver.stats()
        ok = st.get("success", False)
        wv = np.asarray(res["x"]).ravel()
        X = (wv[: n * (T + 1)].reshape(T + 1, n)) * self._sx
        U = (wv[n * (T + 1) : n * (T + 1) + m * T].reshape(T, m)) * self._su
        raw = str(st.get("return_status", ""))
        status, why = from_ipopt(raw, ok), plan_fault(X, U, self.plant.x_scale)
        if why:     # IPOPT's word, but not a plan to act on
            ok, status, raw = False, Status.DIVERGED, f"{raw}: {why}"
        self.stats["steps"] += 1
        if not ok:
            self.stats["qp_failures"] += 1
        u = np.clip(U[0] if np.all(np.isfinite(U[0])) else state.u_prev, *self.plant.u_bounds)
        dt = time.perf_counter() - t0
        rec = StepRecord(status, int(st.get("iter_count", 0)), 0, 0.0, dt, dt, not ok, X, U, detail=raw)
        return u, SLMPCState(X, U, u, None, None, state.k + 1), rec


def _tracking(plant, pb, s, F, X, U, x0, up, ref, yref):
    """The tracking cost of the NLP over the horizon and its dynamics equalities (the
    initial state first), in CasADi symbols."""
    import casadi as ca

    T = U.shape[1]
    J = 0
    g = [X[:, 0] - x0]
    for k in range(T):
        e = X[:, k] - ref[:, k]
        J += ca.mtimes([e.T, pb.Q, e]) + ca.mtimes([U[:, k].T, pb.R, U[:, k]])
        if pb.has_cross:
            J += 2 * ca.mtimes([e.T, pb.S, U[:, k]])
        du = U[:, k] - (up if k == 0 else U[:, k - 1])
        J += ca.mtimes([du.T, pb.R_rate, du])
        g.append(X[:, k + 1] - F(X[:, k], U[:, k]))
    eT = X[:, T] - ref[:, T]
    J += ca.mtimes([eT.T, pb.P, eT])
    if s.output_weight is not None:
        wy = np.asarray(s.output_weight, float)
        for k in pb.output_cost_stages:
            yk = plant.h(X[:, k], U[:, k] if k < T else None)
            J += ca.sumsqr(wy * (yk - yref[:, k]))
    return J, g


def _bounds(pb, s, n: int, m: int, T: int, nb: int, ngr: int, gen_lo, gen_hi):
    """(lbx, ubx, lbg, ubg) of the scaled NLP: inputs (and hard state bounds) on the
    variables; rates, soft state bounds and the general rows on the constraints, in the
    order the constraints are built."""
    sx, su, ib = pb.x_scale, pb.u_scale, pb.bounded_states
    lbx = np.concatenate([np.full(n * (T + 1), -np.inf), np.tile(pb.u_lower / su, T), np.zeros(nb * T + ngr)])
    ubx = np.concatenate([np.full(n * (T + 1), np.inf), np.tile(pb.u_upper / su, T),
                          np.full(nb * T + ngr, np.inf)])
    if s.state_bound_penalty == "hard" and ib.size:
        lo_x = np.full((T + 1, n), -np.inf)
        hi_x = np.full((T + 1, n), np.inf)
        lo_x[1:, ib], hi_x[1:, ib] = pb.x_lower[ib], pb.x_upper[ib]
        lbx[: n * (T + 1)] = (lo_x / sx).ravel()
        ubx[: n * (T + 1)] = (hi_x / sx).ravel()
    n_dyn = n * (T + 1)
    n_du = T * m if s.du_bounds is not None else 0
    ng = n_dyn + n_du + 2 * nb * T + len(gen_lo)
    lbg, ubg = np.zeros(ng), np.zeros(ng)
    if gen_lo:
        lbg[ng - len(gen_lo):], ubg[ng - len(gen_lo):] = gen_lo, gen_hi
    if s.du_bounds is not None:
        lbg[n_dyn : n_dyn + n_du] = np.tile(s.du_bounds[0], T)
        ubg[n_dyn : n_dyn + n_du] = np.tile(s.du_bounds[1], T)
    if nb:
        lo_b, hi_b = pb.x_lower[ib], pb.x_upper[ib]
        a, b = n_dyn + n_du, n_dyn + n_du + 2 * nb * T
        lbg[a:b] = np.tile(np.concatenate([np.full(nb, -np.inf), lo_b]), T)
        ubg[a:b] = np.tile(np.concatenate([hi_b, np.full(nb, np.inf)]), T)
    return lbx, ubx, lbg, ubg
