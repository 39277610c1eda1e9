"""Box- and rate-constrained LTV LQ problems by Riccati recursions in an active-set method.

The problem (stage-wise, the sparse (x, u) form of an MPC QP after linearization):

    min  Σ_{k<T} ½ x_kᵀ Q_k x_k + x_kᵀ M_k u_k + ½ u_kᵀ R_k u_k + q_kᵀ x_k + r_kᵀ u_k
         + ½ x_Tᵀ Q_T x_T + q_Tᵀ x_T
    s.t. x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 given,
         lo_k ≤ u_k ≤ hi_k                    (input bounds)
         dlo ≤ u_k − u_{k−1} ≤ dhi            (rate bounds; u_{k−1} is x_k[iu : iu+m])

x may be an augmented state that carries the previous input (iu ≥ 0). The working set
holds two flags per input component: Wb[k, j] = ∓1 (lower/upper input bound active) and
Wr[k, j] = ∓1 (lower/upper rate bound active). Each fixes u_kj — to a constant (its bound,
or, along a ramp of active rate bounds that ends on a bound, that bound minus the ramp),
or affinely in the state (u_kj = u_{k−1,j} + rate bound) — and the Riccati recursion
eliminates it exactly (:func:`_fixings`). For a fixed working set the problem is one
backward Riccati sweep and one forward simulation, O(T (n + m)³); after a change at
stages ≤ k only the sweep from k down is redone (the cost-to-go beyond k is unchanged).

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

Everything here is compiled by numba (``cache=True``) when numba is available; the same
code runs as plain Python otherwise.
"""

from __future__ import annotations

import functools

import numpy as np

from idmpc._jit import njit

__all__ = [
    "LQ_CAPPED",
    "LQ_FAILED",
    "LQ_INFEASIBLE",
    "LQ_SOLVED",
    "WORKSPACE",
    "lq_cost",
    "lq_workspace",
    "solve_lq",
    "solve_lq_penalized",
]

LQ_SOLVED = 0
LQ_CAPPED = 1          # iteration cap: the best feasible point found is returned
LQ_INFEASIBLE = 2      # the bounds admit no input (rate bound from u_prev outside the box)
LQ_FAILED = 3          # a reduced Hessian is not positive definite / non-finite data


# The workspace of solve_lq: (name, dtype, shape in T, nx, m), in the order of the tuple.
# One definition for lq_workspace and for the compiled MPC engine, which generates its
# unpacking from views of two flat buffers (idmpc.nmpc.kernel).
WORKSPACE = (
    ("P", "f", ("T + 1", "nx", "nx")), ("p", "f", ("T + 1", "nx")),        # cost-to-go
    ("K", "f", ("T", "m", "nx")), ("kv", "f", ("T", "m")),                # policy u = K x + kv
    ("Huu", "f", ("T", "m", "m")), ("Hux", "f", ("T", "m", "nx")), ("hu", "f", ("T", "m")),
    ("g", "f", ("T", "m")),                                               # reduced gradient
    ("ubest", "f", ("T", "m")), ("ustar", "f", ("T", "m")), ("xs", "f", ("T + 1", "nx")),
    ("PA", "f", ("nx", "nx")), ("PB", "f", ("nx", "m")), ("w", "f", ("nx",)),
    ("L", "f", ("m", "m")), ("rx", "f", ("m", "nx")), ("rk", "f", ("m",)),
    ("free", "i", ("m",)), ("mode", "i", ("T", "m")), ("val", "f", ("T", "m")),
    ("mub", "f", ("T", "m")), ("mur", "f", ("T", "m")),                   # multipliers
)


@functools.cache
def _size_expression(e: str):
    return compile(e, "<layout>", "eval")


def shape_of(spec, **sizes) -> tuple:
    """The shape of a layout entry's size expressions ("T + 1", "nx", …) at ``sizes``."""
    return tuple(int(eval(_size_expression(e), {"__builtins__": {}}, sizes)) for e in spec)


@functools.lru_cache(maxsize=64)
def _workspace_shapes(T: int, nx: int, m: int) -> tuple:
    # (a linear MPC is built per θ in Hessian estimation and validation: thousands of times)
    return tuple((shape_of(shape, T=T, nx=nx, m=m), np.int64 if kind == "i" else float)
                 for _, kind, shape in WORKSPACE)


def lq_workspace(T: int, nx: int, m: int):
    """Preallocated arrays of :func:`solve_lq` for horizon T, state nx, input m."""
    return tuple(np.zeros(shape, dtype) for shape, dtype in _workspace_shapes(int(T), int(nx), int(m)))


FREE, CONST, AFFINE = 0, 1, 2


@njit
def lq_dims(B):
    """(T, nx, m) of the problem from B (T, nx, m).

    The compiled MPC engine compiles a copy of this module with ``lq_dims`` returning
    the plant's nx and m as constants, so that the small loops are unrolled.
    """
    return B.shape[0], B.shape[1], B.shape[2]


@njit
def _fixings(Wb, Wr, lo, hi, dlo, dhi, mode, val):
    """How the working set fixes each input component; False if it over-determines one.

    Wb[k, j] = ∓1: u_kj at its lower/upper bound; Wr[k, j] = ∓1: u_kj − u_{k−1,j} at its
    lower/upper rate bound. A component is CONST (value val) when its bound is active, or
    when an active rate bound ties it to a CONST successor (a ramp that ends on a bound is
    fixed backwards from that bound); AFFINE (u_kj = u_{k−1,j} + val) when only its own
    rate bound is active; FREE otherwise.
    """
    T, m = Wb.shape
    for j in range(m):
        for k in range(T - 1, -1, -1):
            chained = k + 1 < T and Wr[k + 1, j] != 0 and mode[k + 1, j] == CONST
            if Wb[k, j] != 0:
                if chained:
                    return False
                mode[k, j] = CONST
                val[k, j] = lo[k, j] if Wb[k, j] < 0 else hi[k, j]
            elif chained:
                mode[k, j] = CONST
                val[k, j] = val[k + 1, j] - (dlo[j] if Wr[k + 1, j] < 0 else dhi[j])
            elif Wr[k, j] != 0:
                mode[k, j] = AFFINE
                val[k, j] = dlo[j] if Wr[k, j] < 0 else dhi[j]
            else:
                mode[k, j] = FREE
            if mode[k, j] == CONST and Wr[k, j] != 0 and k == 0:
                return False          # u_0 tied both to u_{−1} (data) and to a bound
    return True


@njit
def lq_backward(k_from, A, B, c, Q, M, R, q, r, mode, val, iu, ws):
    """Riccati sweep for the fixings (mode, val) from stage k_from down to 0; False on failure.

    One straight-line compiled algorithm, kept whole: numba inlines nothing across calls
    in its loops, and its stages read in the order of the mathematics.

    Per stage, with H the stage-plus-cost-to-go Hessian in (x, u): the fixed inputs
    u_F = K_F x + k_F are substituted (K_F is zero but for AFFINE rows, e_{iu+a}), then the
    free ones minimized by the Cholesky factor L of H_ff: with Z = L⁻¹ r_x and z = L⁻¹ r_k,
    K_f = −L⁻ᵀZ, k_f = −L⁻ᵀz and P = H'_xx − ZᵀZ, p = h'_x − Zᵀz — symmetric by
    construction and one triangular solve fewer than through K.
    """
    P, p, K, kv, Huu, Hux, hu = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6]
    PA, PB, w, L, rx, rk, free = ws[11], ws[12], ws[13], ws[14], ws[15], ws[16], ws[17]
    T, nx, m = lq_dims(B)
    if k_from >= T - 1:
        k_from = T - 1
        for i in range(nx):
            p[T, i] = q[T, i]
            for jj in range(nx):
                P[T, i, jj] = Q[T, i, jj]
    for k in range(k_from, -1, -1):
        for i in range(nx):
            s = p[k + 1, i]
            for l in range(nx):
                s += P[k + 1, i, l] * c[k, l]
            w[i] = s
            for jj in range(nx):
                s = 0.0
                for l in range(nx):
                    s += P[k + 1, i, l] * A[k, l, jj]
                PA[i, jj] = s
            for jj in range(m):
                s = 0.0
                for l in range(nx):
                    s += P[k + 1, i, l] * B[k, l, jj]
                PB[i, jj] = s
        for i in range(nx):                       # H_xx (into P_k) and h_x (into p_k)
            for jj in range(i, nx):
                s = Q[k, i, jj]
                for l in range(nx):
                    s += A[k, l, i] * PA[l, jj]
                P[k, i, jj] = s
            s = q[k, i]
            for l in range(nx):
                s += A[k, l, i] * w[l]
            p[k, i] = s
        for a in range(m):                        # H_ux, H_uu, h_u
            for jj in range(nx):
                s = M[k, jj, a]
                for l in range(nx):
                    s += B[k, l, a] * PA[l, jj]
                Hux[k, a, jj] = s
            for b in range(m):
                s = R[k, a, b]
                for l in range(nx):
                    s += B[k, l, a] * PB[l, b]
                Huu[k, a, b] = s
            s = r[k, a]
            for l in range(nx):
                s += B[k, l, a] * w[l]
            hu[k, a] = s
        # the fixed rows of the policy u = K x + kv, and their substitution into H'_xx, h'_x
        nf = 0
        for a in range(m):
            if mode[k, a] == FREE:
                free[nf] = a
                nf += 1
                continue
            for jj in range(nx):
                K[k, a, jj] = 0.0
            kv[k, a] = val[k, a]
            for i in range(nx):                   # h'_x += H_xa k_a
                p[k, i] += Hux[k, a, i] * val[k, a]
            if mode[k, a] == AFFINE:
                ja = iu + a
                K[k, a, ja] = 1.0
                s = hu[k, a]
                for b in range(m):
                    if mode[k, b] != FREE:
                        s += Huu[k, a, b] * val[k, b]
                p[k, ja] += s                     # h'_x += e_ja (h_a + H_aF k_F)
                for i in range(nx):               # H'_xx += H_xa e_jaᵀ + e_ja H_ax (upper part)
                    if i <= ja:
                        P[k, i, ja] += Hux[k, a, i]
                    if i >= ja:
                        P[k, ja, i] += Hux[k, a, i]
                for b in range(m):                # H'_xx += e_ja H_ab e_jbᵀ
                    if mode[k, b] == AFFINE and iu + b >= ja:
                        P[k, ja, iu + b] += Huu[k, a, b]
        if nf > 0:
            for ia in range(nf):                  # r = H_fx + H_fF K_F,  r_k = h_f + H_fF k_F
                a = free[ia]
                for jj in range(nx):
                    rx[ia, jj] = Hux[k, a, jj]
                s = hu[k, a]
                for b in range(m):
                    if mode[k, b] != FREE:
                        s += Huu[k, a, b] * val[k, b]
                        if mode[k, b] == AFFINE:
                            rx[ia, iu + b] += Huu[k, a, b]
                rk[ia] = s
            dmax = 0.0
            for ia in range(nf):
                dmax = max(dmax, abs(Huu[k, free[ia], free[ia]]))
            for ia in range(nf):                  # Cholesky of H_ff (lower, in L)
                for ib in range(ia + 1):
                    s = Huu[k, free[ia], free[ib]]
                    for l in range(ib):
                        s -= L[ia, l] * L[ib, l]
                    if ia == ib:
                        if not s > 1e-13 * (1.0 + dmax):
                            return False
                        L[ia, ia] = 1.0 / np.sqrt(s)   # the diagonal is kept inverted:
                        #                                only its reciprocals are used
                    else:
                        L[ia, ib] = s * L[ib, ib]
            for ia in range(nf):                  # Z = L⁻¹ r, z = L⁻¹ r_k (in place)
                for jj in range(nx):
                    s = rx[ia, jj]
                    for l in range(ia):
                        s -= L[ia, l] * rx[l, jj]
                    rx[ia, jj] = s * L[ia, ia]
                s = rk[ia]
                for l in range(ia):
                    s -= L[ia, l] * rk[l]
                rk[ia] = s * L[ia, ia]
            for i in range(nx):                   # P = H'_xx − ZᵀZ, p = h'_x − Zᵀz
                for jj in range(i, nx):
                    s = P[k, i, jj]
                    for ia in range(nf):
                        s -= rx[ia, i] * rx[ia, jj]
                    P[k, i, jj] = s
                s = p[k, i]
                for ia in range(nf):
                    s -= rx[ia, i] * rk[ia]
                p[k, i] = s
            for ia in range(nf - 1, -1, -1):      # [K_f k_f] = −L⁻ᵀ [Z z]
                a = free[ia]
                for jj in range(nx):
                    s = rx[ia, jj]
                    for l in range(ia + 1, nf):
                        s -= L[l, ia] * rx[l, jj]
                    rx[ia, jj] = s * L[ia, ia]
                    K[k, a, jj] = -rx[ia, jj]
                s = rk[ia]
                for l in range(ia + 1, nf):
                    s -= L[l, ia] * rk[l]
                rk[ia] = s * L[ia, ia]
                kv[k, a] = -rk[ia]
        for i in range(nx):                       # the lower triangle
            for jj in range(i + 1, nx):
                P[k, jj, i] = P[k, i, jj]
    return True


@njit
def _copy(dst, src):
    """dst[:, :] = src without the temporary numba makes for possibly overlapping slices."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit
def lq_forward(x0, A, B, c, K, kv, x, u):
    """x, u of the policy u_k = K_k x_k + kv_k from x_0."""
    T, nx, m = lq_dims(B)
    for i in range(nx):
        x[0, i] = x0[i]
    for k in range(T):
        for a in range(m):
            s = kv[k, a]
            for jj in range(nx):
                s += K[k, a, jj] * x[k, jj]
            u[k, a] = s
        _dyn(A, B, c, k, x, u)


@njit
def _dyn(A, B, c, k, x, u):
    """x_{k+1} = A_k x_k + B_k u_k + c_k."""
    _, nx, m = lq_dims(B)
    for i in range(nx):
        s = c[k, i]
        for jj in range(nx):
            s += A[k, i, jj] * x[k, jj]
        for a in range(m):
            s += B[k, i, a] * u[k, a]
        x[k + 1, i] = s


@njit
def lq_simulate(x0, A, B, c, u, x):
    T, nx, _ = lq_dims(B)
    for i in range(nx):
        x[0, i] = x0[i]
    for k in range(T):
        _dyn(A, B, c, k, x, u)


@njit
def lq_cost(x, u, Q, M, R, q, r):
    """The objective at a trajectory (x, u) (without a constant)."""
    T, nx, m = lq_dims(M)
    J = 0.0
    for k in range(T + 1):
        for i in range(nx):
            s = 0.5 * Q[k, i, i] * x[k, i] + q[k, i]
            for jj in range(i + 1, nx):
                s += Q[k, i, jj] * x[k, jj]
            J += s * x[k, i]
        if k == T:
            break
        for a in range(m):
            s = 0.5 * R[k, a, a] * u[k, a] + r[k, a]
            for b in range(a + 1, m):
                s += R[k, a, b] * u[k, b]
            for i in range(nx):
                s += M[k, i, a] * x[k, i]
            J += s * u[k, a]
    return J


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
        if not _fixings(Wb, Wr, lo, hi, dlo, dhi, mode, val):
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
    if not _fixings(Wb, Wr, lo, hi, dlo, dhi, ws[18], ws[19]):
        # a shifted working set can tie one input twice (a bound and a ramp ending on it):
        # keep the bounds, drop their rate bounds
        for k in range(T):
            for j in range(m):
                if Wb[k, j] != 0:
                    Wr[k, j] = 0
    # the start, projected onto the bounds, is the first candidate for the primal phase;
    # it is evaluated only if PDAS does not converge soon (most warm-started steps do)
    _copy(ubest, u)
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
        _copy(ustar, u)
        if _project(ustar, x0, lo, hi, dlo, dhi, iu, has_rate):
            lq_simulate(x0, A, B, c, ustar, xs)
            J = lq_cost(xs, ustar, Q, M, R, q, r)
            if J < Jbest:
                Jbest = J
                _copy(ubest, ustar)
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
        _copy(ubest, ustar)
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
            _copy(u, ubest)
            _copy(x, xs)
            return LQ_SOLVED, it
        if wkind == 0:
            Wb[wk, wj] = 0
        else:
            Wr[wk, wj] = 0
        kmax = wk
    _copy(u, ubest)
    lq_simulate(x0, A, B, c, u, x)
    if it >= max_iter:
        return LQ_CAPPED, it
    return LQ_FAILED, it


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
                _copy(u, ut)
                _copy(x, xt)
                break
            if t < 1.0 - 1e-9:    # (a full step up to the bisection's rounding)
                full = False
                for k in range(T1):
                    for i in range(x.shape[1]):
                        x[k, i] = xt[k, i] + t * (x[k, i] - xt[k, i])
                for k in range(T):
                    for j in range(m):
                        u[k, j] = ut[k, j] + t * (u[k, j] - ut[k, j])
        _copy(ut, u)
        _copy(xt, x)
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
