"""The helpers of the compiled engine's fused MPC step, written once for every plant.

Not imported for use: :mod:`idmpc.nmpc.render` takes the functions and constants that
``KERNEL`` names into the generated module of a plant, beside that plant's ``lin``,
``out`` and ``rhs`` (:mod:`idmpc.nmpc.codegen`) and the step itself (rendered from
``templates/mpc_step.py.tmpl``), and numba compiles the whole. The stand-ins for the
plant's functions and sizes only make the file importable and lintable on its own.
"""

import math

from idmpc._jit import njit


def lin(X, U, k, dt, A, B, c, P):  # stand-in: the plant's RK4 map linearized at stage k
    raise NotImplementedError


def lin_stages(X, U, T, dt, A, B, c, P):  # stand-in: lin at stages 0 … T−1
    raise NotImplementedError


def out(X, k, U, ku, Y, J, D, P):  # stand-in: the plant's output map and Jacobians at stage k
    raise NotImplementedError


def rhs(X, U, F, P):  # stand-in: the plant's right-hand side f(x, u) into F
    raise NotImplementedError


def lin_zoh(X, U, k, Ts, A, B, c, zw, P):  # stand-in: idmpc.nmpc._zoh_template's exact ZOH
    raise NotImplementedError


N_STATES = N_OUTPUTS = NX = NU = 1   # stand-ins: the plant's sizes, constants in the module
OUTPUT_READS_INPUT = 0               # stand-in: 1 where the plant's outputs read the input
PLAN_BOUND = 1e6   # stand-in: idmpc.nmpc.records.PLAN_BOUND, a constant in the module


STEP_NOT_FINITE = 4    # statuses of mpc_step beyond solve_lq's
STEP_BAD_STATE = 5
STEP_PLAN_DIVERGED = 6


@njit
def plan_ok(xs, us, sx, n):
    """Whether a solved plan can be acted on: finite, every predicted state within
    ±PLAN_BOUND × its scale (:func:`idmpc.nmpc.records.plan_fault`, compiled in)."""
    for k in range(xs.shape[0]):
        for i in range(n):
            if not abs(xs[k, i]) <= PLAN_BOUND * sx[i]:     # (NaN fails too)
                return False
    for k in range(us.shape[0]):
        for a in range(us.shape[1]):
            if not math.isfinite(us[k, a]):
                return False
    return True


@njit
def _wrap_angle(a):  # idmpc.nmpc.settings.wrap_angle for one float, compiled in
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
def stage_weights(Q, M, R, Qx, Ru, wd2, Sx, PT, n):
    """The constant quadratic weights (the problem's Q, R, cross weight S, rate weight on
    the augmented state, and P); the linear terms are zero here (mpc_step writes them each
    sample)."""
    # (the array's shape, not lq_dims: once per controller, and run as plain Python by the
    # exports and the c engine, where a call of the module's compiled lq_dims would start numba)
    T, nx, m = M.shape[0], M.shape[1], M.shape[2]
    aug = nx > n
    Q[:, :, :] = 0.0
    M[:, :, :] = 0.0
    R[:, :, :] = 0.0
    for k in range(T):
        for i in range(n):
            for j in range(n):
                Q[k, i, j] = 2.0 * Qx[i, j]
        for a in range(m):
            for b in range(m):
                R[k, a, b] = 2.0 * Ru[a, b]
            R[k, a, a] += 2.0 * wd2[a]
            if aug:
                Q[k, n + a, n + a] = 2.0 * wd2[a]
                M[k, n + a, a] = -2.0 * wd2[a]
            for i in range(n):
                M[k, i, a] = 2.0 * Sx[i, a]
    for i in range(n):
        for j in range(n):
            Q[T, i, j] = 2.0 * PT[i, j]


@njit
def ekf_update(fb, idx, u, y, predict, Ts, npar):
    """One extended-Kalman-filter sample, compiled (:mod:`idmpc.nmpc.estimate`).

    One straight-line compiled algorithm, kept whole: numba inlines nothing across calls
    in its loops, and its stages read in the order of the mathematics.

    fb: one float buffer (a numba call pays per array argument) holding, in order, x (n),
    P (n, n), sv2 (ny), W (n, n), par (npar), the linearization's scratch X (1, n),
    U (1, m), A (1, n, n), B (1, n, m), c (1, n), the results xo (n), Po (n, n),
    K (n, ny), scratch, and the prediction's kind (1.0: by the exact ZOH of the
    linearization, :func:`lin_zoh`, with its scratch after it; else by RK4). From
    x̂_{k−1|k−1} = x, P and the input u applied since (``predict`` = 0 on the first sample:
    x, P are the prior), the measurement y of the states ``idx`` (noise
    variances sv2, process-noise covariance W) gives x̂_{k|k} in xo, its covariance in Po
    and the gain in K. Returns 0; 1 when y is not finite (nothing written); 2 when the
    innovation covariance is not positive definite.
    """
    ny, m = idx.shape[0], u.shape[0]
    n = N_STATES
    # (views cut with take1/2/3, as the step's: the same code translates to C)
    x, o = take1(fb, 0, n)
    P, o = take2(fb, o, n, n)
    sv2, o = take1(fb, o, ny)
    W, o = take2(fb, o, n, n)
    par, o = take1(fb, o, npar)
    X, o = take2(fb, o, 1, n)
    U, o = take2(fb, o, 1, m)
    A, o = take3(fb, o, 1, n, n)
    B, o = take3(fb, o, 1, n, m)
    c, o = take2(fb, o, 1, n)
    xo, o = take1(fb, o, n)
    Po, o = take2(fb, o, n, n)
    K, o = take2(fb, o, n, ny)
    L, o = take2(fb, o, ny, ny)      # scratch: the Cholesky factor of S
    e, o = take1(fb, o, ny)          #          the innovation
    T1, o = take2(fb, o, n, n)       #          (I − K H) P⁻
    # then the prediction's kind (1.0: the exact ZOH of the linearization at x̂, for stiff
    # plants; else RK4) and the ZOH's scratch (lin_zoh's zw)
    zoh, o = take1(fb, o, 1)
    zF, o = take1(fb, o, n)
    zJx, o = take2(fb, o, n, n)
    zJu, o = take2(fb, o, n, m)
    zZ, o = take2(fb, o, n + m + 1, n + m + 1)
    zE, o = take2(fb, o, n + m + 1, n + m + 1)
    zW, o = take3(fb, o, 6, n + m + 1, n + m + 1)
    for a in range(ny):
        if not math.isfinite(y[a]):
            return 1
    if predict:
        for i in range(n):
            X[0, i] = x[i]
        for a in range(m):
            U[0, a] = u[a]
        if zoh[0] > 0.5:                            # F(x̂, u) = A x̂ + B u + c, and A = ∂F/∂x
            zw = (zF, zJx, zJu, zZ, zE, zW)
            lin_zoh(X, U, 0, Ts, A, B, c, zw, par)
        else:
            lin(X, U, 0, Ts, A, B, c, par)
        for i in range(n):
            s = c[0, i]
            for j in range(n):
                s += A[0, i, j] * x[j]
            for a in range(m):
                s += B[0, i, a] * u[a]
            xo[i] = s
        for i in range(n):                          # P⁻ = A P Aᵀ + W (Po holds A P first)
            for q in range(n):
                s = 0.0
                for p in range(n):
                    s += A[0, i, p] * P[p, q]
                X[0, q] = s                         # (row i of A P, scratch)
            for j in range(n):
                s = W[i, j]
                for q in range(n):
                    s += X[0, q] * A[0, j, q]
                Po[i, j] = s
    else:
        for i in range(n):
            xo[i] = x[i]
            for j in range(n):
                Po[i, j] = P[i, j]
    # S = H P⁻ Hᵀ + V (H selects the measured states), its Cholesky factor L (ny is small)
    for a in range(ny):
        for b in range(a + 1):
            s = Po[idx[a], idx[b]] + (sv2[a] if a == b else 0.0)
            for q in range(b):
                s -= L[a, q] * L[b, q]
            if a == b:
                if not s > 0.0:
                    return 2                        # S not positive definite: the filter is lost
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    # K = P⁻ Hᵀ S⁻¹: each row solves S kᵀ = (P⁻ Hᵀ)ᵀ by the two triangular sweeps
    for i in range(n):
        for a in range(ny):
            K[i, a] = Po[i, idx[a]]
    _gain(K, L)
    for a in range(ny):
        e[a] = y[a] - xo[idx[a]]
    for i in range(n):
        for a in range(ny):
            xo[i] += K[i, a] * e[a]
    # Joseph form: P = (I − K H) P⁻ (I − K H)ᵀ + K V Kᵀ, with (I − K H) P⁻ = P⁻ − K (H P⁻)
    for i in range(n):
        for j in range(n):
            s = Po[i, j]
            for a in range(ny):
                s -= K[i, a] * Po[idx[a], j]
            T1[i, j] = s
    for i in range(n):
        for j in range(i + 1):
            s = T1[i, j]
            for a in range(ny):
                s -= T1[i, idx[a]] * K[j, a] - K[i, a] * sv2[a] * K[j, a]
            Po[i, j] = s
    for i in range(n):
        for j in range(i + 1, n):
            Po[i, j] = Po[j, i]
    return 0


@njit
def _gain(K, L):
    """K ← K (L Lᵀ)⁻¹ in place, row by row (the Kalman gain from the cross covariance in K and
    the innovation covariance's Cholesky factor L (ny, ny), by the two triangular sweeps)."""
    n, ny = K.shape[0], K.shape[1]
    for i in range(n):
        for a in range(ny):
            s = K[i, a]
            for q in range(a):
                s -= L[a, q] * K[i, q]
            K[i, a] = s / L[a, a]
        for a in range(ny - 1, -1, -1):
            s = K[i, a]
            for q in range(a + 1, ny):
                s -= L[q, a] * K[i, q]
            K[i, a] = s / L[a, a]


@njit
def _tria(A, r, c, M, L):
    """L (r, r) lower triangular with L Lᵀ = A Aᵀ for A's first r rows and c columns, its
    diagonal nonnegative:
    Householder QR of M = Aᵀ (c, r, overwritten), L = Rᵀ with its columns' signs flipped
    where the diagonal is negative (unscented.tria's result, written out)."""
    for i in range(c):
        for j in range(r):
            M[i, j] = A[j, i]
    for j in range(r):
        s = 0.0
        for i in range(j, c):
            s += M[i, j] * M[i, j]
        norm = math.sqrt(s)
        if norm > 0.0:
            alpha = -norm if M[j, j] >= 0.0 else norm
            v0 = M[j, j] - alpha                       # the reflector v = (v0, M[j+1:, j])
            vv = v0 * v0 + (s - M[j, j] * M[j, j])
            M[j, j] = alpha
            for q in range(j + 1, r):                  # H = I − 2 v vᵀ / (vᵀ v) on columns q > j
                d = v0 * M[j, q]
                for i in range(j + 1, c):
                    d += M[i, j] * M[i, q]
                f = 2.0 * d / vv
                M[j, q] -= f * v0
                for i in range(j + 1, c):
                    M[i, q] -= f * M[i, j]
    for i in range(r):
        for j in range(r):
            L[i, j] = M[j, i] if i >= j else 0.0
    for j in range(r):
        if L[j, j] < 0.0:
            for i in range(j, r):
                L[i, j] = -L[i, j]


@njit
def _rk4_sample(x, u, par, Ts, substeps, out, k1, k2, k3, k4, xt):
    """out = the state one sample Ts later from x under u held (RK4, ``substeps`` steps of
    the plant's ``rhs``)."""
    n = x.shape[0]
    h = Ts / substeps
    for i in range(n):
        out[i] = x[i]
    for _ in range(substeps):
        rhs(out, u, k1, par)
        for i in range(n):
            xt[i] = out[i] + h / 2 * k1[i]
        rhs(xt, u, k2, par)
        for i in range(n):
            xt[i] = out[i] + h / 2 * k2[i]
        rhs(xt, u, k3, par)
        for i in range(n):
            xt[i] = out[i] + h * k3[i]
        rhs(xt, u, k4, par)
        for i in range(n):
            out[i] = out[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@njit
def ukf_update(fb, idx, u, y, predict, Ts, npar, substeps):
    """One square-root unscented (cubature) Kalman filter sample, compiled
    (:mod:`idmpc.nmpc.unscented`: its formulas, the same order).

    fb: one float buffer holding, in order, x (n), S (n, n) (P = S Sᵀ, lower), the square
    roots of the process and measurement noise variances sw (n) and sv (ny), par (npar),
    the results xo (n), So (n, n), K (n, ny), and scratch: the points X, Xp (n, 2n), Y
    (ny, 2n), the stacked A (n, 3n) and its Householder copy M (3n, n), Syy (ny, ny), and
    six (n) vectors. From x̂_{k−1|k−1} = x, S and the input u applied since
    (``predict`` = 0 on the first sample: x, S are the prior), the measurement y of the
    states ``idx`` gives x̂_{k|k} in xo, its square root in So and the gain in K. Returns 0;
    1 when y is not finite (nothing written).
    """
    ny = idx.shape[0]
    n = N_STATES
    x, o = take1(fb, 0, n)
    S, o = take2(fb, o, n, n)
    sw, o = take1(fb, o, n)
    sv, o = take1(fb, o, ny)
    par, o = take1(fb, o, npar)
    xo, o = take1(fb, o, n)
    So, o = take2(fb, o, n, n)
    K, o = take2(fb, o, n, ny)
    X, o = take2(fb, o, n, 2 * n)
    Xp, o = take2(fb, o, n, 2 * n)
    Y, o = take2(fb, o, ny, 2 * n)
    A, o = take2(fb, o, n, 3 * n)
    M, o = take2(fb, o, 3 * n, n)
    Syy, o = take2(fb, o, ny, ny)
    k1, o = take1(fb, o, n)
    k2, o = take1(fb, o, n)
    k3, o = take1(fb, o, n)
    k4, o = take1(fb, o, n)
    xt, o = take1(fb, o, n)
    pt, o = take1(fb, o, n)
    for a in range(ny):
        if not math.isfinite(y[a]):
            return 1
    if predict:
        _ukf_predict(x, S, sw, u, par, Ts, substeps, X, Xp, A, M, xo, So, k1, k2, k3, k4, xt, pt)
    else:
        for i in range(n):
            xo[i] = x[i]
            for j in range(n):
                So[i, j] = S[i, j]
    _ukf_correct(idx, y, sv, xo, So, K, X, Y, A, M, Syy, pt)
    return 0


@njit
def _cubature_points(x, S, X):
    """X[:, j] = x + √n S e_j and X[:, n + j] = x − √n S e_j (the 2n cubature points)."""
    n = x.shape[0]
    root_n = math.sqrt(n)
    for jj in range(2 * n):
        col = jj if jj < n else jj - n
        sgn = 1.0 if jj < n else -1.0
        for i in range(n):
            X[i, jj] = x[i] + sgn * root_n * S[i, col]


@njit
def _ukf_predict(x, S, sw, u, par, Ts, substeps, X, Xp, A, M, xo, So, k1, k2, k3, k4, xt, pt):
    """The points x ± √n S e_i through F, their mean xo, and the square root of their spread
    with the process noise: So = tria([(X⁻ − x⁻)/√(2n), √W])."""
    n = x.shape[0]
    n2 = 2 * n
    w = 1.0 / math.sqrt(n2)
    _cubature_points(x, S, X)
    for jj in range(n2):
        for i in range(n):
            pt[i] = X[i, jj]
        _rk4_sample(pt, u, par, Ts, substeps, xt, k1, k2, k3, k4, xo)
        for i in range(n):
            Xp[i, jj] = xt[i]
    for i in range(n):
        s = 0.0
        for jj in range(n2):
            s += Xp[i, jj]
        xo[i] = s / n2
    for i in range(n):
        for jj in range(n2):
            A[i, jj] = (Xp[i, jj] - xo[i]) * w
        for jj in range(n):
            A[i, n2 + jj] = sw[i] if i == jj else 0.0
    _tria(A, n, 3 * n, M, So)


@njit
def _ukf_correct(idx, y, sv, xo, So, K, X, Y, A, M, Syy, pt):
    """The points of the prediction (xo, So), the measured states of them, and
    Syy = tria([Yc, √V]), K = Pxy (Syy Syyᵀ)⁻¹, x̂ = x⁻ + K (y − ŷ) into xo and
    So = tria([Xc − K Yc, K √V])."""
    n, ny = xo.shape[0], idx.shape[0]
    n2 = 2 * n
    w = 1.0 / math.sqrt(n2)
    _cubature_points(xo, So, X)
    for jj in range(n2):
        for a in range(ny):
            Y[a, jj] = X[idx[a], jj]
    for a in range(ny):
        s = 0.0
        for jj in range(n2):
            s += Y[a, jj]
        pt[a] = s / n2                                    # ŷ (pt is scratch here)
    for i in range(n):
        for jj in range(n2):
            X[i, jj] = (X[i, jj] - xo[i]) * w             # Xc
    for a in range(ny):
        for jj in range(n2):
            Y[a, jj] = (Y[a, jj] - pt[a]) * w             # Yc
            A[a, jj] = Y[a, jj]                           # [Yc, √V] into A's first ny rows
        for b in range(ny):
            A[a, n2 + b] = sv[a] if a == b else 0.0
    _tria(A, ny, n2 + ny, M, Syy)                         # (A's first ny rows and n2 + ny columns)
    for i in range(n):                                    # Pxy = Xc Ycᵀ, into K
        for a in range(ny):
            s = 0.0
            for jj in range(n2):
                s += X[i, jj] * Y[a, jj]
            K[i, a] = s
    _gain(K, Syy)                                         # K = ((Syy Syyᵀ)⁻¹ Pxyᵀ)ᵀ
    for i in range(n):
        s = 0.0
        for a in range(ny):
            s += K[i, a] * (y[a] - pt[a])
        xo[i] += s
    for i in range(n):                                    # S = tria([Xc − K Yc, K √V])
        for jj in range(n2):
            s = X[i, jj]
            for a in range(ny):
                s -= K[i, a] * Y[a, jj]
            A[i, jj] = s
        for a in range(ny):
            A[i, n2 + a] = K[i, a] * sv[a]
    _tria(A, n, n2 + ny, M, So)


@njit
def lti_deviation(x0, up, xp, Ts, par, scale, X, U, A, B, c):
    """max over stages and states of |xp − rollout| / scale: the plan xp (T+1, n) against
    the inputs up (T, m) rolled through the plant's RK4 map from x0 (:mod:`idmpc.nmpc.lti`).
    X (1, n), U (1, m), A (1, n, n), B (1, n, m), c (1, n): the map's scratch."""
    n, m, T = x0.shape[0], up.shape[1], up.shape[0]
    for i in range(n):
        X[0, i] = x0[i]
    worst = 0.0
    for k in range(T):
        for a in range(m):
            U[0, a] = up[k, a]
        lin(X, U, 0, Ts, A, B, c, par)      # f(x, u) = A x + B u + c at the point itself
        for i in range(n):
            s = c[0, i]
            for j in range(n):
                s += A[0, i, j] * X[0, j]
            for a in range(m):
                s += B[0, i, a] * U[0, a]
            c[0, i] = s                     # (scratch: the next state)
        for i in range(n):
            X[0, i] = c[0, i]
            d = abs(X[0, i] - xp[k + 1, i]) / scale[i]
            if not d <= worst:              # (NaN counts as the worst)
                worst = d if d == d else math.inf
    return worst


# What the generated module takes from this file, in order (idmpc.nmpc.render); the
# stand-ins above are the plant's own (idmpc.nmpc.codegen) and the sizes the renderer's.
KERNEL = ("STEP_NOT_FINITE", "STEP_BAD_STATE", "STEP_PLAN_DIVERGED", "plan_ok", "_wrap_angle",
          "take1", "take2", "take3", "stage_weights", "ekf_update", "_gain", "_tria", "_rk4_sample",
          "ukf_update", "_cubature_points", "_ukf_predict", "_ukf_correct", "lti_deviation")
