"""The OSQP backend: set up once, update numbers in place, warm-start, solve again.

    minimize ½ zᵀ P z + qᵀ z   subject to   l ≤ A z ≤ u

The sparsity patterns of P and A are fixed at construction; later solves may
change q, l, u (no refactorization) and the nonzero values of P and A in their
original CSC order (refactorization, same pattern).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from idmpc import _interrupt
from idmpc.errors import DimensionError, SolverError
from idmpc.qp.status import QPStatus

__all__ = ["OSQPSolver", "QPResult"]


def _status_map():
    import osqp

    S = osqp.SolverStatus
    return {
        S.OSQP_SOLVED: QPStatus.SOLVED,
        S.OSQP_SOLVED_INACCURATE: QPStatus.INACCURATE,
        S.OSQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QPStatus.PRIMAL_INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE_INACCURATE: QPStatus.DUAL_INFEASIBLE,
        S.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITERATIONS,
        S.OSQP_TIME_LIMIT_REACHED: QPStatus.TIME_LIMIT,
        S.OSQP_NON_CVX: QPStatus.NON_CONVEX,
        S.OSQP_SIGINT: QPStatus.INTERRUPTED,
    }


@dataclass(frozen=True)
class QPResult:
    """A QP solution in idmpc's terms.

    Attributes
    ----------
    status : QPStatus
    z : ndarray, shape (n,)
        Primal solution (NaN when not ``status.ok``).
    dual : ndarray, shape (m,)
        Multipliers of l ≤ A z ≤ u (positive on active upper bounds).
    objective : float
    iterations : int
    solve_seconds : float
        Wall time of the solve call, measured here.
    """

    status: QPStatus
    z: np.ndarray
    dual: np.ndarray
    objective: float
    iterations: int
    solve_seconds: float


class OSQPSolver:
    """A reusable OSQP problem with fixed sparsity.

    Parameters
    ----------
    P : sparse or array, shape (n, n)
        Upper triangle is used (OSQP convention); must be PSD.
    q : array, shape (n,)
    A : sparse or array, shape (m, n)
    l, u : arrays, shape (m,)
        Use ±inf for absent bounds.
    eps_abs, eps_rel : float
        Tolerances.
    max_iter : int
    polish : bool
        Polish the solution (active-set refinement).
    warm_start : bool
        Start each solve from the last solution (or from :meth:`warm_start`'s point).
    **settings
        Further OSQP settings (e.g. ``adaptive_rho``, ``rho``, ``scaling``).
    """

    def __init__(self, P, q, A, l, u, *, eps_abs: float = 1e-8, eps_rel: float = 1e-8,
                 max_iter: int = 20000, polish: bool = True, warm_start: bool = True,
                 **settings):
        import osqp

        P = sp.csc_matrix(sp.triu(sp.csc_matrix(P)), dtype=float)
        A = sp.csc_matrix(A, dtype=float)
        n, m = P.shape[0], A.shape[0]
        q, l, u = (np.asarray(v, dtype=float) for v in (q, l, u))
        if A.shape[1] != n or q.shape != (n,) or l.shape != (m,) or u.shape != (m,):
            raise DimensionError(
                f"QP dimensions disagree: P {P.shape}, q {q.shape}, A {A.shape}, l {l.shape}, "
                f"u {u.shape}"
            )
        P.sort_indices()
        A.sort_indices()
        self.P, self.A = P, A
        self.n, self.m = n, m
        self._solver = osqp.OSQP()
        self._solver.setup(P, q, A, np.maximum(l, -osqp.constant("OSQP_INFTY")),
                           np.minimum(u, osqp.constant("OSQP_INFTY")), verbose=False,
                           eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter,
                           polishing=polish, warm_starting=warm_start, **settings)
        self._map = _status_map()
        self._inf = osqp.constant("OSQP_INFTY")
        self._alpha = float(settings.get("alpha", 1.6))
        self._l = np.maximum(l, -self._inf)
        self._u = np.minimum(u, self._inf)

    def update(self, *, q=None, l=None, u=None, Px=None, Ax=None) -> None:
        """Change vectors (no refactorization) or nonzero values (same pattern).

        Parameters
        ----------
        q : array_like, optional
            The linear cost.
        l, u : array_like, optional
            The constraints' lower and upper bounds (±inf allowed).
        Px : array_like, optional
            The nonzeros of P's upper triangle.
        Ax : array_like, optional
            The nonzeros of A.
        """
        kwargs = {}
        if q is not None:
            kwargs["q"] = np.asarray(q, dtype=float)
            if not np.all(np.isfinite(kwargs["q"])):
                raise SolverError("QP update: q has non-finite entries (the model or state is not finite)")
        if l is not None:
            kwargs["l"] = np.maximum(np.asarray(l, dtype=float), -self._inf)
        if u is not None:
            kwargs["u"] = np.minimum(np.asarray(u, dtype=float), self._inf)
        # OSQP rejects invalid data with a printed message and keeps the old data: check
        # here so that a bad update is an error, never a silently stale solve
        lo = kwargs.get("l", self._l)
        hi = kwargs.get("u", self._u)
        if not (lo <= hi).all():  # also False where either is NaN
            raise SolverError("QP update: bounds are NaN or lower > upper")
        self._l, self._u = lo, hi
        for key in ("Px", "Ax"):
            val = Px if key == "Px" else Ax
            if val is not None and not np.all(np.isfinite(np.asarray(val, dtype=float))):
                raise SolverError(f"QP update: {key} has non-finite entries")
        if Px is not None:
            kwargs["Px"] = np.asarray(Px, dtype=float)
        if Ax is not None:
            kwargs["Ax"] = np.asarray(Ax, dtype=float)
        if kwargs:
            self._solver.update(**kwargs)

    def warm_start(self, z=None, dual=None) -> None:
        """Start the next solve from (z, dual).

        Parameters
        ----------
        z : array_like, optional
            The primal start.
        dual : array_like, optional
            The dual start.
        """
        kw = {}
        if z is not None:
            kw["x"] = np.asarray(z, dtype=float)
        if dual is not None:
            kw["y"] = np.asarray(dual, dtype=float)
        if kw:
            self._solver.warm_start(**kw)

    def solve(self) -> QPResult:
        """Solve and translate the status.

        A solve that hits the iteration cap is retried once from where it stopped without
        over-relaxation (alpha = 1): on degenerate MPC QPs (several bounds active at once)
        OSQP's default alpha = 1.6 was seen to stall for 200 000 iterations where alpha = 1
        converges in under 1000.

        Returns
        -------
        QPResult
            idmpc's status, the primal and dual solution, the objective, the iterations and the time.
        """
        t0 = time.perf_counter()
        res = self._solver.solve(raise_error=False)  # statuses are translated, not raised
        status = self._map.get(res.info.status_val, QPStatus.ERROR)
        iters = int(res.info.iter)
        if status is QPStatus.MAX_ITERATIONS:
            self._solver.warm_start(x=res.x, y=res.y)
            self._solver.update_settings(alpha=1.0)
            res = self._solver.solve(raise_error=False)
            self._solver.update_settings(alpha=self._alpha)
            status = self._map.get(res.info.status_val, QPStatus.ERROR)
            iters += int(res.info.iter)
        dt = time.perf_counter() - t0
        if status is QPStatus.INTERRUPTED:    # OSQP caught the Ctrl-C itself: pass it on
            _interrupt.deliver("SIGINT")
        return QPResult(status, res.x, res.y, float(res.info.obj_val), iters, dt)
