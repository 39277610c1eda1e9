"""Closed-loop simulation."""

from idmpc.sim.closed_loop import ClosedLoopResult, closed_loop_matrices, simulate_closed_loop

__all__ = ["ClosedLoopResult", "closed_loop_matrices", "simulate_closed_loop"]
