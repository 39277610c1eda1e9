"""Nonlinear MPC by successive linearization, and the IPOPT reference."""

from idmpc.nmpc.discretize import Linearizer, rk4_function
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.slmpc import SLMPC, NMPCSettings, SLMPCState, StepRecord

__all__ = ["SLMPC", "IpoptMPC", "Linearizer", "NMPCSettings", "SLMPCState", "StepRecord", "rk4_function"]
