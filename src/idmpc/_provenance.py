"""What produced a result: versions, the command line, the seed and sizes that ran."""

from __future__ import annotations

import platform
import sys
import time
from importlib import metadata

from idmpc._version import __version__

__all__ = ["provenance"]

_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "scs", "osqp", "casadi", "numba", "joblib")


def _versions() -> dict:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(*, argv=None, overrides: dict | None = None, **ran) -> dict:
    """The ``provenance`` block of a result.json.

    Parameters
    ----------
    argv : list of str, optional
        The command line (default ``sys.argv``).
    overrides : dict, optional
        The ``--set`` overrides as parsed.
    **ran
        What actually ran: ``seed``, ``runs`` (Monte Carlo size), ``steps``…
    """
    return {"idmpc": __version__, "python": platform.python_version(), "platform": platform.platform(),
            "packages": _versions(), "command": list(sys.argv if argv is None else argv),
            "overrides": dict(overrides or {}), **ran,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
