"""numba, when it works; plain Python (same results, slow) when it does not.

``IDMPC_DISABLE_NUMBA=1`` forces the fallback (for tests of the no-numba path and for
platforms where numba imports but miscompiles). :func:`numba_available` says which one
is in use and, if it is the fallback, why.
"""

from __future__ import annotations

import os

__all__ = ["casadi_jit_options", "njit", "numba_available", "numba_reason"]

_reason = ""
try:
    if os.environ.get("IDMPC_DISABLE_NUMBA", "") not in ("", "0"):
        raise ImportError("disabled by IDMPC_DISABLE_NUMBA")
    import numba as _numba

    _HAVE = True
except Exception as exc:  # ImportError, or a broken binary install (OSError, …)
    _numba = None
    _HAVE = False
    _reason = f"{type(exc).__name__}: {exc}"


def numba_available() -> bool:
    """True when kernels are compiled by numba."""
    return _HAVE


def numba_reason() -> str:
    """Why numba is not used ('' when it is)."""
    return _reason


def njit(*args, **kwargs):
    """``numba.njit(cache=True, …)``, or the identity when numba is unavailable."""
    if _HAVE:
        kwargs.setdefault("cache", True)
        # no Python-style ZeroDivisionError checks; FMA contraction for the small loops, but
        # NaN and inf keep their meaning (bounds are ±inf). No reassociation: with it, the
        # process that compiles a kernel and the processes that load it from the cache ran
        # different code (closed loops apart at 1e-14), and a result must not depend on the
        # cache's state (tests/test_reproducible.py); without it the step is as fast.
        kwargs.setdefault("error_model", "numpy")
        kwargs.setdefault("fastmath", {"nsz", "arcp", "contract"})
        return _numba.njit(*args, **kwargs)
    if args and callable(args[0]):
        return args[0]
    return lambda f: f


_casadi_dir = None


def casadi_jit_options(flags=("-O2",)) -> dict:
    """Options of a CasADi Function compiled to C by the system compiler ("shell").

    CasADi writes the generated C file and the shared library into the working directory by
    default, and leaves the C file behind; here they go into one private temporary directory
    per process, removed at exit."""
    global _casadi_dir
    if _casadi_dir is None or not os.path.isdir(_casadi_dir):
        import atexit
        import shutil
        import tempfile

        _casadi_dir = tempfile.mkdtemp(prefix="idmpc-casadi-")
        atexit.register(shutil.rmtree, _casadi_dir, True)
    # the directory is removed as a whole at exit; CasADi's own clean-up would run later (when
    # its Functions are destroyed at interpreter shutdown) and warn of files already gone
    return {"jit": True, "compiler": "shell", "jit_name": "jit", "jit_temp_suffix": True,
            "jit_cleanup": False,
            "jit_options": {"flags": list(flags), "directory": _casadi_dir + os.sep, "cleanup": False}}
