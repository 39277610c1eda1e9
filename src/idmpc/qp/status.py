"""idmpc's own QP status, translated from each solver's codes at the boundary."""

from __future__ import annotations

import enum

__all__ = ["QPStatus"]


class QPStatus(enum.Enum):
    """Outcome of a QP solve."""

    SOLVED = "solved"
    INACCURATE = "solved_inaccurate"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    MAX_ITERATIONS = "max_iterations"
    TIME_LIMIT = "time_limit"
    NON_CONVEX = "non_convex"
    INTERRUPTED = "interrupted"
    ERROR = "error"

    @property
    def ok(self) -> bool:
        """True when the returned point may be used (solved or solved inaccurately)."""
        return self in (QPStatus.SOLVED, QPStatus.INACCURATE)
