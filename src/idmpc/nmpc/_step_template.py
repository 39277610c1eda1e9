"""The fused MPC step of the compiled engine, written once for every plant.

This file is not imported for use: :mod:`idmpc.nmpc.kernel` copies everything below
the marker into the generated module of a plant, beside that plant's ``lin`` and
``out`` (:mod:`idmpc.nmpc.codegen`), and numba compiles the whole. The stand-ins
above the marker only make the file importable and lintable on its own.
"""

import math

from idmpc._jit import njit


def lin(x, u, dt, F, Jx, Ju):  # stand-in: the plant's RK4 map and Jacobians
    raise NotImplementedError


def out(x, Y, J):  # stand-in: the plant's output map and Jacobian
    raise NotImplementedError


# --- kernel ---
from idmpc.qp.riccati import LQ_FAILED, LQ_INFEASIBLE, _dims, solve_lq  # noqa: E402  (replaced)


@njit
def _wrap_angle(a):  # idmpc.nmpc.slmpc.wrap_angle for one float, compiled in
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit
def stage_weights(Q, M, R, wx2, wu2, wd2, PT, n):
    """The constant quadratic weights: tracking, input, rate (on the augmented state)
    and terminal; the linear terms are zero here (mpc_step writes them each sample)."""
    T, nx, m = _dims(M)
    aug = nx > n
    Q[:, :, :] = 0.0
    M[:, :, :] = 0.0
    R[:, :, :] = 0.0
    for k in range(T):
        for i in range(n):
            Q[k, i, i] = 2.0 * wx2[i]
        for a in range(m):
            R[k, a, a] = 2.0 * (wu2[a] + wd2[a])
            if aug:
                Q[k, n + a, n + a] = 2.0 * wd2[a]
                M[k, n + a, a] = -2.0 * wd2[a]
    for i in range(n):
        for j in range(n):
            Q[T, i, j] = 2.0 * PT[i, j]


@njit
def mpc_step(x_meas, u_prev, first, xp_old, up_old, wb_old, wr_old, xp, up, wb, wr,
             wx2, wu2, wd2, PT, target, wrap, wy2, yref, ulo, uhi, lti, Ts,
             A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, x0a, xs, us, ws, lbuf, max_iter, pdas_passes):
    """One MPC sample: shift, linearize, build and solve the LQ problem, store the plan.

    Q, M, R hold :func:`stage_weights` (Q is rewritten here only with an output cost);
    r and the augmented rows of q stay zero.

    Reads the previous plan (xp_old, up_old, wb_old, wr_old) and writes the new one
    (xp, up, wb, wr); the caller's arrays are otherwise untouched. ``A``…``us`` and
    ``ws`` are preallocated (:class:`idmpc.nmpc.kernel.KernelMPC`): nothing is allocated
    here. Returns (status, iterations) of :func:`idmpc.qp.riccati.solve_lq`; on
    INFEASIBLE or FAILED the plan is the shifted previous one.
    """
    T, nx, m = _dims(B)
    n = xp.shape[1]
    aug = nx > n
    F, Jx, Ju, Y, J = lbuf
    ny = Y.shape[0]
    # ---- shift the previous plan by one sample (the first sample holds x and u_{−1});
    # element loops: slice assignments cost ~50 ns each in compiled code (views, checks)
    for k in range(T + 1):
        src = k if first else min(k + 1, T)
        for i in range(n):
            xp[k, i] = x_meas[i] if (first or k == 0) else xp_old[src, i]
    for k in range(T):
        src = min(k + 1, T - 1)
        for a in range(m):
            if first:
                up[k, a] = u_prev[a]
                wb[k, a] = 0
                wr[k, a] = 0
            else:
                up[k, a] = up_old[src, a]
                wb[k, a] = wb_old[src, a]
                wr[k, a] = wr_old[src, a]
    # ---- linearize along the shifted plan (or once at (x_t, u_{t−1}): the thesis's LTI)
    for k in range(T):
        if lti and k > 0:
            for i in range(n):
                for j in range(n):
                    A[k, i, j] = A[0, i, j]
                for j in range(m):
                    B[k, i, j] = B[0, i, j]
                c[k, i] = c[0, i]
            continue
        xk = x_meas if lti else xp[k]
        uk = u_prev if lti else up[k]
        lin(xk, uk, Ts, F, Jx, Ju)
        for i in range(n):
            s = F[i]
            for j in range(n):
                A[k, i, j] = Jx[i, j]
                s -= Jx[i, j] * xk[j]
            for j in range(m):
                B[k, i, j] = Ju[i, j]
                s -= Ju[i, j] * uk[j]
            c[k, i] = s
    # ---- cost: the quadratic weights are constant (stage_weights, once) except where a
    # Gauss–Newton output term changes them; the linear terms follow the references
    # (angles wrapped to the nearest copy of the target) and the output residuals
    for k in range(T + 1):
        xk = xp[k]
        for i in range(n):
            ref = target[i]
            if wrap[i]:
                ref = xk[i] - _wrap_angle(xk[i] - target[i])
            x0a[i] = ref          # (scratch: the reference of this stage)
        for i in range(n):
            if k < T:
                q[k, i] = -2.0 * wx2[i] * x0a[i]
            else:
                s = 0.0
                for j in range(n):
                    s += PT[i, j] * x0a[j]
                q[k, i] = -2.0 * s
        if ny > 0:
            for i in range(n):
                for j in range(n):
                    Q[k, i, j] = 2.0 * PT[i, j] if k == T else (2.0 * wx2[i] if i == j else 0.0)
            out(xk, Y, J)
            for a in range(ny):
                res = Y[a] - yref[k, a]
                for j in range(n):
                    res -= J[a, j] * xk[j]
                for i in range(n):
                    q[k, i] += 2.0 * J[a, i] * wy2[a] * res
                    for j in range(n):
                        Q[k, i, j] += 2.0 * J[a, i] * wy2[a] * J[a, j]
    for i in range(n):
        x0a[i] = x_meas[i]
    if aug:
        for a in range(m):
            x0a[n + a] = u_prev[a]
    for k in range(T):
        for a in range(m):
            us[k, a] = up[k, a]
    status, iters = solve_lq(x0a, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, n if aug else -1,
                             us, xs, wb, wr, ws, max_iter, pdas_passes)
    if status == LQ_INFEASIBLE or status == LQ_FAILED:
        for k in range(T):
            for a in range(m):
                wb[k, a] = 0
                wr[k, a] = 0
        return status, iters
    for k in range(T + 1):
        for i in range(n):
            xp[k, i] = xs[k, i]
    for k in range(T):
        for a in range(m):
            up[k, a] = min(max(us[k, a], ulo[a]), uhi[a])
    return status, iters

