"""The linear MPC's OSQP path: its sparse QP set up once, and the softened fallback.

Every constrained path of :class:`~idmpc.control.mpc.LinearMPC` falls back here when the
hard input and rate bounds contradict: the same QP with the rate rows softened (the exact
penalty ρ(δ + δ²)). Without numba (or with ``engine = "osqp"``) every sample is solved here:
each step changes only q, l and u of the QP (no refactorization) and warm-starts from the
previous solution shifted a stage.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from idmpc.errors import SolverError
from idmpc.qp import OSQPSolver, QPStatus
from idmpc.qp.stage import SparseQP

__all__ = ["OSQPPath"]


@dataclass
class QPSetup:
    """An OSQP setup of the step's sparse QP and the last solution (the warm start)."""

    qp: SparseQP
    solver: OSQPSolver
    z: np.ndarray | None = None
    dual: np.ndarray | None = None


class OSQPPath:
    """The sparse QP of one linear MPC on OSQP, hard and with the rate bounds softened.

    Parameters
    ----------
    stage : StageLQ
        The MPC's stage form.
    settings : MPCSettings
        Horizon, OSQP tolerances and iteration cap, the softening penalty.
    sample : callable
        ``sample(s0, d, R, u_prev) -> (x0, q, r, lg, ug)``: the sample's data of the stage form.
    stats : dict
        The controller's counters (solves, iterations, fallbacks, failures), updated here.
    n_states : int
        The prediction model's state size.
    rate : bool
        Whether the problem has rate bounds (the rows the fallback softens).
    """

    def __init__(self, stage, settings, sample, stats: dict, n_states: int, *, rate: bool):
        self.stage, self.settings, self.sample, self.stats = stage, settings, sample, stats
        self.n_states, self.rate = n_states, rate
        self._hard: QPSetup | None = None
        self._soft: QPSetup | None = None

    def fallback_stage(self):
        """The stage form with the rate rows marked to be softened (ρ(δ + δ²)) when the
        hard input and rate bounds contradict."""
        st = self.stage
        rows = st.rows if st.rows is not None else st.box_rows()
        soft_fb = rows.soft_fb.copy()
        rho1, rho2 = rows.rho1.copy(), rows.rho2.copy()
        if st.iu >= 0 and self.rate:
            rate = 1                       # the rate row follows the input row (stage_rows)
            soft_fb[:, rate] = 1
            rho1[:, rate] = rho2[:, rate] = self.settings.soft_penalty
        return replace(st, rows=replace(rows, soft_fb=soft_fb, rho1=rho1, rho2=rho2))

    def _setup(self, *, fallback: bool) -> QPSetup:
        s = self.settings
        qp = SparseQP(self.fallback_stage() if fallback else self.stage, fallback=fallback)
        x0, q, r, lg, ug = self.sample(np.zeros(self.n_states), 0.0, np.zeros(s.horizon), 0.0)
        qv, lv, uv = qp.vectors(x0, q, r, lg, ug)
        solver = OSQPSolver(qp.P, qv, qp.A, lv, uv, eps_abs=s.eps, eps_rel=s.eps, polish=s.polish,
                            max_iter=s.max_iter)
        return QPSetup(qp, solver)

    def qp_for(self, fallback: bool) -> QPSetup:
        """The hard QP's setup, or (``fallback``) the softened one's; each set up on first use."""
        if not fallback:
            if self._hard is None:
                self._hard = self._setup(fallback=False)
            return self._hard
        if self._soft is None:
            self._soft = self._setup(fallback=True)
        return self._soft

    def softened_or_fail(self, s0, d, R, u_prev, why: str, *, counted: bool = True) -> float:
        """u₀ of the softened QP; SolverError (saying ``why`` the hard one was left) if it fails."""
        res = self.solve_softened(s0, d, R, u_prev, counted=counted)
        if not res.status.ok:
            self.stats["failures"] += 1
            raise SolverError(f"MPC QP failed: {why}, softened QP {res.status.value}")
        return float(self._soft.qp.inputs(res.z)[0, 0])

    def solve_softened(self, s0, d, R, u_prev, *, counted: bool = True):
        """The step's QP with the rate bounds softened (OSQP), counted as a fallback."""
        if counted:
            self.stats["fallbacks"] += 1
        soft = self.qp_for(True)
        soft.solver.update(**dict(zip(("q", "l", "u"), soft.qp.vectors(*self.sample(s0, d, R, u_prev)),
                                      strict=True)))
        return soft.solver.solve()

    def solve(self, s0, d, R, u_prev) -> float:
        """u₀ of the sample's hard QP, warm-started; softened when infeasible; on a failure
        after the first sample, the previous plan's next input (counted in ``failures``)."""
        st = self.qp_for(False)
        q, l, u = st.qp.vectors(*self.sample(s0, d, R, u_prev))
        T = self.settings.horizon
        try:
            st.solver.update(q=q, l=l, u=u)
        except SolverError:
            self.stats["failures"] += 1
            if st.z is None:
                raise
            return float(st.qp.inputs(st.z)[min(1, T - 1), 0])
        if st.z is not None:
            st.solver.warm_start(*st.qp.shifted(st.z, st.dual))
        res = st.solver.solve()
        self.stats["solves"] += 1
        self.stats["iterations"] += res.iterations
        if res.status is QPStatus.PRIMAL_INFEASIBLE:
            res = self.solve_softened(s0, d, R, u_prev)
            if res.status.ok:
                return float(self._soft.qp.inputs(res.z)[0, 0])
        if not res.status.ok:
            self.stats["failures"] += 1
            if st.z is None:
                raise SolverError(f"MPC QP failed at the first step: {res.status.value}")
            # the previous plan's next input
            return float(st.qp.inputs(st.z)[min(1, T - 1), 0])
        st.z, st.dual = res.z.copy(), res.dual.copy()
        return float(st.qp.inputs(res.z)[0, 0])
