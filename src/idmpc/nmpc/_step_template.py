"""The helpers of the compiled engine's fused MPC step, written once for every plant.

This file is not imported for use: :mod:`idmpc.nmpc.render` copies everything below
the marker into the generated module of a plant, beside that plant's ``lin`` and
``out`` (:mod:`idmpc.nmpc.codegen`) and the step itself (rendered from
``templates/mpc_step.py.tmpl``), and numba compiles the whole. The stand-ins above the
marker only make the file importable and lintable on its own.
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
from idmpc.qp.riccati import LQ_FAILED, LQ_INFEASIBLE, LQ_SOLVED, _dims  # noqa: E402, I001, F401  (replaced)
from idmpc.qp.riccati import solve_lq_penalized  # noqa: E402, F401  (replaced)
from idmpc.qp.ipm import solve_lq_ipm  # noqa: E402, F401  (replaced)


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
def stage_weights(Q, M, R, Qx, Ru, wd2, Sx, PT, n):
    """The constant quadratic weights (the problem's Q, R, cross weight S, rate weight on
    the augmented state, and P); the linear terms are zero here (mpc_step writes them each
    sample)."""
    T, nx, m = _dims(M)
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
