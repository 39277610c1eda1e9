"""Test session settings."""

import pytest


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    """Small matrices: multi-threaded BLAS only contends (as the CLI, see idmpc.cli)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
