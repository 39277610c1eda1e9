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
