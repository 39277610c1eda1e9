"""The kernel's "dare" terminal weight (idmpc.nmpc._terminal_template) against scipy.

The doubling algorithm and the equilibrium input run as plain Python here (``py_func``);
the C target translates the same functions (tests/test_ctarget.py holds the exported
library's recomputed weight to scipy's through its own interface).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from idmpc.nmpc._terminal_template import solve_dare

_solve = getattr(solve_dare, "py_func", solve_dare)


def _dare(A, B, Q, R, S):
    """The kernel's solution (or None where it reports none)."""
    n, m = B.shape
    z = np.zeros
    P = np.full((n, n), np.nan)
    ok = _solve(A, B, Q, R.copy(), S, P, z((m, 2 * n)), z((n, n)), z((n, n)), z((n, n)), z((n, n)),
                z((n, 2 * n)), z((n, n)))
    return P if ok else None


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), m=st.integers(1, 3),
       radius=st.floats(0.2, 1.6), cross=st.booleans())
def test_doubling_equals_scipys_dare(seed, n, m, radius, cross):
    """Random stabilizable systems (open loop stable and unstable, spectral radius up to
    1.6), with and without a cross weight: the stabilizing solution of scipy's
    solve_discrete_are (the Schur method) to 1e-9 relative, and it satisfies the DARE
    itself to 1e-9 relative."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)
    B = rng.standard_normal((n, m))
    L = rng.standard_normal((n + m, n + m))
    J = L @ L.T / (n + m) + 0.1 * np.eye(n + m)        # [[Q, S], [Sᵀ, R]] positive definite
    Q, S, R = J[:n, :n], (J[:n, n:] if cross else np.zeros((n, m))), J[n:, n:]
    Qr, Rr = Q + 1e-9 * np.eye(n), R + 1e-9 * np.eye(m)   # (terminal_weight's ridges)
    ref = solve_discrete_are(A, B, Qr, Rr, s=S)
    P = _dare(A, B, Q, R, S)
    assert P is not None
    scale = np.max(np.abs(ref))
    assert np.max(np.abs(P - ref)) <= 1e-9 * scale
    K = np.linalg.solve(Rr + B.T @ P @ B, B.T @ P @ A + S.T)
    residual = A.T @ P @ A - P - (A.T @ P @ B + S) @ K + Qr
    assert np.max(np.abs(residual)) <= 1e-9 * scale
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0      # the stabilizing one


def test_an_unstabilizable_model_has_no_solution_as_in_scipy():
    """An unstable mode the input cannot reach: scipy raises, the doubling reports none
    (the caller then uses Q, as terminal_weight does)."""
    A = np.diag([1.5, 0.5])
    B = np.array([[0.0], [1.0]])
    Q, R, S = np.eye(2), np.eye(1), np.zeros((2, 1))
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        solve_discrete_are(A, B, Q + 1e-9 * np.eye(2), R + 1e-9 * np.eye(1), s=S)
    with np.errstate(over="ignore", invalid="ignore"):      # (the doubling diverges)
        assert _dare(A, B, Q, R, S) is None

