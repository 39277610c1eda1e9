"""The ``idmpc`` command. It only parses, calls the library and writes files.

Exit codes: 0 success, 2 invalid input, 3 numerical failure, 130 interrupted
(1: an unexpected error, i.e. a bug).
"""

from __future__ import annotations

import importlib
import os
import sys

from threadpoolctl import threadpool_limits

from idmpc import _interrupt
from idmpc.cli.parser import build_parser
from idmpc.errors import IdmpcError, Interrupted

__all__ = ["main"]

# 1 is an answer, not a failure: `idmpc check` says "not good enough" with it. 70 is
# sysexits' EX_SOFTWARE (an internal error).
EXIT_OK, EXIT_NO, EXIT_USAGE, EXIT_NUMERICAL, EXIT_INTERRUPTED, EXIT_BUG = 0, 1, 2, 3, 130, 70


def _run_limited(args):
    """Run a command with one BLAS thread (IDMPC_BLAS_THREADS overrides).

    idmpc's matrices are small (a few to a few hundred rows): multi-threaded BLAS only
    adds contention there — measured 569 ms against 34 ms for one grey-box PEM on a
    busy 2-core machine. Parallelism comes from ``--jobs`` processes instead.
    """
    limit = int(os.environ.get("IDMPC_BLAS_THREADS", "1"))
    with threadpool_limits(limits=limit, user_api="blas"):
        module, function = args.entry.split(":")
        # the command's module loads here, after parsing (its library imports are heavy)
        return getattr(importlib.import_module(module), function)(args)


def _one_line(exc: BaseException) -> str:
    """An exception's message on at most three lines."""
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()] or [type(exc).__name__]
    return "\n".join(lines[:3])


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``idmpc`` console script; returns the exit code.

    Exit codes: 0 success, 2 invalid input (:class:`~idmpc.errors.InputError`: scenario,
    options, files, paths, resources), 3 numerical failure
    (:class:`~idmpc.errors.NumericalError`), 130 interrupted, 70 an unexpected error (a
    bug: please report it with the ``--debug`` traceback); 1 is an answer: ``idmpc check``'s
    "not good enough". No traceback is printed
    unless ``--debug`` is given or IDMPC_DEBUG=1.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("IDMPC_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]   # accepted anywhere on the line
    parser = build_parser()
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
