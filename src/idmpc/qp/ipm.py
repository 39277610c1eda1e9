"""LTV LQ problems with general stage constraints, hard or soft, by a Riccati interior point.

The problem (the sparse (x, u) form of an MPC QP after linearization, as in
:mod:`idmpc.qp.riccati`, with general constraints in place of the input boxes):

    min  Σ_{k<T} ½ x_kᵀ Q_k x_k + x_kᵀ M_k u_k + ½ u_kᵀ R_k u_k + q_kᵀ x_k + r_kᵀ u_k
         + ½ x_Tᵀ Q_T x_T + q_Tᵀ x_T  +  Σ_{soft sides} ρ1 s + ρ2 s²
    s.t. x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 given,
         lg_k ≤ Gx_k x_k + Gu_k u_k ≤ ug_k    (nc rows per stage, k = 0…T; at T, Gu_T is
                                               ignored; ±inf where a side is absent)

A soft side may be violated by s ≥ 0 at the cost ρ1 s + ρ2 s²: with ρ1 larger than the
side's multiplier in the hard problem the penalty is exact — the soft solution is the
hard one whenever that exists — and otherwise it is the least-penalty compromise.

Why an interior point here (and the active set of :mod:`idmpc.qp.riccati` for boxes):
state and mixed constraints couple the stages through the dynamics, so an active set of
them cannot be eliminated stage by stage the way an input bound is; a primal-dual
interior point keeps the stage structure for any linear constraint — each Newton step
is one LQ problem whose stage weights gain Gᵀ diag(λ/t) G — and so costs one Riccati
factorization (Mehrotra's predictor and corrector share it), O(T (n + m)³) per
iteration and typically 8–15 iterations from any start (HPIPM's and FORCES's recipe).

Newton step per constraint side (σ = −1 lower, +1 upper; g = σ(G z) − b ≤ 0, slack t,
multiplier λ; the residuals r_p = g + t and r_c = λ t − σ_c μ):
    Δλ = e + w a,   w = λ/t,   e = (λ r_p − r_c)/t,   a = σ G Δz,
and for a soft side (g − s ≤ 0 with λ, t; s ≥ 0 with λ₂; r_s = ρ1 + 2ρ2 s − λ − λ₂) the
slack's Newton equation eliminates Δs, leaving the same form with
    w_eff = w (2ρ2 + w₂) / D,   e_eff = e − w (e + e₂ − r_s) / D,   D = 2ρ2 + w + w₂,
where w₂ = λ₂/s and e₂ = −r_c2/s. The Newton step is then the LQ problem with
Hessian H + Σ w_eff GᵀG and gradient ∇J + Σ σ (λ + e_eff) Gᵀ, dynamics in Δ form.

The Newton step's pieces (its weights, LQ data, gradient sweep, directions and step
length) are in :mod:`idmpc.qp.ipm_newton`. Everything here is compiled by numba when it is
available (as :mod:`idmpc.qp.riccati`, whose Riccati sweep it reuses); ``KERNEL`` names
what the compiled MPC engine's generated module takes from here.
"""

from __future__ import annotations

import numpy as np

from idmpc._jit import njit
from idmpc.qp.ipm_newton import (
    constraint_values,
    gradient_sweep,
    max_step,
    newton_directions,
    newton_lq_data,
    newton_weights,
)
from idmpc.qp.riccati import (
    LQ_CAPPED,
    LQ_FAILED,
    LQ_INFEASIBLE,
    LQ_SOLVED,
    lq_backward,
    lq_dims,
    lq_forward,
    lq_simulate,
    shape_of,
)

__all__ = ["IPM_WORKSPACE", "KERNEL", "ipm_workspace", "solve_lq_ipm"]

# The interior point's own workspace (beyond riccati.WORKSPACE): (name, dtype, shape in
# T, nx, m, nc). Side-wise arrays carry (lower, upper) in their first axis.
IPM_WORKSPACE = (
    ("Qt", "f", ("T + 1", "nx", "nx")), ("Mt", "f", ("T", "nx", "m")), ("Rt", "f", ("T", "m", "m")),
    ("qt", "f", ("T + 1", "nx")), ("rt", "f", ("T", "m")),            # the Newton step's LQ data
    ("c0", "f", ("T", "nx")), ("dx", "f", ("T + 1", "nx")), ("du", "f", ("T", "m")),
    ("mode0", "i", ("T", "m")), ("gz", "f", ("T + 1", "nc")), ("gd", "f", ("T + 1", "nc")),
    ("t", "f", ("2", "T + 1", "nc")), ("lam", "f", ("2", "T + 1", "nc")),
    ("s", "f", ("2", "T + 1", "nc")), ("lam2", "f", ("2", "T + 1", "nc")),
    ("dt", "f", ("2", "T + 1", "nc")), ("dlam", "f", ("2", "T + 1", "nc")),
    ("ds", "f", ("2", "T + 1", "nc")), ("dlam2", "f", ("2", "T + 1", "nc")),
    ("W", "f", ("T + 1", "nc")), ("E", "f", ("T + 1", "nc")),
    ("pi", "f", ("T + 1", "nx")), ("gu", "f", ("T", "m")),
)


def ipm_workspace(T: int, nx: int, m: int, nc: int):
    """Preallocated arrays of :func:`solve_lq_ipm` (the order of ``IPM_WORKSPACE``)."""
    return tuple(np.zeros(shape_of(shape, T=T, nx=nx, m=m, nc=nc), np.int64 if kind == "i" else float)
                 for _, kind, shape in IPM_WORKSPACE)


@njit
def _count(lg, ug, soft):
    """The number of complementarity pairs (finite sides, twice for soft ones)."""
    T1, nc = lg.shape
    cnt = 0
    for k in range(T1):
        for i in range(nc):
            for side in range(2):
                if np.isfinite(-lg[k, i] if side == 0 else ug[k, i]):
                    cnt += 2 if soft[k, i] != 0 else 1
    return cnt


@njit
def _near(stat, primal, gap, scale):
    """The status when the Newton system breaks down: the weights λ/t grow without bound
    as the iterates converge, so a point within √ of the tolerance is the solution
    (CAPPED), anything else a failure."""
    if stat <= 1e-6 * scale and primal <= 1e-6 * scale and gap <= 1e-6 * scale:
        return LQ_CAPPED
    return LQ_FAILED


@njit
def _complementarity(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2, alpha):
    """(Σ λ t + λ₂ s) / count at the point + α × direction (α = 0: the point itself)."""
    T1, nc = t.shape[1], t.shape[2]
    tot, cnt = 0.0, 0
    for k in range(T1):
        for i in range(nc):
            for side in range(2):
                if not np.isfinite(-lg[k, i] if side == 0 else ug[k, i]):
                    continue
                tot += (t[side, k, i] + alpha * dt[side, k, i]) * (lam[side, k, i] + alpha * dlam[side, k, i])
                cnt += 1
                if soft[k, i] != 0:
                    tot += (s[side, k, i] + alpha * ds[side, k, i]) * (lam2[side, k, i]
                                                                      + alpha * dlam2[side, k, i])
                    cnt += 1
    return tot / cnt if cnt > 0 else 0.0


@njit
def _residuals(A, B, Q, M, R, q, r, x, u, Gx, Gu, lg, ug, soft, rho1, rho2, gz, t, lam, s, lam2,
               pi, gu):
    """(stationarity, primal, scale, largest multiplier) of the KKT conditions at the
    current point.

    Stationarity is the reduced gradient of the Lagrangian in u (the dynamics' multipliers
    π by the adjoint recursion π_k = ∇_x L_k + A_kᵀ π_{k+1}), and of each soft slack; the
    primal residual is ‖g + t‖ (and ‖g − s + t‖) over the sides; scale is the size of
    the gradient and bounds the tolerances are relative to.
    """
    T, nx, m = lq_dims(M)
    nc = gz.shape[1]
    primal, stat, scale, lmax = 0.0, 0.0, 1.0, 0.0
    for k in range(T, -1, -1):
        for i in range(nx):                       # ∇_x (J + λᵀg) at stage k, + Aᵀ π_{k+1}
            v = q[k, i]
            for j in range(nx):
                v += Q[k, i, j] * x[k, j]
            if k < T:
                for a in range(m):
                    v += M[k, i, a] * u[k, a]
            scale = max(scale, abs(v))
            for l in range(nc):
                v += Gx[k, l, i] * (lam[1, k, l] - lam[0, k, l])
            if k < T:
                for j in range(nx):
                    v += A[k, j, i] * pi[k + 1, j]
            pi[k, i] = v
        if k < T:
            for a in range(m):
                v = r[k, a]
                for b in range(m):
                    v += R[k, a, b] * u[k, b]
                for i in range(nx):
                    v += M[k, i, a] * x[k, i]
                scale = max(scale, abs(v))
                for l in range(nc):
                    v += Gu[k, l, a] * (lam[1, k, l] - lam[0, k, l])
                for j in range(nx):
                    v += B[k, j, a] * pi[k + 1, j]
                gu[k, a] = v
                stat = max(stat, abs(v))
        for l in range(nc):
            for side in range(2):
                b = (-lg[k, l] if side == 0 else ug[k, l])
                if not np.isfinite(b):
                    continue
                scale = max(scale, abs(b))
                lmax = max(lmax, lam[side, k, l])
                g = (-gz[k, l] if side == 0 else gz[k, l]) - b
                if soft[k, l] != 0:
                    primal = max(primal, abs(g - s[side, k, l] + t[side, k, l]))
                    stat = max(stat, abs(rho1[k, l] + 2.0 * rho2[k, l] * s[side, k, l]
                                         - lam[side, k, l] - lam2[side, k, l]))
                else:
                    primal = max(primal, abs(g + t[side, k, l]))
    return stat, primal, scale, lmax


@njit
def solve_lq_ipm(x0, A, B, c, Q, M, R, q, r, Gx, Gu, lg, ug, soft, rho1, rho2, x, u, ws, iw,
                 max_iter, tol, warm=0.0, shift=0):
    """Solve the constrained LQ problem (module docstring) from the inputs ``u`` given.

    One straight-line compiled algorithm, kept whole: numba inlines nothing across calls
    in its loops, and its stages read in the order of the mathematics.

    Parameters
    ----------
    x0 : (nx,)
    A, B, c, Q, M, R, q, r : as :func:`idmpc.qp.riccati.solve_lq`
    Gx : (T+1, nc, nx), Gu : (T+1, nc, m)
        Constraint rows per stage (Gu_T is not read).
    lg, ug : (T+1, nc)
        Lower and upper sides, ±inf where absent (a row with both infinite is unused).
    soft : (T+1, nc) int64
        1: the row's sides are soft, with penalty ρ1 s + ρ2 s² (rho1, rho2 (T+1, nc);
        ρ1 > 0 or ρ2 > 0); 0: hard.
    x, u : (T+1, nx), (T, m)
        In: u a start (e.g. the shifted previous plan; x is recomputed from it); out: the
        solution.
    ws : riccati.lq_workspace(T, nx, m)
    iw : ipm_workspace(T, nx, m, nc)
    max_iter : int
    tol : float
        Relative tolerance on stationarity, primal residual and complementarity.
    warm : float
        0: a cold start of the slacks and multipliers; τ > 0: the multipliers left in
        ``iw`` by the last solve (of a problem with the same rows), floored at τ.
    shift : int
        Stages the warm multipliers move forward (1: the last solve was the previous
        sample's problem).

    Returns
    -------
    status, iterations
        LQ_SOLVED; LQ_INFEASIBLE when the iterations end with a primal residual far above
        the tolerance (the hard rows admit no point: soften them); LQ_CAPPED when they
        end near a solution; LQ_FAILED when a Newton system is singular or not finite.
        On every status but LQ_FAILED, (x, u) is the last iterate (dynamics exact).
    """
    (Qt, Mt, Rt, qt, rt, c0, dx, du, mode0, gz, gd, t, lam, s, lam2, dt, dlam, ds, dlam2, W, E,
     pi, gu) = iw
    K, kv, val = ws[2], ws[3], ws[19]
    T, nx, m = lq_dims(B)
    nc = gz.shape[1]
    for k in range(T):
        for i in range(nx):
            c0[k, i] = 0.0
        for a in range(m):
            mode0[k, a] = 0
    # ---- the start: u as given, x by the dynamics (kept exact by every step). Cold:
    # slacks at least 1 away from zero and multipliers 1. Warm (warm = τ > 0): the
    # multipliers of the last solve (shifted by ``shift`` stages: 1 for the next sample's
    # problem, 0 for another SQP iteration of the same one), and the slacks of the
    # primal start, each at least τ (a start on the boundary stalls an interior point)
    lq_simulate(x0, A, B, c, u, x)
    constraint_values(Gx, Gu, x, u, gz, B)
    floor = warm if warm > 0.0 else 1.0
    for k in range(T + 1):
        src = min(k + shift, T)
        for i in range(nc):
            for side in range(2):
                b = (-lg[k, i] if side == 0 else ug[k, i])
                if warm > 0.0:
                    lam[side, k, i] = max(lam[side, src, i], floor)
                    lam2[side, k, i] = max(lam2[side, src, i], floor)
                else:
                    lam[side, k, i], lam2[side, k, i] = 1.0, 1.0
                t[side, k, i], s[side, k, i] = 1.0, 1.0
                if not np.isfinite(b):
                    lam[side, k, i], lam2[side, k, i] = 0.0, 0.0
                    continue
                g = (-gz[k, i] if side == 0 else gz[k, i]) - b
                if soft[k, i] != 0:
                    s[side, k, i] = max(g, 0.0) + floor
                    t[side, k, i] = s[side, k, i] - g
                else:
                    t[side, k, i] = max(-g, floor)
    ncomp = _count(lg, ug, soft)
    status, it, primal, stat, scale, mu = LQ_CAPPED, 0, np.inf, np.inf, 1.0, np.inf
    for it in range(max_iter + 1):
        mu = _complementarity(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2, 0.0)
        stat, primal, scale, lmax = _residuals(A, B, Q, M, R, q, r, x, u, Gx, Gu, lg, ug, soft, rho1, rho2,
                                               gz, t, lam, s, lam2, pi, gu)
        if not (np.isfinite(stat) and np.isfinite(primal) and np.isfinite(mu)):
            return LQ_FAILED, it
        # multipliers of a feasible problem are bounded by its data; growing without bound
        # while the primal residual stalls is the certificate of hard rows that admit no
        # point (seen at 1e5 after 10 iterations and 1e100 after 20 on a cart past its
        # stopping distance from the track's end)
        if lmax > 1e8 * scale:
            return LQ_INFEASIBLE, it
        # (the duality gap Σ λ t bounds the cost's error: it is held to tol, not its mean)
        if stat <= tol * scale and primal <= tol * scale and mu * ncomp <= tol * scale:
            return LQ_SOLVED, it
        if it == max_iter:
            break
        # ---- predictor (affine scaling: no centring)
        newton_weights(lg, ug, soft, rho1, rho2, gz, t, lam, s, lam2, 0.0, dt, dlam, ds, dlam2,
                        False, W, E)
        newton_lq_data(Q, M, R, q, r, x, u, Gx, Gu, W, E, Qt, Mt, Rt, qt, rt, True)
        if not lq_backward(T - 1, A, B, c0, Qt, Mt, Rt, qt, rt, mode0, val, -1, ws):
            return _near(stat, primal, mu * ncomp, scale), it
        for i in range(nx):
            pi[0, i] = 0.0        # (Δx_0 = 0; pi is scratch until the next residuals)
        lq_forward(pi[0], A, B, c0, K, kv, dx, du)
        constraint_values(Gx, Gu, dx, du, gd, B)
        newton_directions(lg, ug, soft, rho1, rho2, gz, gd, t, lam, s, lam2, 0.0, False, dt, dlam, ds, dlam2)
        alpha = max_step(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2)
        mu_aff = _complementarity(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2, alpha)
        sig = (mu_aff / mu) ** 3 if mu > 0.0 else 0.0
        sig = min(sig, 1.0)
        # ---- corrector (centring σμ and the second-order term), on the same factorization
        newton_weights(lg, ug, soft, rho1, rho2, gz, t, lam, s, lam2, sig * mu, dt, dlam, ds, dlam2,
                        True, W, E)
        newton_lq_data(Q, M, R, q, r, x, u, Gx, Gu, W, E, Qt, Mt, Rt, qt, rt, False)
        if not gradient_sweep(A, B, qt, rt, ws):
            return _near(stat, primal, mu * ncomp, scale), it
        lq_forward(pi[0], A, B, c0, K, kv, dx, du)
        constraint_values(Gx, Gu, dx, du, gd, B)
        newton_directions(lg, ug, soft, rho1, rho2, gz, gd, t, lam, s, lam2, sig * mu, True,
                          dt, dlam, ds, dlam2)
        alpha = min(1.0, 0.995 * max_step(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2))
        for k in range(T + 1):
            for i in range(nx):
                x[k, i] += alpha * dx[k, i]
            if k < T:
                for a in range(m):
                    u[k, a] += alpha * du[k, a]
            for i in range(nc):
                gz[k, i] += alpha * gd[k, i]
                for side in range(2):
                    t[side, k, i] += alpha * dt[side, k, i]
                    lam[side, k, i] += alpha * dlam[side, k, i]
                    if soft[k, i] != 0:
                        s[side, k, i] += alpha * ds[side, k, i]
                        lam2[side, k, i] += alpha * dlam2[side, k, i]
    # the cap: near a solution (CAPPED) or with hard rows that admit no point (INFEASIBLE)
    if primal > 1e-6 * (1.0 + scale):
        return LQ_INFEASIBLE, it
    return status, it


# What the compiled MPC engine's generated module takes from this module, in order.
KERNEL = ("_count", "_near", "_complementarity", "_residuals", "solve_lq_ipm")
