"""The linear MPC's QPs on the compiled Riccati solvers (the ``kernel`` path).

Input and rate bounds go to the active set (:func:`idmpc.qp.active_set.solve_lq`, through
:func:`idmpc.control._loop.lq_mpc_sample`), output bounds to the interior point
(:func:`idmpc.qp.ipm.solve_lq_ipm`); each is warm-started from the previous sample's plan
(and working set or multipliers) moved one stage. A sample whose hard bounds contradict is
solved again by :class:`~idmpc.control.mpc_osqp.OSQPPath` with the rate bounds softened.
"""

from __future__ import annotations

import numpy as np

from idmpc.control._loop import lq_mpc_closed_loop, lq_mpc_sample
from idmpc.qp.ipm import ipm_workspace, solve_lq_ipm
from idmpc.qp.riccati import LQ_CAPPED, LQ_INFEASIBLE, LQ_SOLVED, lq_workspace

__all__ = ["KernelPath"]


class KernelPath:
    """The compiled path of one linear MPC.

    Parameters
    ----------
    stage : StageLQ
        The MPC's stage form.
    settings : MPCSettings
        The iteration cap.
    pm : PredictionModel
        The prediction form (its output map C and memory update, for the compiled loop).
    sample : callable
        ``sample(s0, d, R, u_prev) -> (x0, q, r, lg, ug)``: the sample's data of the stage
        form, written into ``buffers``.
    buffers : (ndarray, ndarray, ndarray)
        x0 (nx,), q (T+1, nx), r (T, 1): the buffers ``sample`` writes (the compiled sample
        writes them itself).
    ur_gain : float
        The steady-state input target's gain (0: none).
    stats : dict
        The controller's counters (solves, iterations, fallbacks), updated here.
    osqp : OSQPPath
        The fallback with softened rate bounds.
    """

    def __init__(self, stage, settings, pm, sample, buffers, ur_gain: float, stats: dict, osqp):
        self.stage, self.settings, self.pm, self.sample = stage, settings, pm, sample
        self.x0, self.q, self.r = buffers
        self.ur_gain, self.stats, self.osqp = float(ur_gain), stats, osqp
        T, nx, m = stage.T, stage.nx, stage.m
        # the plan, the working set or the interior point's multipliers, the workspaces
        self.buffers = {"x": np.zeros((T + 1, nx)), "u": np.zeros((T, m)), "Wb": np.zeros((T, m), np.int64),
                        "Wr": np.zeros((T, m), np.int64), "ws": lq_workspace(T, nx, m), "started": False}
        if stage.rows is not None:
            self.buffers["iw"] = ipm_workspace(T, nx, m, stage.rows.lg.shape[1])

    def solve(self, s0, d, R, u_prev) -> float:
        """The sample's input u_k.

        Parameters
        ----------
        s0 : ndarray
            The prediction model's state.
        d : float
            The output disturbance estimate.
        R : ndarray, shape (T,)
            The reference preview.
        u_prev : float
            The previous input.

        Returns
        -------
        float
        """
        if self.stage.rows is not None:
            return self._solve_ipm(s0, d, R, u_prev)
        p, st = self.buffers, self.stage
        u, Wb, Wr = p["u"], p["Wb"], p["Wr"]
        status, it = lq_mpc_sample(
            np.asarray(s0, float), float(u_prev), float(d), np.asarray(R, float), self.pm.C, self.ur_gain,
            p["started"], self.x0, st.A, st.B, st.c, st.Q, st.M, st.R, self.q, self.r, st.lo, st.hi,
            st.dlo, st.dhi, st.iu, u, p["x"], Wb, Wr, p["ws"], self.settings.max_iter)
        self.stats["solves"] += 1
        self.stats["iterations"] += it
        if status == LQ_SOLVED or status == LQ_CAPPED:
            p["started"] = True
            return float(u[0, 0])
        # contradicting hard bounds (or a singular problem): OSQP with softened rate bounds
        Wb[:] = 0
        Wr[:] = 0
        return self.osqp.softened_or_fail(s0, d, R, u_prev, f"kernel status {status}")

    def _solve_ipm(self, s0, d, R, u_prev) -> float:
        """The sample on the compiled interior point (output bounds), warm-started from the
        previous sample's plan and multipliers shifted a stage."""
        p, st = self.buffers, self.stage
        rows = st.rows
        x0, q, r, lg, ug = self.sample(s0, d, R, u_prev)
        u = p["u"]
        started = p["started"]
        if started:   # the previous plan, one stage on
            u[:-1] = u[1:].copy()
        args = (x0, st.A, st.B, st.c, st.Q, st.M, st.R, q, r, rows.Gx, rows.Gu, lg, ug)
        status, it = solve_lq_ipm(*args, rows.soft, rows.rho1, rows.rho2, p["x"], u, p["ws"], p["iw"],
                                  self.settings.max_iter, 1e-9, 1e-2 if started else 0.0, 1 if started else 0)
        self.stats["solves"] += 1
        self.stats["iterations"] += it
        if status == LQ_INFEASIBLE:   # contradicting hard input and rate rows: soften the rate
            fb = self.osqp.fallback_stage().rows
            self.stats["fallbacks"] += 1
            status, it2 = solve_lq_ipm(*args, fb.soft_fb | fb.soft, fb.rho1, fb.rho2, p["x"], u, p["ws"],
                                       p["iw"], self.settings.max_iter, 1e-9, 0.0, 0)
            self.stats["iterations"] += it2
            p["started"] = False      # the multipliers belong to the softened rows
            if status in (LQ_SOLVED, LQ_CAPPED):
                return float(u[0, 0])
        elif status in (LQ_SOLVED, LQ_CAPPED):
            p["started"] = True
            return float(u[0, 0])
        p["started"] = False
        u[:] = 0.0
        return self.osqp.softened_or_fail(s0, d, R, u_prev, f"interior point status {status}",
                                          counted=False)

    def closed_loop(self, A0, B0, C0, r, v, scale):
        """The whole closed loop in one compiled call (the active set; a fresh plan).

        Parameters
        ----------
        A0, B0, C0 : ndarray
            The true system's state-space matrices (discrete).
        r : ndarray, shape (N,)
            The reference.
        v : ndarray, shape (N,)
            The output disturbance (noise filtered by H₀).
        scale : float
            The output scale of the divergence test (a loop whose output leaves it is
            unstable and stops).

        Returns
        -------
        tuple or None
            (y (N,), u (N,), stable), or None when a QP of the loop was infeasible or failed
            or the problem has output bounds: the caller then runs it sample by sample.
        """
        if self.stage.rows is not None:
            return None
        p, pm, st = self.buffers, self.pm, self.stage
        N = v.shape[0]
        y, u = np.full(N, np.inf), np.full(N, np.inf)
        p["u"][:] = 0.0
        p["Wb"][:] = 0
        p["Wr"][:] = 0
        code, k, it = lq_mpc_closed_loop(
            A0, B0, C0, v, r, pm.Sm, pm.Sy, pm.Dm, float(pm.Dy), pm.Am, pm.Bmy, pm.Bmu, int(pm.uprev),
            pm.C, self.ur_gain, float(scale), self.x0, st.A, st.B, st.c, st.Q, st.M, st.R, self.q,
            self.r, st.lo, st.hi, st.dlo, st.dhi, st.iu, p["u"], p["x"], p["Wb"], p["Wr"], p["ws"],
            self.settings.max_iter, y, u)
        p["started"] = False
        if code == 2:
            return None
        self.stats["solves"] += k
        self.stats["iterations"] += it
        return y, u, code == 0
