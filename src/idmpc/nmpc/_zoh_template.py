"""The exact ZOH linearization of the compiled engine: a matrix exponential for numba.

Taken into the generated module of a plant (what ``KERNEL`` names; like
``_step_template``, not imported for use). scipy's ``expm`` cannot be called from compiled code, so the same
method is written here: scaling and squaring with the [13/13] Padé approximant (Higham
2005, "The scaling and squaring method for the matrix exponential revisited"), the
linear system solved by LAPACK (``np.linalg.solve``). Tested against scipy.linalg.expm.
"""

import math

import numpy as np

from idmpc._jit import njit


def linc(X, U, k, F, Jx, Ju, P):  # stand-in: the plant's f and continuous Jacobians at stage k
    raise NotImplementedError


N_STATES = NU = 1   # stand-ins: the plant's sizes, constants in the module


_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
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
def expm_pade13(Z, E, W):
    """E = exp(Z) (N × N) by scaling and squaring with the [13/13] Padé approximant.

    W : (6, N, N) scratch. Z is left unchanged.
    """
    N = Z.shape[0]
    b = _PADE13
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
            P[i, j] = b[13] * Z6[i, j] + b[11] * Z4[i, j] + b[9] * Z2[i, j]
            Q[i, j] = b[12] * Z6[i, j] + b[10] * Z4[i, j] + b[8] * Z2[i, j]
    _mm(Z6, P, E)                 # E: scratch for Z6 · (…)
    for i in range(N):
        for j in range(N):
            d = b[1] if i == j else 0.0
            P[i, j] = E[i, j] + b[7] * Z6[i, j] + b[5] * Z4[i, j] + b[3] * Z2[i, j] + d
    _mm(Z6, Q, E)
    for i in range(N):
        for j in range(N):
            d = b[0] if i == j else 0.0
            Q[i, j] = E[i, j] + b[6] * Z6[i, j] + b[4] * Z4[i, j] + b[2] * Z2[i, j] + d
    _mm(Zs, P, Z2)                # Z2 ← U (Z2 no longer needed)
    for i in range(N):
        for j in range(N):
            u, v = Z2[i, j], Q[i, j]
            Z4[i, j] = v - u          # (V − U) E = V + U
            Z6[i, j] = v + u
    X = np.linalg.solve(Z4, Z6)
    for i in range(N):
        for j in range(N):
            E[i, j] = X[i, j]
    for _ in range(sq):
        _mm(E, E, Z2)
        for i in range(N):
            for j in range(N):
                E[i, j] = Z2[i, j]


@njit
def zoh_work():
    """Scratch of :func:`lin_zoh` (allocated once per step): f, ∂f/∂x, ∂f/∂u, Z, E, W."""
    n, m = N_STATES, NU
    N = n + m + 1
    return (np.zeros(n), np.zeros((n, n)), np.zeros((n, m)), np.zeros((N, N)), np.zeros((N, N)),
            np.zeros((6, N, N)))


@njit
def lin_zoh(X, U, k, Ts, A, B, c, zw, P):
    """The exact ZOH of the affine linearization at (X[k], U[k]) into A[k], B[k], c[k]:
    exp([[∂f/∂x, ∂f/∂u, f − ∂f/∂x x̄ − ∂f/∂u ū], [0, 0, 0]] Ts) (as the OSQP engine's)."""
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


# What the generated module takes from this file, in order (idmpc.nmpc.render).
KERNEL = ("_PADE13", "_THETA13", "_mm", "expm_pade13", "zoh_work", "lin_zoh")
