"""The one QP layer shared by linear MPC (applications) and nonlinear MPC."""

from idmpc.qp.kkt import kkt_residuals
from idmpc.qp.osqp_backend import OSQPSolver, QPResult
from idmpc.qp.status import QPStatus

__all__ = ["OSQPSolver", "QPResult", "QPStatus", "kkt_residuals"]
