"""The Newton step of the Riccati interior point (:mod:`idmpc.qp.ipm`).

Per constraint side the Newton equations eliminate the slack, multiplier (and, for a
soft side, its slack's pair): :func:`newton_weights` gives each row's weight W and
gradient term E, :func:`newton_lq_data` adds them to the LQ data (H + Gᵀ diag(W) G),
one Riccati factorization (:func:`idmpc.qp.riccati.lq_backward`) solves for Δz,
:func:`gradient_sweep` re-solves on that factorization for Mehrotra's corrector, and
:func:`newton_directions` and :func:`max_step` recover the side variables' steps and the
longest step that keeps them positive.

Compiled by numba when it is available; ``KERNEL`` names what the compiled MPC engine's
generated module takes from here.
"""

from __future__ import annotations

import numpy as np

from idmpc._jit import njit
from idmpc.qp.riccati import lq_dims

__all__ = ["KERNEL", "constraint_values", "gradient_sweep", "max_step", "newton_directions",
           "newton_lq_data", "newton_weights", "side_terms"]


@njit
def constraint_values(Gx, Gu, x, u, out, B):
    """out[k, :] = Gx_k x_k + Gu_k u_k at every stage (Gu not at k = T; B gives the sizes).

    (A loop over the stages inside, not a call per stage: a call numba does not inline
    costs ~50 ns in reference counts of its array arguments; so are the sides' bounds
    written out below rather than read through a helper.)
    """
    T, nx, m = lq_dims(B)
    nc = Gx.shape[1]
    for k in range(T + 1):
        for i in range(nc):
            s = 0.0
            for j in range(nx):
                s += Gx[k, i, j] * x[k, j]
            if k < T:
                for j in range(m):
                    s += Gu[k, i, j] * u[k, j]
            out[k, i] = s


@njit(inline="always")
def side_terms(g, tt, ll, ss, l2, r1, r2, soft, sig_mu, cc, cc2):
    """One side's Newton terms (module docstring), scalars only (inlined: no call cost).

    g: the side's g = σ G z − b; tt, ll: its slack and multiplier; ss, l2: a soft side's
    s and λ₂; r1, r2: its ρ1, ρ2; cc, cc2: Mehrotra's correction Δt Δλ, Δs Δλ₂ (0 in the
    predictor). Returns (r_p, r_s, w, e, w₂, e₂, D) (r_s, w₂, e₂, D zero for a hard side).
    """
    rc = ll * tt - sig_mu + cc
    if soft:
        rp = g - ss + tt
        rs = r1 + 2.0 * r2 * ss - ll - l2
        w2, e2 = l2 / ss, -(l2 * ss - sig_mu + cc2) / ss
        w = ll / tt
        return rp, rs, w, (ll * rp - rc) / tt, w2, e2, 2.0 * r2 + w + w2
    rp = g + tt
    return rp, 0.0, ll / tt, (ll * rp - rc) / tt, 0.0, 0.0, 0.0


@njit
def newton_weights(lg, ug, soft, rho1, rho2, gz, t, lam, s, lam2, sig_mu, dt, dlam, ds, dlam2,
                    corrector, W, E):
    """Per row: the Hessian weight W and gradient coefficient E of the Newton step's LQ
    problem (both sides summed), for the centring target sig_mu; with ``corrector`` the
    complementarity residual gains Mehrotra's second-order term from the affine step
    (dt, dlam, ds, dlam2)."""
    T1, nc = gz.shape
    for k in range(T1):
        for i in range(nc):
            Wk, Ek = 0.0, 0.0
            for side in range(2):
                b = (-lg[k, i] if side == 0 else ug[k, i])
                if not np.isfinite(b):
                    continue
                sg = -1.0 if side == 0 else 1.0
                g = sg * gz[k, i] - b
                cc = dt[side, k, i] * dlam[side, k, i] if corrector else 0.0
                cc2 = ds[side, k, i] * dlam2[side, k, i] if corrector else 0.0
                ll = lam[side, k, i]
                _, rs, w, e, w2, e2, D = side_terms(g, t[side, k, i], ll, s[side, k, i], lam2[side, k, i],
                                                     rho1[k, i], rho2[k, i], soft[k, i] != 0, sig_mu, cc,
                                                     cc2)
                if soft[k, i] != 0:
                    Wk += w * (2.0 * rho2[k, i] + w2) / D
                    Ek += sg * (ll + e - w * (e + e2 - rs) / D)
                else:
                    Wk += w
                    Ek += sg * (ll + e)
            W[k, i], E[k, i] = Wk, Ek


@njit
def newton_lq_data(Q, M, R, q, r, x, u, Gx, Gu, W, E, Qt, Mt, Rt, qt, rt, hessian):
    """The Newton step's LQ data: H + Gᵀ diag(W) G (only with ``hessian``: the corrector
    shares the predictor's, W does not depend on the centring) and ∇J(z) + Gᵀ E."""
    T, nx, m = lq_dims(M)
    nc = W.shape[1]
    for k in range(T + 1):
        for i in range(nx):
            s = q[k, i]
            for j in range(nx):
                s += Q[k, i, j] * x[k, j]
            if k < T:
                for a in range(m):
                    s += M[k, i, a] * u[k, a]
            for l in range(nc):
                s += Gx[k, l, i] * E[k, l]
            qt[k, i] = s
        if k < T:
            for a in range(m):
                s = r[k, a]
                for b in range(m):
                    s += R[k, a, b] * u[k, b]
                for i in range(nx):
                    s += M[k, i, a] * x[k, i]
                for l in range(nc):
                    s += Gu[k, l, a] * E[k, l]
                rt[k, a] = s
        if not hessian:
            continue
        for i in range(nx):
            for j in range(nx):
                Qt[k, i, j] = Q[k, i, j]
        if k < T:
            for i in range(nx):
                for a in range(m):
                    Mt[k, i, a] = M[k, i, a]
            for a in range(m):
                for b in range(m):
                    Rt[k, a, b] = R[k, a, b]
        for l in range(nc):              # rank-one updates W_l g_l g_lᵀ, skipping zeros
            wl = W[k, l]
            if wl == 0.0:
                continue
            for i in range(nx):
                gi = Gx[k, l, i] * wl
                if gi == 0.0:
                    continue
                for j in range(nx):
                    Qt[k, i, j] += gi * Gx[k, l, j]
                if k < T:
                    for a in range(m):
                        Mt[k, i, a] += gi * Gu[k, l, a]
            if k < T:
                for a in range(m):
                    ga = Gu[k, l, a] * wl
                    if ga == 0.0:
                        continue
                    for b in range(m):
                        Rt[k, a, b] += ga * Gu[k, l, b]


@njit
def gradient_sweep(A, B, qt, rt, ws):
    """The Riccati sweep for a new gradient on the factorization of the last
    :func:`lq_backward` (every input free, c = 0): p_k = h_x + K_kᵀ h_u, kv_k = −H_uu⁻¹ h_u.
    O(T (n + m) n) instead of O(T (n + m)³): Mehrotra's corrector costs a fraction of the
    predictor. False when H_uu is not positive definite (it was in lq_backward)."""
    p, K, kv, Huu = ws[1], ws[2], ws[3], ws[4]
    L, rk = ws[14], ws[16]
    T, nx, m = lq_dims(B)
    for i in range(nx):
        p[T, i] = qt[T, i]
    for k in range(T - 1, -1, -1):
        for a in range(m):
            s = rt[k, a]
            for l in range(nx):
                s += B[k, l, a] * p[k + 1, l]
            rk[a] = s
        for i in range(nx):
            s = qt[k, i]
            for l in range(nx):
                s += A[k, l, i] * p[k + 1, l]
            for a in range(m):
                s += K[k, a, i] * rk[a]
            p[k, i] = s
        for ia in range(m):               # H_uu = L Lᵀ, then kv = −L⁻ᵀ L⁻¹ h_u
            for ib in range(ia + 1):
                s = Huu[k, ia, ib]
                for l in range(ib):
                    s -= L[ia, l] * L[ib, l]
                if ia == ib:
                    if not s > 0.0:
                        return False
                    L[ia, ia] = np.sqrt(s)
                else:
                    L[ia, ib] = s / L[ib, ib]
        for ia in range(m):
            s = rk[ia]
            for l in range(ia):
                s -= L[ia, l] * kv[k, l]
            kv[k, ia] = s / L[ia, ia]
        for ia in range(m - 1, -1, -1):
            s = kv[k, ia]
            for l in range(ia + 1, m):
                s -= L[l, ia] * kv[k, l]
            kv[k, ia] = s / L[ia, ia]
        for a in range(m):
            kv[k, a] = -kv[k, a]
    return True


@njit
def newton_directions(lg, ug, soft, rho1, rho2, gz, gd, t, lam, s, lam2, sig_mu, corrector,
                      dt, dlam, ds, dlam2):
    """Δt, Δλ (and Δs, Δλ₂ of soft sides) from a = σ G Δz (gd holds G Δz); the
    corrector's residuals use the affine directions held in dt, … on entry."""
    T1, nc = gz.shape
    for k in range(T1):
        for i in range(nc):
            for side in range(2):
                b = (-lg[k, i] if side == 0 else ug[k, i])
                if not np.isfinite(b):
                    dt[side, k, i], dlam[side, k, i], ds[side, k, i], dlam2[side, k, i] = 0.0, 0.0, 0.0, 0.0
                    continue
                sg = -1.0 if side == 0 else 1.0
                g = sg * gz[k, i] - b
                a = sg * gd[k, i]
                cc = dt[side, k, i] * dlam[side, k, i] if corrector else 0.0
                cc2 = ds[side, k, i] * dlam2[side, k, i] if corrector else 0.0
                rp, rs, w, e, w2, e2, D = side_terms(g, t[side, k, i], lam[side, k, i], s[side, k, i],
                                                     lam2[side, k, i], rho1[k, i], rho2[k, i],
                                                     soft[k, i] != 0, sig_mu, cc, cc2)
                if soft[k, i] != 0:
                    dss = (e + e2 + w * a - rs) / D
                    ds[side, k, i] = dss
                    dt[side, k, i] = -rp - a + dss
                    dlam[side, k, i] = e + w * (a - dss)
                    dlam2[side, k, i] = e2 - w2 * dss
                else:
                    dt[side, k, i] = -rp - a
                    dlam[side, k, i] = e + w * a
                    ds[side, k, i], dlam2[side, k, i] = 0.0, 0.0


@njit
def max_step(lg, ug, soft, t, lam, s, lam2, dt, dlam, ds, dlam2):
    """The largest α ≤ 1 that keeps every slack and multiplier ≥ 0."""
    T1, nc = t.shape[1], t.shape[2]
    alpha = 1.0
    for k in range(T1):
        for i in range(nc):
            for side in range(2):
                if not np.isfinite(-lg[k, i] if side == 0 else ug[k, i]):
                    continue
                if dt[side, k, i] < 0.0:
                    alpha = min(alpha, -t[side, k, i] / dt[side, k, i])
                if dlam[side, k, i] < 0.0:
                    alpha = min(alpha, -lam[side, k, i] / dlam[side, k, i])
                if soft[k, i] != 0:
                    if ds[side, k, i] < 0.0:
                        alpha = min(alpha, -s[side, k, i] / ds[side, k, i])
                    if dlam2[side, k, i] < 0.0:
                        alpha = min(alpha, -lam2[side, k, i] / dlam2[side, k, i])
    return alpha


# What the compiled MPC engine's generated module takes from this module, in order.
KERNEL = ("constraint_values", "side_terms", "newton_weights", "newton_lq_data", "gradient_sweep",
          "newton_directions", "max_step")
