"""The ``idmpc`` command. It only parses, calls the library and writes files.

Exit codes: 0 success, 2 invalid input, 3 numerical failure, 130 interrupted
(1: an unexpected error, i.e. a bug).
"""

from __future__ import annotations

import argparse
import sys

from idmpc._version import __version__

__all__ = ["main"]

EXIT_OK, EXIT_BUG, EXIT_USAGE, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away) and exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    from idmpc.cli import (
        bench_cmd,
        cache_cmd,
        check_cmd,
        design_cmd,
        identify_cmd,
        mpc_cmd,
        signal_cmd,
        sweep_cmd,
    )

    p = _Parser(
        prog="idmpc",
        description="Application-oriented optimal input design and fast MPC of nonlinear systems.",
    )
    p.add_argument("--version", action="version", version=f"idmpc {__version__}")
    p.add_argument("--debug", action="store_true",
                   help="show the Python traceback of an error (also: IDMPC_DEBUG=1)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    design_cmd.register(sub)
    mpc_cmd.register(sub)
    sweep_cmd.register(sub)
    signal_cmd.register(sub)
    identify_cmd.register(sub)
    check_cmd.register(sub)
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


def _one_line(exc: BaseException) -> str:
    """An exception's message on at most three lines."""
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()] or [type(exc).__name__]
    return "\n".join(lines[:3])


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``idmpc`` console script; returns the exit code.

    Exit codes: 0 success, 2 invalid input (:class:`~idmpc.errors.InputError`: scenario,
    options, files, paths, resources), 3 numerical failure
    (:class:`~idmpc.errors.NumericalError`), 130 interrupted, 1 an unexpected error (a
    bug: please report it with the ``--debug`` traceback). No traceback is printed
    unless ``--debug`` is given or IDMPC_DEBUG=1.
    """
    import os

    from idmpc import _interrupt
    from idmpc.errors import IdmpcError, Interrupted

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("IDMPC_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]   # accepted anywhere on the line
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    name = f"idmpc {args.command}"
    with _interrupt.handlers():
        try:
            return int(_run_limited(args) or EXIT_OK)
        except (KeyboardInterrupt, Interrupted) as exc:
            if debug:
                raise
            hint = getattr(exc, "hint", "")
            msg = str(exc) if isinstance(exc, Interrupted) else "interrupted"
            print(f"{name}: {msg}" + (f"; {hint}" if hint else ""), file=sys.stderr)
            return EXIT_INTERRUPTED
        except IdmpcError as exc:
            if debug:
                raise
            if _interrupt.requested():   # a failure caused by the interrupt (a worker killed)
                print(f"{name}: interrupted by {_interrupt.requested()}", file=sys.stderr)
                return EXIT_INTERRUPTED
            hint = getattr(exc, "hint", "")
            msg = _one_line(exc).splitlines()[:2 if hint else 3]
            print(f"{name}: {exc.category}: " + "\n".join(msg) + (f"\n  {hint}" if hint else ""),
                  file=sys.stderr)
            return exc.exit_code
        except BrokenPipeError:   # the reader of our output went away (`| head`): not a failure
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return EXIT_OK
        except MemoryError:
            if debug:
                raise
            print(f"{name}: error: out of memory; reduce the problem size (experiment.N, "
                  "design.order, --mc, horizon)", file=sys.stderr)
            return EXIT_USAGE
        except Exception as exc:
            if debug:
                raise
            if _interrupt.requested():
                print(f"{name}: interrupted by {_interrupt.requested()}", file=sys.stderr)
                return EXIT_INTERRUPTED
            print(f"{name}: unexpected error (a bug in idmpc; rerun with --debug and report the "
                  f"traceback): {type(exc).__name__}: {_one_line(exc).splitlines()[0]}", file=sys.stderr)
            return EXIT_BUG


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
