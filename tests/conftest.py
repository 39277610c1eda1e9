"""Test session settings."""

import os

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed set of examples (reproducible); locally they explore.
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")




@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    """Small matrices: multi-threaded BLAS only contends (as the CLI, see idmpc.cli)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def reference_solve(prob):
    """Solve a cvxpy problem with Clarabel at tight tolerances, the reference of the QP tests.

    When Clarabel itself fails on a random example (seen at 1e-12 on a few ill-conditioned
    draws), the example cannot be checked: it is rejected (hypothesis draws another), never
    compared against a looser reference.
    """
    import cvxpy as cp
    from hypothesis import reject

    try:
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    except cp.error.SolverError:
        reject()
    return prob
