"""idmpc's one status vocabulary, and the translations of each solver's own codes into it.

Every outcome idmpc reports — one QP, one MPC step, a closed loop, a design SDP, a sweep's
point — is a :class:`Status`. Each solver's native status (OSQP's integers, the compiled
Riccati and interior-point kernels' codes, cvxpy's strings for Clarabel and SCS, IPOPT's
``return_status`` text) is translated where its result enters idmpc, by the functions
below; the solver's own words are kept only as a detail beside the status.

``Status`` is a :class:`enum.StrEnum`: its value is the string result.json has always
carried (``"solved"``, ``"optimal"``, ``"completed"`` …), so files, comparisons with strings
and JSON stay as they were.
"""

from __future__ import annotations

import enum

__all__ = ["LQ_STATUS", "Status", "from_cvxpy", "from_ipopt", "from_lq_code"]


class Status(enum.StrEnum):
    """The outcome of a solve, a step, a closed loop or a study."""

    # one solve (QP, NLP) or one MPC step
    SOLVED = "solved"
    INACCURATE = "solved_inaccurate"
    CAPPED = "capped"                       # iteration cap: the best feasible point found
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    INFEASIBLE = "infeasible"               # no input satisfies the bounds
    MAX_ITERATIONS = "max_iterations"
    TIME_LIMIT = "time_limit"
    NON_CONVEX = "non_convex"
    NOT_FINITE = "not_finite"               # the problem's data (a linearization) are not finite
    FAILED = "failed"                       # the solver broke down (a non-PD reduced Hessian …)
    INTERRUPTED = "interrupted"
    ERROR = "error"
    # a design SDP (cvxpy's words, as result.json has them)
    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    UNBOUNDED = "unbounded"
    # a closed loop
    COMPLETED = "completed"
    DIVERGED = "diverged"                   # (a step: its plan left the model's region)
    SOLVER_FAILURE = "solver_failure"
    # a study's point (a sweep)
    OK = "ok"

    @property
    def ok(self) -> bool:
        """True when the result may be used (solved, capped at a feasible point, inaccurate but
        certified close, optimal, a completed loop, a finished point)."""
        return self in _USABLE


_USABLE = frozenset({Status.SOLVED, Status.INACCURATE, Status.CAPPED, Status.OPTIMAL,
                     Status.OPTIMAL_INACCURATE, Status.COMPLETED, Status.OK})

#: The status of each return code of the compiled Riccati active set and interior point
#: (idmpc.qp.riccati LQ_*, and the step's own 4, 5 and 6: a plan not to act on), indexed by
#: the code.
LQ_STATUS = (Status.SOLVED, Status.CAPPED, Status.INFEASIBLE, Status.FAILED, Status.NOT_FINITE, Status.ERROR,
             Status.DIVERGED)

_CVXPY = {"optimal": Status.OPTIMAL, "optimal_inaccurate": Status.OPTIMAL_INACCURATE,
          "infeasible": Status.INFEASIBLE, "infeasible_inaccurate": Status.INFEASIBLE,
          "unbounded": Status.UNBOUNDED, "unbounded_inaccurate": Status.UNBOUNDED,
          "user_limit": Status.MAX_ITERATIONS, "solver_error": Status.ERROR}

_IPOPT = {"Solve_Succeeded": Status.SOLVED, "Solved_To_Acceptable_Level": Status.INACCURATE,
          "Infeasible_Problem_Detected": Status.PRIMAL_INFEASIBLE,
          "Maximum_Iterations_Exceeded": Status.MAX_ITERATIONS,
          "Maximum_CpuTime_Exceeded": Status.TIME_LIMIT, "Maximum_WallTime_Exceeded": Status.TIME_LIMIT,
          "User_Requested_Stop": Status.INTERRUPTED,
          "Invalid_Number_Detected": Status.NOT_FINITE}


def from_lq_code(code: int) -> Status:
    """The status of a compiled LQ solve or MPC step from its integer code.

    Parameters
    ----------
    code : int
        0 solved, 1 capped, 2 infeasible, 3 failed, 4 not finite, 5 a state that does not fit.

    Returns
    -------
    Status
    """
    return LQ_STATUS[int(code)] if 0 <= int(code) < len(LQ_STATUS) else Status.ERROR


def from_cvxpy(status: str | None) -> Status:
    """The status of a cvxpy solve (Clarabel, SCS) from cvxpy's status string.

    Parameters
    ----------
    status : str or None
        ``problem.status``.

    Returns
    -------
    Status
    """
    return _CVXPY.get(str(status), Status.ERROR)


def from_ipopt(return_status: str | None, success: bool) -> Status:
    """The status of an IPOPT solve from its ``return_status`` text and success flag.

    Parameters
    ----------
    return_status : str or None
        IPOPT's own words (``"Solve_Succeeded"`` …).
    success : bool
        CasADi's success flag.

    Returns
    -------
    Status
    """
    if return_status in _IPOPT:
        return _IPOPT[return_status]
    return Status.SOLVED if success else Status.FAILED
