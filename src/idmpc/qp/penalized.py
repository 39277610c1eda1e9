"""Box- and rate-constrained LTV LQ problems with soft state bounds (an exact penalty).

:func:`solve_lq_penalized` adds Σ_{k=1…T} Σ_i w_i dist(x_ki, [xlo_i, xhi_i])² to the
problem of :func:`idmpc.qp.active_set.solve_lq` and solves it by a damped Newton method
on the penalty's pieces, each piece's problem solved by the active set (warm-started).

Compiled by numba when it is available; ``KERNEL`` names what the compiled MPC engine's
generated module takes from here.
"""

from __future__ import annotations

from idmpc._jit import njit
from idmpc.qp.active_set import solve_lq
from idmpc.qp.riccati import LQ_CAPPED, LQ_FAILED, LQ_INFEASIBLE, LQ_SOLVED, copy_into, lq_cost, lq_dims

__all__ = ["KERNEL", "solve_lq_penalized"]


@njit
def _penalty_pieces(x, xlo, xhi, wpen, region, Q, q, Qd0, q0):
    """Pieces of the state penalty at x (−1 below xlo, +1 above xhi, 0 inside) at stages
    1…T, and their quadratics on top of the base weights (Qd0, q0): w (x − bound)² adds
    2w to Q_ii and −2w·bound to q_i. Returns True when a piece changed by more than
    rounding (a point on a bound belongs to both pieces: the penalty is C¹ there)."""
    T1, n = region.shape
    changed = False
    for k in range(1, T1):
        for i in range(n):
            if wpen[i] <= 0.0:
                continue
            v = x[k, i]
            g = 1 if v > xhi[i] else (-1 if v < xlo[i] else 0)
            old = region[k, i]
            if g != old:
                b = xhi[i] if (old > 0 or g > 0) else xlo[i]
                if abs(v - b) > 1e-10 * (1.0 + abs(b)):
                    changed = True
                region[k, i] = g
            if g == 0:
                Q[k, i, i] = Qd0[k, i]
                q[k, i] = q0[k, i]
            else:
                b = xhi[i] if g > 0 else xlo[i]
                Q[k, i, i] = Qd0[k, i] + 2.0 * wpen[i]
                q[k, i] = q0[k, i] - 2.0 * wpen[i] * b
    return changed


@njit
def _swap_base(Q, q, wpen, Qd0, q0):
    """Exchange the penalized entries of Q, q with the saved base ones (an involution)."""
    T1, n = Qd0.shape
    for k in range(1, T1):
        for i in range(n):
            if wpen[i] > 0.0:
                Q[k, i, i], Qd0[k, i] = Qd0[k, i], Q[k, i, i]
                q[k, i], q0[k, i] = q0[k, i], q[k, i]


@njit
def _base_cost(x, u, Q, M, R, q, r, wpen, Qd0, q0):
    """The LQ objective at (x, u) with the base weights (Q, q hold a piece's quadratics)."""
    _swap_base(Q, q, wpen, Qd0, q0)
    J = lq_cost(x, u, Q, M, R, q, r)
    _swap_base(Q, q, wpen, Qd0, q0)
    return J


@njit
def _penalty_slope(t, x, xt, xlo, xhi, wpen):
    """d/dt of the state penalty at xt + t (x − xt)."""
    T1, n = x.shape[0], wpen.shape[0]
    s = 0.0
    for k in range(1, T1):
        for i in range(n):
            if wpen[i] <= 0.0:
                continue
            d = x[k, i] - xt[k, i]
            v = xt[k, i] + t * d
            if v > xhi[i]:
                s += 2.0 * wpen[i] * (v - xhi[i]) * d
            elif v < xlo[i]:
                s += 2.0 * wpen[i] * (v - xlo[i]) * d
    return s


@njit
def _line_search(x, u, xt, ut, uh, xh, Q, M, R, q, r, xlo, xhi, wpen, Qd0, q0):
    """argmin over t ∈ [0, 1] of the penalized objective at (xt, ut) + t ((x, u) − (xt, ut)).

    The LQ part is quadratic in t (its coefficients from the values at t = 0, ½, 1; the
    dynamics are affine, so the midpoint trajectory is the midpoint of the two); the
    penalty's slope is piecewise linear; the total slope is monotone: bisection on it.
    """
    for k in range(x.shape[0]):
        for i in range(x.shape[1]):
            xh[k, i] = 0.5 * (x[k, i] + xt[k, i])
    for k in range(u.shape[0]):
        for j in range(u.shape[1]):
            uh[k, j] = 0.5 * (u[k, j] + ut[k, j])
    J0 = _base_cost(xt, ut, Q, M, R, q, r, wpen, Qd0, q0)
    Jh = _base_cost(xh, uh, Q, M, R, q, r, wpen, Qd0, q0)
    J1 = _base_cost(x, u, Q, M, R, q, r, wpen, Qd0, q0)
    gam = 4.0 * (J1 - 2.0 * Jh + J0)      # J_LQ(t) = J0 + β t + ½ γ t²
    bet = J1 - J0 - 0.5 * gam
    if bet + gam + _penalty_slope(1.0, x, xt, xlo, xhi, wpen) <= 0.0:
        return 1.0
    a, b = 0.0, 1.0
    for _ in range(60):
        t = 0.5 * (a + b)
        if bet + gam * t + _penalty_slope(t, x, xt, xlo, xhi, wpen) > 0.0:
            b = t
        else:
            a = t
    return 0.5 * (a + b)


@njit
def solve_lq_penalized(x0, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, iu, u, x, Wb, Wr, ws, max_iter,
                       pdas_passes, xlo, xhi, wpen, region, Qd0, q0, ut, xt, max_outer):
    """:func:`solve_lq` with soft state bounds: + Σ_{k=1…T} Σ_i w_i dist(x_ki, [xlo_i, xhi_i])².

    One straight-line compiled algorithm, kept whole: numba inlines nothing across calls
    in its loops, and its stages read in the order of the mathematics.

    The penalty is convex, piecewise quadratic and C¹, so a damped Newton method on its
    pieces solves the problem exactly: fix the piece of every (k, i) (region: below,
    inside, above), solve that LQ problem with :func:`solve_lq` (warm-started), and stop
    when its solution lies in the pieces it assumed — then it satisfies the KKT conditions
    of the penalized problem. Otherwise the step is a descent direction of the true
    objective (the piece's model has its value and gradient at the current point), and
    an exact line search along it (the objective is convex and C¹ on the segment: bisection
    on its monotone slope) keeps the iterates feasible and the objective decreasing; the
    method stops when a full step lands in the pieces it was computed for.

    Parameters (beyond :func:`solve_lq`)
    -------------------------------------
    xlo, xhi : (n,)
        Bounds on the first n state components (±inf where absent), n ≤ nx.
    wpen : (n,)
        Penalty weights w_i (0: no bound on state i).
    x : (T+1, nx)
        In: a guess of the state trajectory (e.g. the shifted previous plan), where the
        pieces start; out: the solution's.
    region : (T+1, n) int64
        Out: the pieces of the solution (scratch on entry).
    Qd0, q0 : (T+1, n)
        Scratch (the base diagonal of Q and base q of the penalized states).
    ut, xt : (T, m), (T+1, nx)
        Scratch (line-search points).
    max_outer : int
        Cap on the Newton iterations; at the cap the last (feasible, best) point is
        returned with status LQ_CAPPED.

    Returns
    -------
    status, iterations
        As :func:`solve_lq` (iterations summed over the Newton iterations). Q and q are
        returned unchanged.
    """
    T1, n = region.shape
    T, _, m = lq_dims(B)
    penalized = False
    for i in range(n):
        penalized = penalized or wpen[i] > 0.0
    if penalized:
        for k in range(T1):
            for i in range(n):
                Qd0[k, i] = Q[k, i, i]
                q0[k, i] = q[k, i]
        _penalty_pieces(x, xlo, xhi, wpen, region, Q, q, Qd0, q0)   # x: the caller's guess
    du, xh = ws[9], ws[10]   # (the solver's scratch, free between its calls)
    total = 0
    status = LQ_SOLVED
    for outer in range(max_outer):
        status, it = solve_lq(x0, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, iu, u, x, Wb, Wr, ws,
                              max(max_iter - total, 1), pdas_passes)
        total += it
        if status == LQ_INFEASIBLE or status == LQ_FAILED or not penalized:
            break          # (one call site of solve_lq: each is another copy to compile)
        full = True
        if outer > 0:
            # exact line search from the last point (ut, xt) towards the piece's minimizer:
            # along the segment the objective is convex and C¹, its slope monotone
            t = _line_search(x, u, xt, ut, du, xh, Q, M, R, q, r, xlo, xhi, wpen, Qd0, q0)
            if t <= 1e-12:
                # the last point is optimal along a descent direction: optimal up to rounding
                copy_into(u, ut)
                copy_into(x, xt)
                break
            if t < 1.0 - 1e-9:    # (a full step up to the bisection's rounding)
                full = False
                for k in range(T1):
                    for i in range(x.shape[1]):
                        x[k, i] = xt[k, i] + t * (x[k, i] - xt[k, i])
                for k in range(T):
                    for j in range(m):
                        u[k, j] = ut[k, j] + t * (u[k, j] - ut[k, j])
        copy_into(ut, u)
        copy_into(xt, x)
        if not _penalty_pieces(x, xlo, xhi, wpen, region, Q, q, Qd0, q0) and full:
            break          # the full step lies in the pieces it was computed for: optimal
        if total >= max_iter or outer == max_outer - 1:
            status = LQ_CAPPED
            break
    if penalized:
        for k in range(T1):    # the caller's Q and q back
            for i in range(n):
                Q[k, i, i] = Qd0[k, i]
                q[k, i] = q0[k, i]
    return status, total


# What the compiled MPC engine's generated module takes from this module, in order.
KERNEL = ("_penalty_pieces", "_swap_base", "_base_cost", "_penalty_slope", "_line_search",
          "solve_lq_penalized")
