"""Box- and rate-constrained LTV LQ problems by an active-set method on Riccati recursions.

The problem is :mod:`idmpc.qp.riccati`'s with bounds on the inputs and their rates:

    lo_k ≤ u_k ≤ hi_k                    (input bounds)
    dlo ≤ u_k − u_{k−1} ≤ dhi            (rate bounds; u_{k−1} is x_k[iu : iu+m])

The method (theory §8; the issue's recipe):
1. a few primal-dual active-set (PDAS) passes from the warm-start working set — each pass
   solves for the working set, then releases bounds whose multiplier has the wrong sign
   and activates bounds that are violated; superlinear when it converges, but it can
   cycle, so
2. a primal active-set method takes over from the best feasible point seen (the start
   and the PDAS iterates, each projected onto the bounds): it is finite, decreases the
   cost monotonically and so, at the iteration cap, returns a feasible point no worse
   than where it started (status ``CAPPED``).

Multipliers come free: with V_{k+1}(x) = ½xᵀP_{k+1}x + p_{k+1}ᵀx the cost-to-go, the
reduced gradient g_k = H_ux x_k + H_uu u_k + h_u gives the multipliers of the active
bounds (:func:`_multipliers`: σ g for an affine fixing, cumulative sums of g along a
ramp); it is zero on free components.

Compiled by numba when it is available, as :mod:`idmpc.qp.riccati`; ``KERNEL`` names what
the compiled MPC engine's generated module takes from here.
"""

from __future__ import annotations

import numpy as np

from idmpc._jit import njit
from idmpc.qp.riccati import (
    AFFINE,
    CONST,
    LQ_CAPPED,
    LQ_FAILED,
    LQ_INFEASIBLE,
    LQ_SOLVED,
    copy_into,
    lq_backward,
    lq_cost,
    lq_dims,
    lq_fixings,
    lq_forward,
    lq_simulate,
)

__all__ = ["KERNEL", "solve_lq"]


@njit
def _gradient(x, u, Huu, Hux, hu, g, B):
    T, nx, m = lq_dims(B)
    for k in range(T):
        for a in range(m):
            s = hu[k, a]
            for jj in range(nx):
                s += Hux[k, a, jj] * x[k, jj]
            for b in range(m):
                s += Huu[k, a, b] * u[k, b]
            g[k, a] = s


@njit
def _uprev(k, j, u, x0, iu):
    return u[k - 1, j] if k > 0 else (x0[iu + j] if iu >= 0 else 0.0)


@njit
def _project(u, x0, lo, hi, dlo, dhi, iu, has_rate):
    """Clip u stage by stage onto the bounds (a feasible point); False when none exists."""
    T, m = u.shape[0], u.shape[1]
    for k in range(T):
        for j in range(m):
            a, b = lo[k, j], hi[k, j]
            if has_rate:
                up = _uprev(k, j, u, x0, iu)
                a = max(a, up + dlo[j])
                b = min(b, up + dhi[j])
            if a > b:
                if a - b > 1e-12 * (1.0 + abs(a)):
                    return False
                b = a
            u[k, j] = min(max(u[k, j], a), b)
    return True


@njit
def _multipliers(Wb, Wr, g, mode, mub, mur):
    """Multipliers (≥ 0 when right) of the active bounds from the reduced gradients g.

    g_k is the derivative of stage k plus the cost-to-go in u_k, with AFFINE successors
    following u_k. An AFFINE component's rate multiplier is its own σ g; along a CONST
    ramp s…e that ends on a bound, stationarity gives cumulative sums: σ_{i+1} μ_{i+1} =
    −Σ_{l=s}^{i} g_l for the rate bounds and σ_b μ_b = Σ_{l=s}^{e} g_l for the bound
    (σ = +1 lower, −1 upper).
    """
    T, m = g.shape
    for j in range(m):
        k = 0
        while k < T:
            mub[k, j] = 0.0
            mur[k, j] = 0.0
            if mode[k, j] == AFFINE:
                mur[k, j] = -Wr[k, j] * g[k, j]
                k += 1
            elif mode[k, j] == CONST:
                acc = 0.0
                e = k
                while True:
                    acc += g[e, j]
                    if Wb[e, j] != 0:
                        break
                    e += 1
                    mub[e, j] = 0.0
                    mur[e, j] = Wr[e, j] * acc   # σ μ = −acc with σ = −W
                mub[e, j] = -Wb[e, j] * acc
                k = e + 1
            else:
                k += 1


@njit
def _eqp(kmax, x0, A, B, c, Q, M, R, q, r, Wb, Wr, lo, hi, dlo, dhi, iu, ws, x, u):
    """Solve for the working set (sweep from stage kmax down); False when it is singular."""
    mode, val = ws[18], ws[19]
    if kmax >= 0:
        if not lq_fixings(Wb, Wr, lo, hi, dlo, dhi, mode, val):
            return False
        if not lq_backward(kmax, A, B, c, Q, M, R, q, r, mode, val, iu, ws):
            return False
    lq_forward(x0, A, B, c, ws[2], ws[3], x, u)
    _gradient(x, u, ws[4], ws[5], ws[6], ws[7], B)
    _multipliers(Wb, Wr, ws[7], mode, ws[20], ws[21])
    return True


@njit
def _wrong_sign(mu, hjj, ukj):
    # in units of the input: the move a Newton step on this component alone would make
    return mu < -1e-11 * hjj * (1.0 + abs(ukj))


@njit
def solve_lq(x0, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, iu, u, x, Wb, Wr, ws, max_iter, pdas_passes):
    """Solve the LQ problem of the module docstring (in place).

    One straight-line compiled algorithm, kept whole: numba inlines nothing across calls
    in its loops, and its stages read in the order of the mathematics.

    Parameters
    ----------
    x0 : (nx,)  A : (T, nx, nx)  B : (T, nx, m)  c : (T, nx)
    Q : (T+1, nx, nx)  M : (T, nx, m)  R : (T, m, m)  q : (T+1, nx)  r : (T, m)
        The problem data; Q and R symmetric, the problem strictly convex in u.
    lo, hi : (T, m)
        Input bounds (±inf where absent).
    dlo, dhi : (m,)
        Rate bounds on u_k − u_{k−1} (±inf where absent); u_{−1} is x0[iu : iu+m].
    iu : int
        Where the previous input sits in the state (−1: none, so no rate bounds).
    u : (T, m)
        In: a guess (any values); out: the solution.
    x : (T+1, nx)
        Out: the state trajectory.
    Wb, Wr : (T, m) int64
        In: a guess of the active bounds and rate bounds (−1 lower, +1 upper, 0 inactive),
        e.g. the previous step's shifted; out: the final working set.
    ws : tuple
        :func:`lq_workspace`.
    max_iter : int
        Cap on equality-constrained solves (one Riccati sweep each, or part of one).
    pdas_passes : int
        PDAS passes before the primal active-set phase.

    Returns
    -------
    status : int
        :data:`LQ_SOLVED`, :data:`LQ_CAPPED` (u is the best feasible point found),
        :data:`LQ_INFEASIBLE` or :data:`LQ_FAILED`.
    iterations : int
        Equality-constrained solves used.
    """
    T, _, m = lq_dims(B)
    has_rate = False
    for j in range(m):
        if np.isfinite(dlo[j]) or np.isfinite(dhi[j]):
            has_rate = True
    if has_rate and iu < 0:
        return LQ_FAILED, 0
    ubest, ustar, xs = ws[8], ws[9], ws[10]
    Huu, mub, mur = ws[4], ws[20], ws[21]
    for k in range(T):          # a warm working set only names bounds that exist
        for j in range(m):
            if (Wb[k, j] < 0 and not np.isfinite(lo[k, j])) or (Wb[k, j] > 0 and not np.isfinite(hi[k, j])):
                Wb[k, j] = 0
            if (Wr[k, j] < 0 and not np.isfinite(dlo[j])) or (Wr[k, j] > 0 and not np.isfinite(dhi[j])):
                Wr[k, j] = 0
    if not lq_fixings(Wb, Wr, lo, hi, dlo, dhi, ws[18], ws[19]):
        # a shifted working set can tie one input twice (a bound and a ramp ending on it):
        # keep the bounds, drop their rate bounds
        for k in range(T):
            for j in range(m):
                if Wb[k, j] != 0:
                    Wr[k, j] = 0
    # the start, projected onto the bounds, is the first candidate for the primal phase;
    # it is evaluated only if PDAS does not converge soon (most warm-started steps do)
    copy_into(ubest, u)
    Jbest = np.inf
    started = False
    it = 0
    kmax = T - 1
    # ---- phase 1: primal-dual active set
    for _ in range(pdas_passes):
        if it >= max_iter:
            break
        if not _eqp(kmax, x0, A, B, c, Q, M, R, q, r, Wb, Wr, lo, hi, dlo, dhi, iu, ws, x, u):
            break             # singular working set: the primal phase starts afresh
        it += 1
        kmax = -1
        # (written out, not a helper call per element: a call numba does not inline
        # costs ~50 ns in reference counts of its array arguments)
        for j in range(m):
            uprev = x0[iu + j] if iu >= 0 else 0.0
            for k in range(T):
                ukj = u[k, j]
                tb = 1e-10 * (1.0 + abs(ukj))
                h = Huu[k, j, j]
                if Wb[k, j] == 0:
                    if ukj < lo[k, j] - tb:
                        Wb[k, j] = -1
                        kmax = max(kmax, k)
                    elif ukj > hi[k, j] + tb:
                        Wb[k, j] = 1
                        kmax = max(kmax, k)
                elif _wrong_sign(mub[k, j], h, ukj):
                    Wb[k, j] = 0
                    kmax = max(kmax, k)
                if has_rate:
                    if Wr[k, j] == 0:
                        d = ukj - uprev
                        if d < dlo[j] - tb:
                            Wr[k, j] = -1
                            kmax = max(kmax, k)
                        elif d > dhi[j] + tb:
                            Wr[k, j] = 1
                            kmax = max(kmax, k)
                    elif _wrong_sign(mur[k, j], h, ukj):
                        Wr[k, j] = 0
                        kmax = max(kmax, k)
                uprev = ukj
        if kmax < 0:
            return LQ_SOLVED, it   # primal and dual feasible: optimal
        if it < 2:
            continue               # a warm start usually converges in the second pass: the
            #                        candidates for the primal phase are kept from then on
        if not started:
            started = True
            if not _project(ubest, x0, lo, hi, dlo, dhi, iu, has_rate):
                return LQ_INFEASIBLE, it
            lq_simulate(x0, A, B, c, ubest, xs)
            Jbest = lq_cost(xs, ubest, Q, M, R, q, r)
        copy_into(ustar, u)
        if _project(ustar, x0, lo, hi, dlo, dhi, iu, has_rate):
            lq_simulate(x0, A, B, c, ustar, xs)
            J = lq_cost(xs, ustar, Q, M, R, q, r)
            if J < Jbest:
                Jbest = J
                copy_into(ubest, ustar)
    if not started and not _project(ubest, x0, lo, hi, dlo, dhi, iu, has_rate):
        return LQ_INFEASIBLE, it
    # ---- phase 2: primal active set from the best feasible point (bounds first; a rate
    # bound only where the bound is not active, so the set fixes each input once)
    for k in range(T):
        for j in range(m):
            Wb[k, j] = 0
            Wr[k, j] = 0
            tb = 1e-12 * (1.0 + abs(ubest[k, j]))
            if ubest[k, j] <= lo[k, j] + tb:
                Wb[k, j] = -1
            elif ubest[k, j] >= hi[k, j] - tb:
                Wb[k, j] = 1
            elif has_rate:
                d = ubest[k, j] - _uprev(k, j, ubest, x0, iu)
                if d <= dlo[j] + tb:
                    Wr[k, j] = -1
                elif d >= dhi[j] - tb:
                    Wr[k, j] = 1
    kmax = T - 1
    while it < max_iter:
        if not _eqp(kmax, x0, A, B, c, Q, M, R, q, r, Wb, Wr, lo, hi, dlo, dhi, iu, ws, xs, ustar):
            break
        it += 1
        kmax = -1
        # the longest feasible step along ustar − ubest, and the bound that blocks it
        alpha, bk, bj, bkind, bside = 1.0, -1, -1, 0, 0
        # (directions below rounding are zero: a bound that is active and "blocks" with a
        # step of 1e-17 would enter the working set although it depends on it)
        for k in range(T):
            for j in range(m):
                p = ustar[k, j] - ubest[k, j]
                tp = 1e-13 * (1.0 + abs(ubest[k, j]))
                if Wb[k, j] == 0:
                    if p > tp and np.isfinite(hi[k, j]):
                        a = max((hi[k, j] - ubest[k, j]) / p, 0.0)
                        if a < alpha:
                            alpha, bk, bj, bkind, bside = a, k, j, 0, 1
                    elif p < -tp and np.isfinite(lo[k, j]):
                        a = max((lo[k, j] - ubest[k, j]) / p, 0.0)
                        if a < alpha:
                            alpha, bk, bj, bkind, bside = a, k, j, 0, -1
                if has_rate and Wr[k, j] == 0:
                    pd = p - (ustar[k - 1, j] - ubest[k - 1, j] if k > 0 else 0.0)
                    d = ubest[k, j] - _uprev(k, j, ubest, x0, iu)
                    if pd > tp and np.isfinite(dhi[j]):
                        a = max((dhi[j] - d) / pd, 0.0)
                        if a < alpha:
                            alpha, bk, bj, bkind, bside = a, k, j, 1, 1
                    elif pd < -tp and np.isfinite(dlo[j]):
                        a = max((dlo[j] - d) / pd, 0.0)
                        if a < alpha:
                            alpha, bk, bj, bkind, bside = a, k, j, 1, -1
        if bk >= 0:
            for k in range(T):
                for j in range(m):
                    ubest[k, j] += alpha * (ustar[k, j] - ubest[k, j])
            # exactly onto the blocking bound (no drift), then into the working set
            if bkind == 0:
                ubest[bk, bj] = lo[bk, bj] if bside < 0 else hi[bk, bj]
                Wb[bk, bj] = bside
            else:
                ubest[bk, bj] = _uprev(bk, bj, ubest, x0, iu) + (dlo[bj] if bside < 0 else dhi[bj])
                Wr[bk, bj] = bside
            kmax = bk
            continue
        copy_into(ubest, ustar)
        # optimal for the working set: release the bound with the most negative multiplier
        worst, wk, wj, wkind = 0.0, -1, -1, 0
        for k in range(T):
            for j in range(m):
                h = Huu[k, j, j]
                if Wb[k, j] != 0 and _wrong_sign(mub[k, j], h, ubest[k, j]) and mub[k, j] / h < worst:
                    worst, wk, wj, wkind = mub[k, j] / h, k, j, 0
                if Wr[k, j] != 0 and _wrong_sign(mur[k, j], h, ubest[k, j]) and mur[k, j] / h < worst:
                    worst, wk, wj, wkind = mur[k, j] / h, k, j, 1
        if wk < 0:
            copy_into(u, ubest)
            copy_into(x, xs)
            return LQ_SOLVED, it
        if wkind == 0:
            Wb[wk, wj] = 0
        else:
            Wr[wk, wj] = 0
        kmax = wk
    copy_into(u, ubest)
    lq_simulate(x0, A, B, c, u, x)
    if it >= max_iter:
        return LQ_CAPPED, it
    return LQ_FAILED, it


# What the compiled MPC engine's generated module takes from this module, in order.
KERNEL = ("_gradient", "_uprev", "_project", "_multipliers", "_eqp", "_wrong_sign", "solve_lq")
