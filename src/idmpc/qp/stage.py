"""An LQ problem in stage form, and the two other forms engines without a Riccati solver need.

The stage form is what :func:`idmpc.qp.active_set.solve_lq` (input boxes and rates, active
set) and :func:`idmpc.qp.ipm.solve_lq_ipm` (general rows, interior point) solve:

    min  Σ_{k<T} ½ x_kᵀ Q_k x_k + x_kᵀ M_k u_k + ½ u_kᵀ R_k u_k + q_kᵀ x_k + r_kᵀ u_k
         + ½ x_Tᵀ Q_T x_T + q_Tᵀ x_T  +  Σ_{soft rows} ρ1 e + ρ2 e²
    s.t. x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 given,
         lo_k ≤ u_k ≤ hi_k,   dlo ≤ u_k − x_k[iu] ≤ dhi        (boxes; iu < 0: no rate)
         lg_k ≤ Gx_k x_k + Gu_k u_k ≤ ug_k                      (rows, when given: they
                                                                 then hold the boxes too)

Two derived forms, each written once here:

* :func:`condense` — the inputs alone, U = (u_0 … u_{T−1}): ½ Uᵀ H U + Uᵀ g(x_0, q, r),
  from which the unconstrained minimizer's gains follow (a linear feedback law);
* :class:`SparseQP` — the sparse QP in z = (x_1 … x_T, u_0 … u_{T−1}, e) that OSQP and
  Clarabel take, its per-sample vectors and the shifted warm start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["SparseQP", "StageLQ", "StageRows", "condense", "predict", "riccati_conditioning"]


@dataclass(frozen=True, eq=False)
class StageRows:
    """General stage rows lg ≤ Gx x_k + Gu u_k ≤ ug_k, k = 0…T (Gu_T is not read).

    Attributes
    ----------
    Gx : (T+1, nc, nx), Gu : (T+1, nc, m)
    lg, ug : (T+1, nc)
        Sides, ±inf where absent (a row with both infinite is unused at that stage).
    soft : (T+1, nc) int64
        1: the row may be violated by e ≥ 0 at the cost ρ1 e + ρ2 e².
    soft_fb : (T+1, nc) int64
        The rows softened when the hard problem admits no point (the fallback).
    rho1, rho2 : (T+1, nc)
        The penalty of a soft (or softened) row.
    """

    Gx: np.ndarray
    Gu: np.ndarray
    lg: np.ndarray
    ug: np.ndarray
    soft: np.ndarray
    soft_fb: np.ndarray
    rho1: np.ndarray
    rho2: np.ndarray


@dataclass(frozen=True, eq=False)
class StageLQ:
    """The fixed data of an LQ problem in stage form (module docstring); the per-sample
    data (x_0, q, r and the rows' sides) are passed where it is solved.

    Attributes
    ----------
    A : (T, nx, nx), B : (T, nx, m), c : (T, nx)
    Q : (T+1, nx, nx), M : (T, nx, m), R : (T, m, m)
        Stage Hessian blocks (the ½ convention above).
    lo, hi : (T, m)
        Input boxes (±inf where absent).
    dlo, dhi : (m,)
        Rate bounds on u_k − x_k[iu : iu + m] (±inf where absent).
    iu : int
        Where the previous input sits in the state; −1 when the problem has no rate.
    rows : StageRows or None
        General rows (the interior point's form, which includes the boxes and rates).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Q: np.ndarray
    M: np.ndarray
    R: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dlo: np.ndarray
    dhi: np.ndarray
    iu: int
    rows: StageRows | None = None

    @property
    def T(self) -> int:
        return self.B.shape[0]

    @property
    def nx(self) -> int:
        return self.B.shape[1]

    @property
    def m(self) -> int:
        return self.B.shape[2]

    def box_rows(self) -> StageRows:
        """The boxes and rates as hard rows (what the sparse form reads when ``rows`` is
        None)."""
        T, nx, m = self.T, self.nx, self.m
        rate = self.iu >= 0 and bool(np.any(np.isfinite(self.dlo)) or np.any(np.isfinite(self.dhi)))
        nc = m * (2 if rate else 1)
        Gx, Gu = np.zeros((T + 1, nc, nx)), np.zeros((T + 1, nc, m))
        lg, ug = np.full((T + 1, nc), -np.inf), np.full((T + 1, nc), np.inf)
        for a in range(m):
            Gu[:T, a, a] = 1.0
            lg[:T, a], ug[:T, a] = self.lo[:, a], self.hi[:, a]
            if rate:
                Gu[:T, m + a, a], Gx[:T, m + a, self.iu + a] = 1.0, -1.0
                lg[:T, m + a], ug[:T, m + a] = self.dlo[a], self.dhi[a]
        zeros = np.zeros((T + 1, nc))
        return StageRows(Gx, Gu, lg, ug, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros.copy())


def _prediction(lq: StageLQ):
    """X = Φ x_0 + Γ U + ψ over stages 0…T, stage-major: Φ (T+1, nx, nx), Γ (T+1, nx, Tm),
    ψ (T+1, nx)."""
    T, nx, m = lq.T, lq.nx, lq.m
    A, B = lq.A, lq.B
    Phi = np.empty((T + 1, nx, nx))
    Phi[0] = np.eye(nx)
    Gam = np.zeros((T + 1, nx, T * m))
    psi = np.zeros((T + 1, nx))
    if (A == A[0]).all() and (B == B[0]).all():
        # time-invariant (the linear MPC): Γ is block Toeplitz in A^l B, one power each
        AB = np.empty((T, nx, m))
        AB[0] = B[0]
        for k in range(T):
            Phi[k + 1] = A[0] @ Phi[k]
            if k + 1 < T:
                AB[k + 1] = A[0] @ AB[k]
        for i in range(T):                   # input i reaches stages i+1…T
            Gam[i + 1 :, :, i * m : (i + 1) * m] = AB[: T - i]
    else:
        for k in range(T):
            Phi[k + 1] = A[k] @ Phi[k]
            Gam[k + 1] = A[k] @ Gam[k]
            Gam[k + 1, :, k * m : (k + 1) * m] = B[k]
    if lq.c.any():
        for k in range(T):
            psi[k + 1] = A[k] @ psi[k] + lq.c[k]
    return Phi, Gam, psi


def predict(lq: StageLQ, x0, U) -> np.ndarray:
    """The states x_0 … x_T (T+1, nx) of the dynamics for the inputs U (T m,) from x_0."""
    Phi, Gam, psi = _prediction(lq)
    return Phi @ np.asarray(x0, float) + Gam @ np.asarray(U, float) + psi


def condense(lq: StageLQ):
    """The problem in the inputs alone: J = ½ Uᵀ H U + Uᵀ (Gx0 x_0 + Gq q + r + g0) + const.

    Parameters
    ----------
    lq : StageLQ

    Returns
    -------
    H : (Tm, Tm)
        The condensed Hessian (positive definite when the problem is well posed).
    Gx0 : (Tm, nx)
    Gq : (Tm, (T+1) nx)
        Maps q stacked over stages 0…T.
    g0 : (Tm,)
        The affine terms c_k's contribution.

    The unconstrained minimizer is U* = −H⁻¹ (Gx0 x_0 + Gq q + r + g0), r stacked.
    """
    T, nx, m = lq.T, lq.nx, lq.m
    Phi, Gam, psi = _prediction(lq)
    # W = Γᵀ Q_blockdiag + M_blockdiagᵀ (∂²J/∂U∂X), stage by stage without the big blocks
    W = np.einsum("kaj,kab->jkb", Gam, lq.Q)              # (Tm, T+1, nx)
    for k in range(T):
        W[k * m : (k + 1) * m, k, :] += lq.M[k].T
    W = W.reshape(T * m, (T + 1) * nx)
    G2 = Gam.reshape((T + 1) * nx, T * m)
    H = W @ G2
    GM = np.einsum("kaj,kab->jkb", Gam[:T], lq.M).reshape(T * m, T * m)   # Γᵀ M_blockdiag
    H += GM
    for k in range(T):
        H[k * m : (k + 1) * m, k * m : (k + 1) * m] += lq.R[k]
    H = 0.5 * (H + H.T)
    return H, W @ Phi.reshape(-1, nx), G2.T, W @ psi.ravel()


def riccati_conditioning(lq: StageLQ) -> float:
    """How well posed the unconstrained problem is: min_k λ_min(R̃_k) / max_k λ_max(R̃_k)
    over the reduced input Hessians R̃_k = R_k + B_kᵀ P_{k+1} B_k of the backward Riccati
    recursion (0: singular). For a convex problem the condensed Hessian is positive
    definite exactly when every R̃_k is, and its condition is of the order of the inverse
    of this ratio; it costs T small factorizations instead of condensing.
    """
    P = lq.Q[lq.T]
    lo, hi = np.inf, 0.0
    for k in range(lq.T - 1, -1, -1):
        A, B = lq.A[k], lq.B[k]
        PB = P @ B
        Rt = lq.R[k] + B.T @ PB
        St = lq.M[k].T + PB.T @ A
        if Rt.shape[0] == 1:        # one input (the linear MPC): scalars, no LAPACK calls
            r = float(Rt[0, 0])
            if not (r > 0.0 and np.isfinite(r)):
                return 0.0
            lo, hi = min(lo, r), max(hi, r)
            P = lq.Q[k] + A.T @ P @ A - St.T @ (St / r)
            continue
        ev = np.linalg.eigvalsh(Rt)
        if not (ev[0] > 0.0 and np.isfinite(ev[-1])):
            return 0.0
        lo, hi = min(lo, ev[0]), max(hi, ev[-1])
        P = lq.Q[k] + A.T @ P @ A - St.T @ np.linalg.solve(Rt, St)
    return float(lo / hi)


@dataclass(frozen=True, eq=False)
class _Row:
    stage: np.ndarray       # stage k of each QP row of the rows' block
    index: np.ndarray       # row r of StageRows
    side: np.ndarray        # 0 both sides (hard), 1 lower with +e, 2 upper with −e


class SparseQP:
    """The sparse QP of a :class:`StageLQ` in z = (x_1 … x_T, u_0 … u_{T−1}, e).

    P, the constraint matrix and the slack penalties are fixed; :meth:`vectors` gives a
    sample's (q, l, u) from x_0, the linear terms and the rows' sides, so an OSQP setup
    is reused without refactorization. One slack e ≥ 0 serves both sides of a soft row.

    Parameters
    ----------
    lq : StageLQ
    fallback : bool
        Soften the rows marked ``soft_fb`` as well (the problem solved when the hard
        one admits no point).
    """

    def __init__(self, lq: StageLQ, *, fallback: bool = False):
        T, nx, m = lq.T, lq.nx, lq.m
        rows = lq.rows if lq.rows is not None else lq.box_rows()
        self.lq, self.rows = lq, rows
        soft = rows.soft | (rows.soft_fb if fallback else 0)
        nc = rows.lg.shape[1]
        used = np.isfinite(rows.lg) | np.isfinite(rows.ug)
        used[0] &= np.any(rows.Gu[0] != 0, axis=1)     # rows on the measured x_0 alone are constants
        self.x_of = lambda k: slice((k - 1) * nx, k * nx)   # x_k, k = 1…T
        self.u = slice(T * nx, T * (nx + m))
        keys = [(k, r) for k in range(T + 1) for r in range(nc) if used[k, r] and soft[k, r]]
        n_e = len(keys)
        self.e = slice(self.u.stop, self.u.stop + n_e)
        self.n = self.e.stop
        e_col = {key: self.e.start + i for i, key in enumerate(keys)}
        # the cost
        P = sp.lil_matrix((self.n, self.n))
        for k in range(1, T + 1):
            P[self.x_of(k), self.x_of(k)] = lq.Q[k]
        for k in range(T):
            uk = slice(self.u.start + k * m, self.u.start + (k + 1) * m)
            P[uk, uk] = lq.R[k]
            if k >= 1:
                P[self.x_of(k), uk] = lq.M[k]
                P[uk, self.x_of(k)] = lq.M[k].T
        q_e = np.zeros(n_e)
        for (k, r), col in e_col.items():
            P[col, col] = 2.0 * rows.rho2[k, r]
            q_e[col - self.e.start] = rows.rho1[k, r]
        self.P = P.tocsc()
        self.q_e = q_e
        # the constraints: dynamics, rows (soft ones twice), e ≥ 0
        blocks = []
        Ad = sp.lil_matrix((T * nx, self.n))
        for k in range(T):
            Ad[k * nx : (k + 1) * nx, self.x_of(k + 1)] = np.eye(nx)
            Ad[k * nx : (k + 1) * nx, self.u.start + k * m : self.u.start + (k + 1) * m] = -lq.B[k]
            if k >= 1:
                Ad[k * nx : (k + 1) * nx, self.x_of(k)] = -lq.A[k]
        blocks.append(Ad)
        stage, index, side = [], [], []
        for k in range(T + 1):
            for r in range(nc):
                if used[k, r]:
                    for sd in ((1, 2) if soft[k, r] else (0,)):
                        stage.append(k)
                        index.append(r)
                        side.append(sd)
        self._rows = _Row(np.array(stage, int), np.array(index, int), np.array(side, int))
        Ar = sp.lil_matrix((len(stage), self.n))
        for i, (k, r, sd) in enumerate(zip(stage, index, side, strict=True)):
            if k >= 1:
                Ar[i, self.x_of(k)] = rows.Gx[k, r]
            if k < T:
                Ar[i, self.u.start + k * m : self.u.start + (k + 1) * m] = rows.Gu[k, r]
            if sd:
                Ar[i, e_col[(k, r)]] = 1.0 if sd == 1 else -1.0
        blocks.append(Ar)
        Ae = sp.lil_matrix((n_e, self.n))
        Ae[:, self.e] = np.eye(n_e)
        blocks.append(Ae)
        self.A = sp.vstack(blocks).tocsc()
        self.n_dyn, self.n_rows = T * nx, len(stage)
        # the shifted warm start: z and the duals one stage on (the last stage repeated)
        self._z_src = self._shift_map(T, nx, m, keys, e_col)
        self._y_src = self._dual_shift_map(T, nx)

    def _shift_map(self, T, nx, m, keys, e_col):
        src = np.arange(self.n)
        for k in range(1, T):
            src[self.x_of(k)] = np.arange(self.x_of(k + 1).start, self.x_of(k + 1).stop)
        for k in range(T - 1):
            src[self.u.start + k * m : self.u.start + (k + 1) * m] = np.arange(
                self.u.start + (k + 1) * m, self.u.start + (k + 2) * m)
        for k, r in keys:
            if (k + 1, r) in e_col:
                src[e_col[(k, r)]] = e_col[(k + 1, r)]
        return src

    def _dual_shift_map(self, T, nx):
        src = np.arange(self.A.shape[0])
        for k in range(T - 1):
            src[k * nx : (k + 1) * nx] = np.arange((k + 1) * nx, (k + 2) * nx)
        pos = {(int(k), int(r), int(s)): self.n_dyn + i for i, (k, r, s) in
               enumerate(zip(self._rows.stage, self._rows.index, self._rows.side, strict=True))}
        for (k, r, s), i in pos.items():
            if (k + 1, r, s) in pos:
                src[i] = pos[(k + 1, r, s)]
        base = self.n_dyn + self.n_rows
        for j in range(self.e.stop - self.e.start):
            src[base + j] = base + self._z_src[self.e.start + j] - self.e.start
        return src

    def vectors(self, x0, q, r, lg=None, ug=None):
        """A sample's (q, l, u) of the QP.

        Parameters
        ----------
        x0 : (nx,)
        q : (T+1, nx), r : (T, m)
            Linear cost terms (q_0 is a constant and not read).
        lg, ug : (T+1, nc), optional
            The rows' sides this sample (the fixed ones by default).
        """
        lq, rows = self.lq, self.rows
        T = lq.T
        lg = rows.lg if lg is None else lg
        ug = rows.ug if ug is None else ug
        qz = np.zeros(self.n)
        qz[: T * lq.nx] = np.asarray(q, float)[1:].ravel()
        ru = np.array(r, dtype=float)
        ru[0] += lq.M[0].T @ x0               # x_0ᵀ M_0 u_0 is linear in u_0
        qz[self.u] = ru.ravel()
        qz[self.e] = self.q_e
        dyn = np.zeros(self.n_dyn)
        dyn[: lq.nx] = lq.A[0] @ x0
        dyn += lq.c.ravel()
        st, ix, sd = self._rows.stage, self._rows.index, self._rows.side
        lo, hi = lg[st, ix].copy(), ug[st, ix].copy()
        first = st == 0                       # the measured x_0's part moves to the sides
        shift = np.einsum("ij,j->i", rows.Gx[0][ix[first]], x0)
        lo[first] -= shift
        hi[first] -= shift
        hi[sd == 1] = np.inf
        lo[sd == 2] = -np.inf
        n_e = self.e.stop - self.e.start
        l = np.concatenate([dyn, lo, np.zeros(n_e)])
        u = np.concatenate([dyn, hi, np.full(n_e, np.inf)])
        return qz, l, u

    def shifted(self, z, dual):
        """A previous solution and its multipliers advanced one stage (the warm start)."""
        return z[self._z_src], dual[self._y_src]

    def inputs(self, z) -> np.ndarray:
        """The plan u_0 … u_{T−1}, shape (T, m), from a solution z."""
        return z[self.u].reshape(self.lq.T, self.lq.m)
