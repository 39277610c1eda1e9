"""``--jobs`` and ``--scheduler``: how many processes, or which Dask cluster, a command uses."""

from __future__ import annotations

import os

from idmpc.errors import InputError
from idmpc.parallel import dask_client

__all__ = ["check_jobs", "resolve_jobs"]


def check_jobs(jobs) -> int:
    """--jobs: ≥ 1, or −1 for all cores."""
    if jobs == 0 or jobs < -1:
        raise InputError(f"--jobs must be ≥ 1, or -1 for all cores, got {jobs}", field="--jobs")
    return jobs


def resolve_jobs(args):
    """--scheduler (or IDMPC_SCHEDULER) → a Dask client; else the --jobs count."""
    address = getattr(args, "scheduler", None) or os.environ.get("IDMPC_SCHEDULER")
    if address:
        try:
            return dask_client(address)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler {address}: cannot connect to a Dask scheduler there "
                             f"({exc}); check the address", field="--scheduler") from None
    return check_jobs(args.jobs)
