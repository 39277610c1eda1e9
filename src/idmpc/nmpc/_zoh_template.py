"""The exact ZOH linearization of the compiled engine: a matrix exponential for numba.

Taken into the generated module of a plant (what ``KERNEL`` names; like
``_step_template``, not imported for use). scipy's ``expm`` cannot be called from compiled code, so the same
method is written here: scaling and squaring with the [13/13] Padé approximant (Higham
2005, "The scaling and squaring method for the matrix exponential revisited"), the
linear system solved by Gaussian elimination with partial pivoting, written here too so that
the C target translates the same code (no LAPACK there). Tested against scipy.linalg.expm.
The scratch comes from the step's buffers (``zw``: kernel_cache.ZOH_LAYOUT).
"""

import math

from idmpc._jit import njit


def linc(X, U, k, F, Jx, Ju, P):  # stand-in: the plant's f and continuous Jacobians at stage k
    raise NotImplementedError


N_STATES = NU = 1   # stand-ins: the plant's sizes, constants in the module


# the [13/13] Padé coefficients b_0 … b_13 (Higham 2005, table 10.4)
B0, B1, B2, B3 = 64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0
B4, B5, B6, B7 = 129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0
B8, B9, B10, B11, B12, B13 = 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0
_THETA13 = 5.371920351148152   # ‖Z‖₁ up to which [13/13] Padé is accurate to unit roundoff


@njit
def _mm(A, B, C):
    """C = A @ B for small square matrices (no BLAS call overhead)."""
    N = A.shape[0]
    for i in range(N):
        for j in range(N):
            s = 0.0
            for l in range(N):
                s += A[i, l] * B[l, j]
            C[i, j] = s


@njit
def solve_in_place(A, B):
    """B ← A⁻¹ B (A: N × N, B: N × any) by Gaussian elimination with partial pivoting; A
    is overwritten."""
    N, K = A.shape[0], B.shape[1]
    for p in range(N):
        piv = p
        big = abs(A[p, p])
        for i in range(p + 1, N):
            if abs(A[i, p]) > big:
                big = abs(A[i, p])
                piv = i
        if piv != p:
            for j in range(N):
                t = A[p, j]
                A[p, j] = A[piv, j]
                A[piv, j] = t
            for j in range(K):
                t = B[p, j]
                B[p, j] = B[piv, j]
                B[piv, j] = t
        d = A[p, p]
        for i in range(p + 1, N):
            f = A[i, p] / d
            for j in range(p, N):
                A[i, j] -= f * A[p, j]
            for j in range(K):
                B[i, j] -= f * B[p, j]
    for p in range(N - 1, -1, -1):
        for j in range(K):
            s = B[p, j]
            for k in range(p + 1, N):
                s -= A[p, k] * B[k, j]
            B[p, j] = s / A[p, p]


@njit
def expm_pade13(Z, E, W):
    """E = exp(Z) (N × N) by scaling and squaring with the [13/13] Padé approximant.

    W : (6, N, N) scratch. Z is left unchanged.
    """
    N = Z.shape[0]
    nrm = 0.0
    for j in range(N):
        s = 0.0
        for i in range(N):
            s += abs(Z[i, j])
        nrm = max(nrm, s)
    sq = 0
    if nrm > _THETA13:
        sq = math.ceil(math.log2(nrm / _THETA13))
    f = 0.5**sq
    Zs, Z2, Z4, Z6, P, Q = W[0], W[1], W[2], W[3], W[4], W[5]
    for i in range(N):
        for j in range(N):
            Zs[i, j] = Z[i, j] * f
    _mm(Zs, Zs, Z2)
    _mm(Z2, Z2, Z4)
    _mm(Z4, Z2, Z6)
    # U = Zs (Z6 (b13 Z6 + b11 Z4 + b9 Z2) + b7 Z6 + b5 Z4 + b3 Z2 + b1 I)
    # V = Z6 (b12 Z6 + b10 Z4 + b8 Z2) + b6 Z6 + b4 Z4 + b2 Z2 + b0 I
    for i in range(N):
        for j in range(N):
            P[i, j] = B13 * Z6[i, j] + B11 * Z4[i, j] + B9 * Z2[i, j]
            Q[i, j] = B12 * Z6[i, j] + B10 * Z4[i, j] + B8 * Z2[i, j]
    _mm(Z6, P, E)                 # E: scratch for Z6 · (…)
    for i in range(N):
        for j in range(N):
            d = B1 if i == j else 0.0
            P[i, j] = E[i, j] + B7 * Z6[i, j] + B5 * Z4[i, j] + B3 * Z2[i, j] + d
    _mm(Z6, Q, E)
    for i in range(N):
        for j in range(N):
            d = B0 if i == j else 0.0
            Q[i, j] = E[i, j] + B6 * Z6[i, j] + B4 * Z4[i, j] + B2 * Z2[i, j] + d
    _mm(Zs, P, Z2)                # Z2 ← U (Z2 no longer needed)
    for i in range(N):
        for j in range(N):
            u, v = Z2[i, j], Q[i, j]
            Z4[i, j] = v - u          # (V − U) E = V + U
            Z6[i, j] = v + u
    solve_in_place(Z4, Z6)
    for i in range(N):
        for j in range(N):
            E[i, j] = Z6[i, j]
    for _ in range(sq):
        _mm(E, E, Z2)
        for i in range(N):
            for j in range(N):
                E[i, j] = Z2[i, j]


@njit
def lin_zoh(X, U, k, Ts, A, B, c, zw, P):
    """The exact ZOH of the affine linearization at (X[k], U[k]) into A[k], B[k], c[k]:
    exp([[∂f/∂x, ∂f/∂u, f − ∂f/∂x x̄ − ∂f/∂u ū], [0, 0, 0]] Ts) (as the OSQP engine's).
    zw: (f, ∂f/∂x, ∂f/∂u, Z, E, W) scratch of shapes (n,), (n, n), (n, m), (N, N), (N, N),
    (6, N, N), N = n + m + 1."""
    n, m = N_STATES, NU
    F, Jx, Ju, Z, E, W = zw
    linc(X, U, k, F, Jx, Ju, P)
    N = n + m + 1
    for i in range(N):
        for j in range(N):
            Z[i, j] = 0.0
    for i in range(n):
        w = F[i]
        for j in range(n):
            Z[i, j] = Jx[i, j] * Ts
            w -= Jx[i, j] * X[k, j]
        for j in range(m):
            Z[i, n + j] = Ju[i, j] * Ts
            w -= Ju[i, j] * U[k, j]
        Z[i, N - 1] = w * Ts
    expm_pade13(Z, E, W)
    for i in range(n):
        for j in range(n):
            A[k, i, j] = E[i, j]
        for j in range(m):
            B[k, i, j] = E[i, n + j]
        c[k, i] = E[i, N - 1]


@njit
def lin_zoh_stages(X, U, T, Ts, A, B, c, zw, P):
    """:func:`lin_zoh` at stages 0 … T−1 (the step's linearization along its plan)."""
    for k in range(T):
        lin_zoh(X, U, k, Ts, A, B, c, zw, P)
    return 0


# What the generated module takes from this file, in order (idmpc.nmpc.render).
KERNEL = ("B0", "B1", "B2", "B3", "B4", "B5", "B6", "B7", "B8", "B9", "B10", "B11", "B12", "B13", "_THETA13",
          "_mm", "solve_in_place", "expm_pade13", "lin_zoh", "lin_zoh_stages")
