"""``idmpc bench mpc``: the nonlinear MPC step, side by side in one run.

For each task: the SLMPC (OSQP, fixed sparsity, in-place updates), the same QP
rebuilt as a cvxpy problem every step (the thesis's approach), and the full
nonlinear MPC with CasADi + IPOPT; medians, 95th percentiles and ratios; and the
SLMPC step time against the horizon (T = 20 … 320) with its log–log slope.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

__all__ = ["run"]

TARGETS = {"pendulum-swingup_median_ms": 0.3, "arm-reach_median_ms": 0.5, "p95_over_median": 3.0,
           "speedup_vs_ipopt": 20.0, "speedup_vs_cvxpy_rebuild": 200.0}


def _cvxpy_step_times(mpc, x0, steps: int) -> np.ndarray:
    """The thesis's approach: the MPC QP written symbolically in cvxpy and rebuilt every
    step from the step's linearization (same A_k, B_k, c_k, weights and bounds), solved
    with OSQP through cvxpy. Timed: build + canonicalize + solve."""
    import warnings

    import cvxpy as cp

    from idmpc.nmpc.discretize import rk4_function

    s = mpc.settings
    F = rk4_function(mpc.plant, s.Ts, 20)
    state = mpc.initial_state(x0)
    x = np.asarray(x0, float)
    wx, wu = s.state_weight, s.input_weight
    lo_u, hi_u = mpc.plant.u_bounds
    times = []
    for _ in range(steps):
        u, state, _ = mpc.step(state, x)
        A, B, c, ref = mpc.last_linearization
        t0 = time.perf_counter()
        T, n, m = mpc.T, mpc.n, mpc.m
        X = cp.Variable((T + 1, n))
        U = cp.Variable((T, m))
        cost = 0
        cons = [X[0] == x]
        for k in range(T):
            cost += cp.sum_squares(cp.multiply(wx, X[k] - ref[k])) + cp.sum_squares(cp.multiply(wu, U[k]))
            cons += [X[k + 1] == A[k] @ X[k] + B[k] @ U[k] + c[k], U[k] >= lo_u, U[k] <= hi_u]
        cost += cp.quad_form(X[T] - ref[T], cp.psd_wrap(mpc.P_T))
        prob = cp.Problem(cp.Minimize(cost), cons)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.OSQP, eps_abs=s.eps, eps_rel=s.eps)
        times.append(time.perf_counter() - t0)
        x = np.asarray(F(x, u)).ravel()
    return np.array(times)


def _stats(s):
    return {"median_ms": float(np.median(s) * 1e3), "p95_ms": float(np.percentile(s, 95) * 1e3),
            "max_ms": float(np.max(s) * 1e3), "n": int(s.size)}


def run(*, repeats: int = 1, cvxpy_steps: int = 15) -> dict:
    from idmpc.scenario.mpc import _controller, load_mpc_scenario
    from idmpc.sim.nonlinear import simulate_mpc

    t_start = time.perf_counter()
    tasks = {}
    for name in ("pendulum-swingup", "pendulum-balance", "arm-reach"):
        sc = load_mpc_scenario(name)
        x0 = np.asarray(sc.task.x0, float)
        K = round(sc.task.duration / sc.mpc.Ts)
        plant, _slm = _controller(sc, "slmpc")
        t_slm = np.concatenate([simulate_mpc(plant, _controller(sc, "slmpc")[1], x0, K).step_seconds
                                for _ in range(repeats)])
        _, ip = _controller(sc, "nmpc")
        r_ip = simulate_mpc(plant, ip, x0, K)
        t_cvx = _cvxpy_step_times(_controller(sc, "slmpc")[1], x0, cvxpy_steps)
        r_slm = simulate_mpc(plant, _controller(sc, "slmpc")[1], x0, K)
        tasks[name] = {
            "horizon": sc.mpc.horizon, "steps": K,
            "slmpc": _stats(t_slm), "ipopt": _stats(r_ip.step_seconds),
            "cvxpy_rebuild": {**_stats(t_cvx), "note": f"first {cvxpy_steps} steps of the run"},
            "speedup_vs_ipopt": float(np.median(r_ip.step_seconds) / np.median(t_slm)),
            "speedup_vs_cvxpy_rebuild": float(np.median(t_cvx) / np.median(t_slm)),
            "closed_loop_cost": {"slmpc": r_slm.closed_loop_cost, "ipopt": r_ip.closed_loop_cost,
                                 "ratio": r_slm.closed_loop_cost / r_ip.closed_loop_cost},
        }
    # step time against the horizon
    sc = load_mpc_scenario("pendulum-balance")
    x0 = np.asarray(sc.task.x0, float)
    scaling = []
    for T in (20, 40, 80, 160, 320):
        sct = load_mpc_scenario("pendulum-balance", overrides={"mpc.horizon": T})
        plant, c = _controller(sct, "slmpc")
        r = simulate_mpc(plant, c, x0, 100)
        scaling.append({"horizon": T, "median_ms": float(np.median(r.step_seconds) * 1e3)})
    Ts = np.log([s["horizon"] for s in scaling])
    ms = np.log([s["median_ms"] for s in scaling])
    slope = float(np.polyfit(Ts, ms, 1)[0])
    result = {"benchmark": "mpc",
              "machine": {"python": platform.python_version(), "platform": platform.platform(),
                          "cpus": os.cpu_count()},
              "tasks": tasks, "horizon_scaling": {"points": scaling, "loglog_slope": slope},
              "targets": TARGETS, "total_seconds": time.perf_counter() - t_start}
    sw, ar = tasks["pendulum-swingup"], tasks["arm-reach"]
    result["meets_targets"] = {
        "pendulum-swingup_median_ms": sw["slmpc"]["median_ms"] <= TARGETS["pendulum-swingup_median_ms"],
        "arm-reach_median_ms": ar["slmpc"]["median_ms"] <= TARGETS["arm-reach_median_ms"],
        "p95_over_median": all(t["slmpc"]["p95_ms"] <= 3 * t["slmpc"]["median_ms"] for t in tasks.values()),
        "speedup_vs_ipopt": all(t["speedup_vs_ipopt"] >= 20 for t in tasks.values()),
        "speedup_vs_cvxpy_rebuild": all(t["speedup_vs_cvxpy_rebuild"] >= 200 for t in tasks.values()),
    }
    return result
