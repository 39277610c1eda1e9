"""The fused MPC step of the compiled engine, written once for every plant.

This file is not imported for use: :mod:`idmpc.nmpc.kernel` copies everything below
the marker into the generated module of a plant, beside that plant's ``lin`` and
``out`` (:mod:`idmpc.nmpc.codegen`), and numba compiles the whole. The stand-ins
above the marker only make the file importable and lintable on its own.
"""

import math

from idmpc._jit import njit


def lin(X, U, k, dt, A, B, c, P):  # stand-in: the plant's RK4 map linearized at stage k
    raise NotImplementedError


def out(X, k, Y, J, P):  # stand-in: the plant's output map and Jacobian at stage k
    raise NotImplementedError


N_STATES = N_OUTPUTS = NX = NU = 1   # stand-ins: the plant's sizes, constants in the module


def _views(fb, ib, T):  # stand-in: replaced by the generated unpacking (kernel.STEP_LAYOUT)
    raise NotImplementedError


# --- kernel ---
from idmpc.qp.riccati import LQ_FAILED, LQ_INFEASIBLE, LQ_SOLVED, _dims  # noqa: E402, I001  (replaced)
from idmpc.qp.riccati import solve_lq_penalized  # noqa: E402  (replaced)


STEP_NOT_FINITE = 4    # statuses of mpc_step beyond solve_lq's
STEP_BAD_STATE = 5


@njit
def _wrap_angle(a):  # idmpc.nmpc.slmpc.wrap_angle for one float, compiled in
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit
def take1(buf, o, a):
    """buf[o : o+a] and the offset after it (a view)."""
    return buf[o:o + a], o + a


@njit
def take2(buf, o, a, b):
    """The next a·b entries of buf as an (a, b) view, and the offset after them."""
    return buf[o:o + a * b].reshape((a, b)), o + a * b


@njit
def take3(buf, o, a, b, c):
    """The next a·b·c entries of buf as an (a, b, c) view, and the offset after them."""
    return buf[o:o + a * b * c].reshape((a, b, c)), o + a * b * c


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
def mpc_step(x_meas, u_prev, first, xp_old, up_old, W_old, xp, up, W, fb, ib, Ts, lti, max_iter,
             pdas_passes):
    """One MPC sample: shift, linearize, build and solve the LQ problem, store the plan.

    fb, ib: the flat buffers of kernel.STEP_LAYOUT (weights, bounds, references, the LQ data and the
    solver's workspace), with Q, M, R from :func:`stage_weights` (Q is rewritten here
    only with an output cost); r and the augmented rows of q stay zero.

    Reads the previous plan (xp_old, up_old and the working set W_old = (Wb, Wr), shape
    (2, T, m)) and writes the new one (xp, up, W); the caller's other arrays are untouched
    but for the scratch in fb. Nothing is allocated here. Returns (status, QP iterations,
    SQP iterations done) with the status of :func:`idmpc.qp.riccati.solve_lq`'s last
    successful solve; on INFEASIBLE or FAILED in the first the plan is the shifted
    previous one, in a later one the previous iterate.
    """
    T = xp.shape[0] - 1
    # every array lives in the flat buffers fb, ib: a numba call pays ~80 ns per array
    # argument to check and unpack it, so two buffers instead of ~60 arrays take ~4 µs off
    # every step; the views are cut here, in code generated from kernel.STEP_LAYOUT
    (wx2, PT, target, wy2, yref, ulo, uhi, A, B, c, Q, M, R, q, r, lo, hi, x0a, xs, us, Y, J, dlo, dhi,
     wrap, ws, xlo, xhi, wpen, region, Qd0, q0, ut, xt, sx, su, trust, sqp,
     par) = _views(fb, ib, T)   # @views
    wb_old, wr_old, wb, wr = W_old[0], W_old[1], W[0], W[1]
    _, nx, m = _dims(B)
    n, ny = N_STATES, N_OUTPUTS
    aug = nx > n
    out_cost = False       # (a plant's outputs cost only with output weights)
    for a in range(ny):
        out_cost = out_cost or wy2[a] > 0.0
    # the caller's arrays are checked here, where it is cheap (STEP_BAD_STATE: the plan
    # arrays do not fit this controller; STEP_NOT_FINITE: the measurement is not n
    # finite numbers)
    if (xp_old.shape[0] != T + 1 or xp_old.shape[1] != n or up_old.shape[0] != T or up_old.shape[1] != m
            or W_old.shape[1] != T or W_old.shape[2] != m or u_prev.shape[0] != m
            or xp.shape[1] != n or up.shape[0] != T or W.shape[1] != T):
        return STEP_BAD_STATE, 0, 0
    if x_meas.shape[0] != n:
        return STEP_NOT_FINITE, 0, 0
    for i in range(n):
        if not math.isfinite(x_meas[i]):
            return STEP_NOT_FINITE, 0, 0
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
    # ---- SQP iterations (one by default): linearize along the plan, build the LQ problem
    # around it and solve; later iterations take a trust-region-limited step
    status, iters, done = LQ_SOLVED, 0, 0
    for it_sqp in range(max(sqp[0], 1)):
        # ---- linearize along the shifted plan (or once at (x_t, u_{t−1}): the thesis's LTI,
        # with u_{t−1} put in us[0], scratch until the solve)
        if lti:
            for a in range(m):
                us[0, a] = u_prev[a]
            lin(xp, us, 0, Ts, A, B, c, par)
            for k in range(1, T):
                for i in range(n):
                    for j in range(n):
                        A[k, i, j] = A[0, i, j]
                    for j in range(m):
                        B[k, i, j] = B[0, i, j]
                    c[k, i] = c[0, i]
        else:
            for k in range(T):
                lin(xp, up, k, Ts, A, B, c, par)
        # ---- cost: the quadratic weights are constant (stage_weights, once) except where a
        # Gauss–Newton output term changes them; the linear terms follow the references
        # (angles wrapped to the nearest copy of the target) and the output residuals
        for k in range(T + 1):
            for i in range(n):
                ref = target[i]
                if wrap[i]:
                    ref = xp[k, i] - _wrap_angle(xp[k, i] - target[i])
                x0a[i] = ref          # (scratch: the reference of this stage)
            for i in range(n):
                if k < T:
                    q[k, i] = -2.0 * wx2[i] * x0a[i]
                else:
                    s = 0.0
                    for j in range(n):
                        s += PT[i, j] * x0a[j]
                    q[k, i] = -2.0 * s
            if out_cost:
                for i in range(n):
                    for j in range(n):
                        Q[k, i, j] = 2.0 * PT[i, j] if k == T else (2.0 * wx2[i] if i == j else 0.0)
                out(xp, k, Y, J, par)
                for a in range(ny):
                    res = Y[a] - yref[k, a]
                    for j in range(n):
                        res -= J[a, j] * xp[k, j]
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
        iu = n if aug else -1
        for k in range(T + 1):            # the shifted plan: where a state penalty's pieces start
            for i in range(n):
                xs[k, i] = xp[k, i]
        # one call site of the solver (solve_lq inside; without a state penalty it is called
        # once and returned): each site is another inlined copy for LLVM to compile
        st, itq = solve_lq_penalized(x0a, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, iu, us, xs, wb, wr,
                                       ws, max_iter, pdas_passes, xlo, xhi, wpen, region, Qd0, q0, ut, xt, 30)
        iters += itq
        if st == LQ_INFEASIBLE or st == LQ_FAILED:
            for k in range(T):
                for a in range(m):
                    wb[k, a] = 0
                    wr[k, a] = 0
            if it_sqp == 0:
                return st, iters, 0     # the plan stays the shifted previous one
            break                       # keep the previous iterate
        status = st
        if it_sqp > 0:
            # trust region on the SQP step (∞-norm in the scaled variables, as the OSQP
            # engine): a long step leaves the region where the linearization holds
            big = 0.0
            for k in range(T + 1):
                for i in range(n):
                    big = max(big, abs(xs[k, i] - xp[k, i]) / sx[i])
            for k in range(T):
                for a in range(m):
                    big = max(big, abs(us[k, a] - up[k, a]) / su[a])
            if big > trust[0]:
                alpha = trust[0] / big
                for k in range(T + 1):
                    for i in range(n):
                        xs[k, i] = xp[k, i] + alpha * (xs[k, i] - xp[k, i])
                for k in range(T):
                    for a in range(m):
                        us[k, a] = up[k, a] + alpha * (us[k, a] - up[k, a])
        for k in range(T + 1):
            for i in range(n):
                xp[k, i] = xs[k, i]
        for k in range(T):
            for a in range(m):
                up[k, a] = min(max(us[k, a], ulo[a]), uhi[a])
        done += 1
    return status, iters, done
