"""The closed loop of a linear MPC on the compiled kernel: plant, observer, QP, in one call.

V_app evaluates hundreds of closed loops of ~100 samples per Hessian and per Monte Carlo
run; with the LTI plant, the linear observer of :mod:`idmpc.control.prediction` and the
Riccati solver all compiled, a sample costs the QP solve and nothing else.
"""

from __future__ import annotations

import numpy as np

from idmpc._jit import njit
from idmpc.qp.active_set import solve_lq
from idmpc.qp.riccati import LQ_CAPPED

__all__ = ["lq_mpc_closed_loop", "lq_mpc_sample"]


@njit
def lq_mpc_sample(s0, u_prev, d, preview, Cp, ur_gain, shift, x0a, A, B, c, Q, M, R, q, rr, lo, hi, dlo, dhi,
                  iu, uplan, xs, Wb, Wr, ws, max_iter):
    """One sample of the linear MPC on the kernel: its QP data, the warm start, the solve.

    x0a ← (s₀, u_{k−1}) (s₀ alone when iu < 0);
    q_j ← 2 Cᵀ(d̂ − r_j) for the preview r_1…r_T and r_j ← ur_gain (r_j − d̂) (the
    steady-state input target; 0 without one); with ``shift`` the
    previous plan and working set move one stage. Returns :func:`solve_lq`'s (status,
    iterations); the input is uplan[0, 0].
    """
    n = s0.shape[0]
    T = uplan.shape[0]
    for i in range(n):
        x0a[i] = s0[i]
    if iu >= 0:   # the state carries u_{k−1} when the rate enters the problem
        x0a[iu] = u_prev
    for j in range(1, T + 1):
        e = 2.0 * (d - preview[j - 1])
        for i in range(n):
            q[j, i] = e * Cp[i]
        rr[j - 1, 0] = ur_gain * (preview[j - 1] - d)   # the input target (0: none)
    if shift:
        for j in range(T - 1):
            uplan[j, 0] = uplan[j + 1, 0]
            Wb[j, 0] = Wb[j + 1, 0]
            Wr[j, 0] = Wr[j + 1, 0]
    return solve_lq(x0a, A, B, c, Q, M, R, q, rr, lo, hi, dlo, dhi, iu, uplan, xs, Wb, Wr, ws, max_iter, 6)


@njit
def lq_mpc_closed_loop(A0, B0, C0, v, r, Sm, Sy, Dm, Dy, Am, Bmy, Bmu, iprev, Cp, ur_gain, scale,
                       x0a, A, B, c, Q, M, R, q, rr, lo, hi, dlo, dhi, iu, uplan, xs, Wb, Wr, ws,
                       max_iter, y_out, u_out):
    """Simulate plant x⁺ = A0 x + B0 u, y = C0 x + v with the MPC; fills y_out, u_out.

    The MPC's stage data (A…dhi, from ``LinearMPC``) are fixed; each sample runs the
    observer (s₀, d̂ from the memory and y_k) and :func:`lq_mpc_sample` with the preview
    r_{k+1…k+T} held at the end. Returns (code, k, iterations): code 0 done, 1 diverged
    at sample k (|y| ≥ scale), 2 the QP at sample k was infeasible or failed (the caller
    reruns that loop step by step, where the softened-QP fallback lives).
    """
    N = v.shape[0]
    n0, nm, n = A0.shape[0], Am.shape[0], Sm.shape[0]
    T = uplan.shape[0]
    x = np.zeros(n0)
    xn = np.zeros(n0)
    mem = np.zeros(nm)
    mn = np.zeros(nm)
    s0 = np.zeros(n)
    preview = np.zeros(T)
    iters = 0
    for k in range(N):
        yk = v[k]
        for i in range(n0):
            yk += C0[i] * x[i]
        if not abs(yk) < scale:
            return 1, k, iters
        d = Dy * yk
        for i in range(nm):
            d += Dm[i] * mem[i]
        for i in range(n):
            s = Sy[i] * yk
            for j in range(nm):
                s += Sm[i, j] * mem[j]
            s0[i] = s
        for j in range(T):
            preview[j] = r[min(k + 1 + j, N - 1)]
        status, it = lq_mpc_sample(s0, mem[iprev], d, preview, Cp, ur_gain, k > 0, x0a, A, B, c, Q, M, R, q,
                                   rr, lo, hi, dlo, dhi, iu, uplan, xs, Wb, Wr, ws, max_iter)
        iters += it
        if status > LQ_CAPPED:
            return 2, k, iters
        uk = uplan[0, 0]
        y_out[k] = yk
        u_out[k] = uk
        for i in range(nm):
            s = Bmy[i] * yk + Bmu[i] * uk
            for j in range(nm):
                s += Am[i, j] * mem[j]
            mn[i] = s
        for i in range(nm):
            mem[i] = mn[i]
        for i in range(n0):
            s = B0[i] * uk
            for j in range(n0):
                s += A0[i, j] * x[j]
            xn[i] = s
        for i in range(n0):
            x[i] = xn[i]
    return 0, N, iters
