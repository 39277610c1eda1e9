"""``idmpc bench applications``: speed of the controllers inside V_app.

Measured in process, side by side in one run: the MPC step (FIR nb = 4,
horizon 10) on both solution paths, one 500-step closed-loop simulation, and a
full central-difference Hessian (d = 4) with the constrained MPC inside.
Medians and 95th percentiles; the machine is shared, so ratios within one run
are the trustworthy numbers.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

import idmpc
from idmpc.application import ApplicationCost, central_difference_hessian
from idmpc.control import MPCSettings
from idmpc.control.prediction import as_statespace
from idmpc.sim import simulate_closed_loop

__all__ = ["run"]

TARGETS = {"constrained_step_median_ms": 0.2, "simulation_500_ms": 5.0, "hessian_d4_seconds": 10.0}


def _square(n: int, period: int = 20) -> np.ndarray:
    return np.where((np.arange(n) // (period // 2)) % 2 == 0, 1.0, -1.0)


def _step_times(ctrl, plant, r, v) -> np.ndarray:
    """Wall time of each controller.step in a closed loop, seconds."""
    A0, B0, C0, _ = (np.asarray(m, float) for m in as_statespace(plant))
    B0, C0 = B0[:, 0], C0[0]
    x = np.zeros(A0.shape[0])
    m = ctrl.initial_state()
    times = np.empty(r.size)
    clock = time.perf_counter
    for k in range(r.size):
        y = float(C0 @ x) + v[k]
        R = ctrl.preview(r, k)
        t0 = clock()
        u, m, _ = ctrl.step(m, y, R)
        times[k] = clock() - t0
        x = A0 @ x + B0 * u
    return times


def _stats(seconds: np.ndarray, unit: float = 1e3) -> dict:
    return {"median": float(np.median(seconds) * unit), "p95": float(np.percentile(seconds, 95) * unit),
            "n": int(seconds.size)}


def run(*, repeats: int = 20, seed: int = 0) -> dict:
    """Run the benchmark and return the JSON-ready result."""
    t_start = time.perf_counter()
    plant = idmpc.fir([0.5, 0.3, 0.2, 0.1])
    rng = np.random.default_rng(seed)
    r = _square(1000)
    v = 0.1 * rng.standard_normal(r.size)
    free = MPCSettings(horizon=10, input_weight=0.01)
    boxed = MPCSettings(horizon=10, input_weight=0.01, u_bounds=(-1.2, 1.2), du_bounds=(-0.8, 0.8))
    ctrl_free, ctrl_boxed = free.design(plant), boxed.design(plant)
    # interleave the two so both see the same machine load
    t_free, t_boxed = [], []
    for _ in range(3):
        t_free.append(_step_times(ctrl_free, plant, r, v))
        t_boxed.append(_step_times(ctrl_boxed, plant, r, v))
    t_free, t_boxed = np.concatenate(t_free), np.concatenate(t_boxed)
    iters = ctrl_boxed.stats["iterations"] / max(ctrl_boxed.stats["solves"], 1)

    r500, v500 = _square(500), 0.1 * rng.standard_normal(500)
    sims, sims_qp = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate_closed_loop(plant, ctrl_free, r500, v500)
        sims.append(time.perf_counter() - t0)
    for _ in range(max(3, repeats // 5)):
        t0 = time.perf_counter()
        simulate_closed_loop(plant, ctrl_boxed, r500, v500)
        sims_qp.append(time.perf_counter() - t0)

    cost = ApplicationCost(plant, boxed, _square(100))
    t0 = time.perf_counter()
    hess = central_difference_hessian(cost, gamma=50)
    t_hess = time.perf_counter() - t0

    result = {
        "benchmark": "applications",
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "mpc_step_ms": {
            "model": "FIR nb=4, horizon 10",
            "unconstrained_feedback": _stats(t_free),
            "constrained_osqp": {**_stats(t_boxed), "mean_osqp_iterations": iters},
            "ratio_constrained_to_unconstrained_median": float(np.median(t_boxed) / np.median(t_free)),
        },
        "closed_loop_500_steps_ms": {"unconstrained_linear": _stats(np.array(sims)),
                                     "constrained_osqp": _stats(np.array(sims_qp))},
        "hessian_d4_constrained": {"seconds": t_hess, "evaluations": hess.evaluations,
                                   "method": hess.method,
                                   "eigenvalues": hess.eigenvalues.tolist()},
        "targets": TARGETS,
    }
    result["meets_targets"] = {
        "constrained_step_median_ms": result["mpc_step_ms"]["constrained_osqp"]["median"]
        <= TARGETS["constrained_step_median_ms"],
        "simulation_500_ms": result["closed_loop_500_steps_ms"]["unconstrained_linear"]["median"]
        <= TARGETS["simulation_500_ms"],
        "hessian_d4_seconds": t_hess <= TARGETS["hessian_d4_seconds"],
    }
    result["total_seconds"] = time.perf_counter() - t_start
    return result
