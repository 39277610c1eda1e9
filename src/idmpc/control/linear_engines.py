"""The linear MPC's QP engines: one table that ``MPCSettings.engine`` is checked against
and "auto" reads (the first engine that runs on this machine)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from idmpc._jit import numba_available, numba_reason

__all__ = ["LINEAR_ENGINES", "LinearEngine"]


@dataclass(frozen=True)
class LinearEngine:
    """One QP engine of the linear MPC (``MPCSettings.engine``).

    Parameters
    ----------
    name : str
        Its name.
    path : str
        The :attr:`LinearMPC.path` it runs ("kernel" or "qp").
    why_not : callable
        ``why_not()`` → "" when it runs on this machine, else the reason.
    description : str
        One line for the documentation.
    """

    name: str
    path: str
    why_not: Callable[[], str]
    description: str = ""


def _numba_missing() -> str:
    return "" if numba_available() else f"numba is not available ({numba_reason()})"


#: The linear MPC's QP engines, in the order "auto" tries them (an unconstrained MPC needs
#: none: its input is a linear feedback).
LINEAR_ENGINES = {e.name: e for e in (
    LinearEngine("kernel", "kernel", _numba_missing,
                 "compiled Riccati solvers: the active set, the interior point with output bounds"),
    LinearEngine("osqp", "qp", lambda: "", "the sparse QP in OSQP, set up once per model"),
)}
