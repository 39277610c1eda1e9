"""idmpc's QP status: the one :class:`~idmpc.status.Status` (the QP solvers' codes are
translated into it at the boundary, :mod:`idmpc.qp.osqp_backend`)."""

from __future__ import annotations

from idmpc.status import Status

__all__ = ["QPStatus"]

#: The status of a QP solve (the name the QP layer has always used).
QPStatus = Status
