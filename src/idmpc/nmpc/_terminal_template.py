"""The terminal weight of a changed model, in the compiled kernel: the DARE at the target.

A "dare" terminal cost is the stabilizing solution P of the discrete algebraic Riccati
equation of the model linearized at the target with its equilibrium input
(:func:`idmpc.nmpc.settings.terminal_weight`). In Python a changed model is a new
controller and scipy solves the equation; on a target the exported step changes its
model in place (``NAME_set_parameters``, ``NAME_set_target``) and has no LAPACK, so the
same weight is computed here, in the kernel's subset, which the C target translates:

1. the equilibrium input u* at the target x*: Gauss–Newton on f(x*, u) = 0 in the
   least-squares sense from u = 0, as :meth:`idmpc.plants.Plant.equilibrium_input`; each
   step from the normal equations with a ridge of 1e-14 × their trace (the least-squares
   step where ∂f/∂u has full column rank, its minimum-norm limit where it has not);
2. the model's discretization A, B at (x*, u*): the step's own (RK4 or the exact ZOH);
3. P by the structured doubling algorithm (Chu, Fan and Lin 2005), with the ridges of
   ``terminal_weight`` (Q + 1e-9 I, R + 1e-9 I) and the cross weight S eliminated first:
   Ā = A − B R⁻¹Sᵀ, G = B R⁻¹Bᵀ, H = Q − S R⁻¹Sᵀ, then

       W = I + G H,  A ← A W⁻¹A,  G ← G + A W⁻¹G Aᵀ,  H ← H + Aᵀ H W⁻¹A

   (the right-hand sides from the old A, G, H), H → P quadratically: each doubling squares
   the closed loop's contraction, so a stabilizable model converges in a handful. Only
   n × n solves (Gaussian elimination with partial pivoting, the exact ZOH's), no
   eigenvalue problem. Where the iteration does not settle or leaves the finite numbers
   (no stabilizing solution: the cases where scipy raises), the weight is Q, as in Python.

Not imported for use (like ``_step_template``): :mod:`idmpc.nmpc.render` takes what
``KERNEL`` names into a plant's generated module and renders one entry per
discretization from ``templates/terminal.py.tmpl``. The stand-ins make the file
importable on its own; :func:`solve_dare` and :func:`equilibrium_input` run as plain
Python too (their tests hold them to scipy and to the plant's own method).
"""

import math

from idmpc._jit import njit
from idmpc.nmpc._zoh_template import solve_in_place
from idmpc.qp.riccati import copy_into


def linc(X, U, k, F, Jx, Ju, P):  # stand-in: the plant's f and continuous Jacobians at stage k
    raise NotImplementedError


DARE_DOUBLINGS = 60      # cap on the doublings (a stabilizable model settles in ~10)
DARE_TOL = 1e-13         # settled: Σ|ΔH| ≤ DARE_TOL Σ|H|
EQ_ITERATIONS = 50       # Gauss–Newton steps of the equilibrium input (Plant.equilibrium_input's)


@njit
def equilibrium_input(X, U, F, Jx, Ju, G, g, par):
    """U[0] ← an input that makes f(X[0], U[0]) = 0 in the least-squares sense.

    Gauss–Newton from the U[0] given. X (1, n), U (1, m); F (n,), Jx (n, n), Ju (n, m):
    f and its Jacobians (the plant's ``linc``); G (m, m), g (m, 1): the normal equations.
    Returns False when the iterate leaves the finite numbers.
    """
    n, m = X.shape[1], U.shape[1]
    for _ in range(EQ_ITERATIONS):
        linc(X, U, 0, F, Jx, Ju, par)
        trace = 0.0
        for a in range(m):
            s = 0.0
            for i in range(n):
                s -= Ju[i, a] * F[i]
            g[a, 0] = s
            for b in range(m):
                s = 0.0
                for i in range(n):
                    s += Ju[i, a] * Ju[i, b]
                G[a, b] = s
            trace += G[a, a]
        if not trace > 0.0:
            return trace == 0.0      # (f does not read u here: u stays; NaN: failure)
        for a in range(m):
            G[a, a] += 1e-14 * trace
        solve_in_place(G, g)
        step = 0.0
        size = 0.0
        for a in range(m):
            U[0, a] += g[a, 0]
            step += g[a, 0] * g[a, 0]
            size += U[0, a] * U[0, a]
        if not math.isfinite(step + size):
            return False
        if math.sqrt(step) < 1e-12 * (1.0 + math.sqrt(size)):
            break
    return True


@njit
def solve_dare(A, B, Q, Rr, S, P, RX, Ak, Gk, Hk, Wm, X, T1):
    """P ← the stabilizing solution of the DARE with cross weight (module docstring).

    A (n, n), B (n, m), Q (n, n), S (n, m); Rr (m, m): R on entry (overwritten). P (n, n)
    is written only on success. Scratch: RX (m, 2n), Ak, Gk, Hk, Wm, T1 (n, n), X (n, 2n).
    Returns False where the doubling does not settle to finite numbers (no stabilizing
    solution).
    """
    n, m = B.shape[0], B.shape[1]
    # R⁻¹ [Sᵀ | Bᵀ], with terminal_weight's ridge on R, then Ā, H = Q − S R⁻¹Sᵀ, G = B R⁻¹Bᵀ
    for a in range(m):
        Rr[a, a] += 1e-9
        for i in range(n):
            RX[a, i] = S[i, a]
            RX[a, n + i] = B[i, a]
    solve_in_place(Rr, RX)
    for i in range(n):
        for j in range(n):
            sa = A[i, j]
            sh = Q[i, j] + (1e-9 if i == j else 0.0)
            sg = 0.0
            for a in range(m):
                sa -= B[i, a] * RX[a, j]
                sh -= S[i, a] * RX[a, j]
                sg += B[i, a] * RX[a, n + j]
            Ak[i, j] = sa
            Hk[i, j] = sh
            Gk[i, j] = sg
    for _ in range(DARE_DOUBLINGS):
        change, size = _doubling(Ak, Gk, Hk, Wm, X, T1)
        if not math.isfinite(change + size):
            return False
        if change <= DARE_TOL * size:
            for i in range(n):
                for j in range(n):
                    P[i, j] = 0.5 * (Hk[i, j] + Hk[j, i])
            return True
    return False


@njit
def _doubling(Ak, Gk, Hk, Wm, X, T1):
    """One doubling of (A, G, H) in place (module docstring); returns (Σ|ΔH|, Σ|H|)."""
    n = Ak.shape[0]
    for i in range(n):                  # W = I + G H and X = [A | G], then X ← W⁻¹ X
        for j in range(n):
            s = 1.0 if i == j else 0.0
            for l in range(n):
                s += Gk[i, l] * Hk[l, j]
            Wm[i, j] = s
            X[i, j] = Ak[i, j]
            X[i, n + j] = Gk[i, j]
    solve_in_place(Wm, X)
    _product(Hk, X, 0, T1, False)       # T1 = H W⁻¹A
    change = 0.0
    size = 0.0
    for i in range(n):                  # H ← H + Aᵀ T1
        for j in range(n):
            s = Hk[i, j]
            for l in range(n):
                s += Ak[l, i] * T1[l, j]
            Wm[i, j] = s
            change += abs(s - Hk[i, j])
            size += abs(s)
    copy_into(Hk, Wm)
    _product(Ak, X, n, T1, False)       # G ← G + (A W⁻¹G) Aᵀ
    _product(T1, Ak, 0, Wm, True)
    for i in range(n):
        for j in range(n):
            Gk[i, j] += Wm[i, j]
    _product(Ak, X, 0, T1, False)       # A ← A W⁻¹A
    copy_into(Ak, T1)
    return change, size


@njit
def _product(L, R, c0, out, transposed):
    """out = L · R[:, c0 : c0 + n] (n × n), or L · Rᵀ where ``transposed``."""
    n = out.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += L[i, l] * (R[j, l] if transposed else R[l, c0 + j])
            out[i, j] = s


# What the generated module takes from this file, in order (idmpc.nmpc.render).
KERNEL = ("DARE_DOUBLINGS", "DARE_TOL", "EQ_ITERATIONS", "equilibrium_input", "_product", "_doubling",
          "solve_dare")
