"""Riccati recursions of LTV LQ problems: the sweep, the forward pass, the cost.

The problem (stage-wise, the sparse (x, u) form of an MPC QP after linearization):

    min  Σ_{k<T} ½ x_kᵀ Q_k x_k + x_kᵀ M_k u_k + ½ u_kᵀ R_k u_k + q_kᵀ x_k + r_kᵀ u_k
         + ½ x_Tᵀ Q_T x_T + q_Tᵀ x_T
    s.t. x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 given,

with some input components fixed by a working set: Wb[k, j] = ∓1 (u_kj at its lower/upper
bound) and Wr[k, j] = ∓1 (u_kj − u_{k−1,j} at its lower/upper rate bound; u_{k−1} is
x_k[iu : iu+m] of a state augmented with the previous input). Each fixes u_kj to a
constant (its bound, or, along a ramp of active rate bounds that ends on a bound, that
bound minus the ramp) or affinely in the state (u_kj = u_{k−1,j} + rate bound), and the
backward sweep eliminates it exactly (:func:`lq_fixings`, :func:`lq_backward`). For a
fixed working set the problem is one backward sweep and one forward simulation,
O(T (n + m)³); after a change at stages ≤ k only the sweep from k down is redone.

The methods built on these recursions: the active set for input boxes and rates
(:mod:`idmpc.qp.active_set`), its soft state bounds (:mod:`idmpc.qp.penalized`) and the
interior point for general rows (:mod:`idmpc.qp.ipm`).

Everything here is compiled by numba (``cache=True``) when numba is available; the same
code runs as plain Python otherwise. ``KERNEL`` names what the compiled MPC engine's
generated module takes from this module (:mod:`idmpc.nmpc.render`).
"""

from __future__ import annotations

import functools

import numpy as np

from idmpc._jit import njit

__all__ = [
    "KERNEL",
    "LQ_CAPPED",
    "LQ_FAILED",
    "LQ_INFEASIBLE",
    "LQ_SOLVED",
    "WORKSPACE",
    "copy_into",
    "lq_backward",
    "lq_cost",
    "lq_dims",
    "lq_fixings",
    "lq_forward",
    "lq_simulate",
    "lq_workspace",
    "shape_of",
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

    Not in ``KERNEL``: the compiled MPC engine's module defines its own ``lq_dims``
    returning the plant's nx and m as constants, so that the small loops are unrolled.
    """
    return B.shape[0], B.shape[1], B.shape[2]


@njit
def lq_fixings(Wb, Wr, lo, hi, dlo, dhi, mode, val):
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


@njit(inline="always")
def _row_times(P, kp, i, M, k, out, nx, n):
    """Row i of P[kp] · M[k] into out[i, :n]: out[i, j] = Σ_l P[kp, i, l] M[k, l, j].

    Four columns at a time, then two, then one, each its own sum in the order of l (the
    same bits as one column at a time): with no store between their loads, the group is one
    vector operation to a compiler (AVX: four, SSE2 and NEON: two and two). Inlined
    (numba's ``inline="always"``, the C target's ``static inline``): no call in the
    sweep's loop.
    """
    jj = 0
    while jj + 3 < n:
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for l in range(nx):
            pil = P[kp, i, l]
            s0 += pil * M[k, l, jj]
            s1 += pil * M[k, l, jj + 1]
            s2 += pil * M[k, l, jj + 2]
            s3 += pil * M[k, l, jj + 3]
        out[i, jj] = s0
        out[i, jj + 1] = s1
        out[i, jj + 2] = s2
        out[i, jj + 3] = s3
        jj += 4
    if jj + 1 < n:
        s0 = 0.0
        s1 = 0.0
        for l in range(nx):
            pil = P[kp, i, l]
            s0 += pil * M[k, l, jj]
            s1 += pil * M[k, l, jj + 1]
        out[i, jj] = s0
        out[i, jj + 1] = s1
        jj += 2
    if jj < n:
        s = 0.0
        for l in range(nx):
            s += P[kp, i, l] * M[k, l, jj]
        out[i, jj] = s


@njit
def lq_backward(k_from, A, B, c, Q, M, R, q, r, mode, val, iu, ws):
    """Riccati sweep for the fixings (mode, val) from stage k_from down to 0; False on failure.

    One straight-line compiled algorithm, kept whole: numba inlines no call in its loops
    but those marked ``inline="always"`` (:func:`_row_times`), and its stages read in the
    order of the mathematics.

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
            _row_times(P, k + 1, i, A, k, PA, nx, nx)
            _row_times(P, k + 1, i, B, k, PB, nx, m)
        for i in range(nx):                       # H_xx (into P_k) and h_x (into p_k)
            for jj in range(i, nx - 1, 2):        # (pairs, as above)
                s0 = Q[k, i, jj]
                s1 = Q[k, i, jj + 1]
                for l in range(nx):
                    ali = A[k, l, i]
                    s0 += ali * PA[l, jj]
                    s1 += ali * PA[l, jj + 1]
                P[k, i, jj] = s0
                P[k, i, jj + 1] = s1
            if (nx - i) % 2:
                s = Q[k, i, nx - 1]
                for l in range(nx):
                    s += A[k, l, i] * PA[l, nx - 1]
                P[k, i, nx - 1] = s
            s = q[k, i]
            for l in range(nx):
                s += A[k, l, i] * w[l]
            p[k, i] = s
        for a in range(m):                        # H_ux, H_uu, h_u
            for jj in range(0, nx - 1, 2):        # (pairs, as above)
                s0 = M[k, jj, a]
                s1 = M[k, jj + 1, a]
                for l in range(nx):
                    bla = B[k, l, a]
                    s0 += bla * PA[l, jj]
                    s1 += bla * PA[l, jj + 1]
                Hux[k, a, jj] = s0
                Hux[k, a, jj + 1] = s1
            if nx % 2:
                s = M[k, nx - 1, a]
                for l in range(nx):
                    s += B[k, l, a] * PA[l, nx - 1]
                Hux[k, a, nx - 1] = s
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
def copy_into(dst, src):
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


# What the compiled MPC engine's generated module takes from this module, in order
# (idmpc.nmpc.render): constants by value, functions by their source.
KERNEL = ("LQ_SOLVED", "LQ_CAPPED", "LQ_INFEASIBLE", "LQ_FAILED", "FREE", "CONST", "AFFINE",
          "lq_fixings", "_row_times", "lq_backward", "copy_into", "lq_forward", "_dyn", "lq_simulate",
          "lq_cost")
