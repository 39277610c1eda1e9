"""The closed loop of a linear MPC on the compiled kernel: plant, observer, QP, in one call.

V_app evaluates hundreds of closed loops of ~100 samples per Hessian and per Monte Carlo
run; with the LTI plant, the linear observer of :mod:`idmpc.control.prediction` and the
Riccati solver all compiled, a sample costs the QP solve and nothing else.
"""

from __future__ import annotations

import numpy as np

from idmpc._jit import njit
from idmpc.qp.riccati import LQ_CAPPED, solve_lq

__all__ = ["lq_mpc_closed_loop"]


@njit
def lq_mpc_closed_loop(A0, B0, C0, v, r, Sm, Sy, Dm, Dy, Am, Bmy, Bmu, iprev, Cp, scale,
                       x0a, A, B, c, Q, M, R, q, rr, lo, hi, dlo, dhi, iu, uplan, xs, Wb, Wr, ws,
                       max_iter, y_out, u_out):
    """Simulate plant x⁺ = A0 x + B0 u, y = C0 x + v with the MPC; fills y_out, u_out.

    The MPC's stage data (A…dhi, from ``LinearMPC``) are fixed; per sample only x0a (the
    observer's s₀ and u_{k−1}) and q (2 Cᵀ(d̂ − r_{k+j}), the preview held at the end)
    change, and the plan and working set are shifted. Returns (code, k, iterations):
    code 0 done, 1 diverged at sample k (|y| ≥ scale), 2 the QP at sample k was
    infeasible or failed (the caller reruns that loop step by step).
    """
    N = v.shape[0]
    n0, nm, n = A0.shape[0], Am.shape[0], Sm.shape[0]
    T = uplan.shape[0]
    x = np.zeros(n0)
    xn = np.zeros(n0)
    mem = np.zeros(nm)
    mn = np.zeros(nm)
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
            x0a[i] = s
        x0a[n] = mem[iprev]
        for j in range(1, T + 1):
            e = 2.0 * (d - r[min(k + j, N - 1)])
            for i in range(n):
                q[j, i] = e * Cp[i]
        if k > 0:
            for j in range(T - 1):
                uplan[j, 0] = uplan[j + 1, 0]
                Wb[j, 0] = Wb[j + 1, 0]
                Wr[j, 0] = Wr[j + 1, 0]
        status, it = solve_lq(x0a, A, B, c, Q, M, R, q, rr, lo, hi, dlo, dhi, iu, uplan, xs, Wb, Wr, ws,
                              max_iter, 6)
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
