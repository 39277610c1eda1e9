"""Nonlinear MPC by successive linearization (OSQP and compiled engines), and the IPOPT reference."""

from idmpc.nmpc.discretize import Linearizer, rk4_function
from idmpc.nmpc.estimate import EstimateState, ExtendedKalmanFilter
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.kernel import KernelMPC, KernelUnsupported, kernel_support, make_controller
from idmpc.nmpc.problem import MPCProblem, mpc_problem
from idmpc.nmpc.slmpc import SLMPC, NMPCSettings, SLMPCState, StepRecord

__all__ = ["SLMPC", "EstimateState", "ExtendedKalmanFilter", "IpoptMPC", "KernelMPC", "KernelUnsupported",
           "Linearizer", "MPCProblem", "NMPCSettings", "SLMPCState", "StepRecord", "kernel_support",
           "make_controller", "mpc_problem", "rk4_function"]
