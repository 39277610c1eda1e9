"""Nonlinear MPC by successive linearization (OSQP and compiled engines), and the IPOPT reference."""

from idmpc.nmpc.discretize import Linearizer, rk4_function
from idmpc.nmpc.engines import ENGINES, Engine, choose_engine, make_controller, register_engine
from idmpc.nmpc.estimate import EstimateState, ExtendedKalmanFilter
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.kernel import KernelMPC, KernelUnsupported, kernel_support
from idmpc.nmpc.problem import MPCProblem, mpc_problem
from idmpc.nmpc.records import SLMPCState, StepRecord
from idmpc.nmpc.settings import NMPCSettings
from idmpc.nmpc.slmpc import SLMPC

__all__ = ["ENGINES", "SLMPC", "Engine", "EstimateState", "ExtendedKalmanFilter", "IpoptMPC", "KernelMPC",
           "KernelUnsupported", "Linearizer", "MPCProblem", "NMPCSettings", "SLMPCState", "StepRecord",
           "choose_engine", "kernel_support", "make_controller", "mpc_problem", "register_engine",
           "rk4_function"]
