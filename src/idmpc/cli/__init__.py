"""The ``idmpc`` command. It only parses, calls the library and writes files.

Exit codes: 0 success, 2 invalid arguments, 3 numerical failure.
"""

from __future__ import annotations

import argparse
import sys

from idmpc._version import __version__

__all__ = ["main"]

EXIT_OK, EXIT_USAGE, EXIT_NUMERICAL = 0, 2, 3


def _parser() -> argparse.ArgumentParser:
    from idmpc.cli import bench_cmd, cache_cmd, design_cmd, identify_cmd, mpc_cmd, signal_cmd, sweep_cmd

    p = argparse.ArgumentParser(
        prog="idmpc",
        description="Application-oriented optimal input design and fast MPC of nonlinear systems.",
    )
    p.add_argument("--version", action="version", version=f"idmpc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    design_cmd.register(sub)
    mpc_cmd.register(sub)
    sweep_cmd.register(sub)
    signal_cmd.register(sub)
    identify_cmd.register(sub)
    bench_cmd.register(sub)
    cache_cmd.register(sub)
    return p


def _run_limited(args):
    """Run a command with one BLAS thread (IDMPC_BLAS_THREADS overrides).

    idmpc's matrices are small (a few to a few hundred rows): multi-threaded BLAS only
    adds contention there — measured 569 ms against 34 ms for one grey-box PEM on a
    busy 2-core machine. Parallelism comes from ``--jobs`` processes instead.
    """
    import os

    from threadpoolctl import threadpool_limits

    limit = int(os.environ.get("IDMPC_BLAS_THREADS", "1"))
    with threadpool_limits(limits=limit, user_api="blas"):
        return args.run(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``idmpc`` console script; returns the exit code."""
    from idmpc.design import InfeasibleDesignError
    from idmpc.errors import (
        IdentifiabilityError,
        SolverError,
        StabilityError,
        UnstableClosedLoopError,
    )

    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(_run_limited(args) or EXIT_OK)
    except (StabilityError, SolverError, IdentifiabilityError, InfeasibleDesignError,
            UnstableClosedLoopError) as exc:
        print(f"idmpc {args.command}: numerical failure: {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    except (ValueError, TypeError) as exc:
        print(f"idmpc {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
