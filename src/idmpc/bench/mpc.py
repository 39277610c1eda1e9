"""``idmpc bench mpc``: the nonlinear MPC step, side by side in one run.

For each task: the SLMPC on the compiled engine (numba kernel) and on the OSQP engine
(fixed sparsity, in-place updates), the same QP rebuilt as a cvxpy problem every step
(the thesis's approach), and the full nonlinear MPC with CasADi + IPOPT; medians, 95th
percentiles and ratios; the compiled engine's cold compile and cached load times (in
fresh processes); both engines' step time against the horizon (T = 20 … 320) with
the log–log slope; and the cart on a finite track (:mod:`idmpc.bench.cart`: a user's
plant whose swing-up rides a hard state bound), compiled engine against IPOPT from the
same perturbed starts: successes, the bound's largest violation, step times; and each
task with only its angles measured through the compiled EKF (the update's time beside the
step's, the cost against the whole state measured with the same noise); and the step
exported as C, timed by its own harness beside the numba engine
(:mod:`idmpc.bench.c_target`).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

from idmpc.bench.c_target import run_c_target
from idmpc.bench.cart import run_cart
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.sim.nonlinear import simulate_mpc
from idmpc.studies.mpc import build_controller as _controller

__all__ = ["run"]

TARGETS = {"pendulum-swingup_median_ms": 0.3, "arm-reach_median_ms": 0.5, "p95_over_median": 3.0,
           "speedup_vs_ipopt": 20.0, "speedup_vs_cvxpy_rebuild": 200.0,
           "kernel_pendulum_median_us": 20.0, "kernel_pendulum_p95_us": 80.0,
           "kernel_arm-reach_median_us": 40.0, "kernel_cold_compile_s": 20.0, "kernel_cached_load_s": 0.5,
           "kernel_step_linear_in_horizon": 0.25,   # max relative residual of a + b·T
           # the cart on a ±0.5 m track (a user's plant, hard bound; idmpc.bench.cart)
           "cart_bound_violation_m": 1e-6, "cart_kernel_speedup_vs_ipopt": 100.0,
           "cart_kernel_p95_over_median": 5.0,
           # output feedback: the angles measured (σ = 1 mrad), the compiled EKF
           "ekf_update_us": 10.0, "output_feedback_cost_ratio": 1.05}

# the measured states of each task's output-feedback run (the rigs' encoder angles)
MEASURED = {"pendulum-swingup": ("theta_p", "theta_r"), "pendulum-balance": ("theta_p", "theta_r"),
            "arm-reach": ("theta1", "theta2")}


def _load_times() -> dict:
    """Cold compile and cached load of the compiled engine, each in a fresh process."""
    code = ("import json, time; t0 = time.perf_counter(); "
            "from idmpc.scenario.kinds import load_mpc_scenario; "
            "from idmpc.studies.mpc import build_controller as _controller; "
            "t1 = time.perf_counter(); p, c = _controller(load_mpc_scenario('pendulum-swingup'), "
            "'slmpc', 'kernel'); print(json.dumps({'load_s': c.load_seconds, "
            "'import_s': t1 - t0, 'process_s': time.perf_counter() - t0}))")
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "IDMPC_CACHE_DIR": d}
        for label in ("cold", "cached"):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                               check=False)
            if r.returncode != 0:
                return {"error": r.stderr.strip().splitlines()[-1] if r.stderr else "failed"}
            out[label] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def _cvxpy_step_times(mpc, x0, steps: int) -> np.ndarray:
    """The thesis's approach: the MPC QP written symbolically in cvxpy and rebuilt every
    step from the step's linearization (same A_k, B_k, c_k, weights and bounds), solved
    with OSQP through cvxpy. Timed: build + canonicalize + solve."""
    import cvxpy as cp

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


def run(*, repeats: int = 1, cvxpy_steps: int = 15, starts: int = 20) -> dict:
    """The MPC benchmark: kernel, OSQP engine, IPOPT and cvxpy on three tasks, the cart on
    its track, and step time against the horizon (see the module docstring).

    Parameters
    ----------
    repeats : int
        Closed loops per engine per task (the engines alternate).
    cvxpy_steps : int
        Steps of the cvxpy rebuild timed.
    starts : int
        Perturbed starts of the cart.

    Returns
    -------
    dict
        JSON-ready: per task, per engine, the targets met.
    """
    t_start = time.perf_counter()
    loads = _load_times()
    tasks = {name: _task(name, repeats, cvxpy_steps)
             for name in ("pendulum-swingup", "pendulum-balance", "arm-reach")}
    # a user's plant with a hard state bound the best swing-up rides: kernel and IPOPT
    # from the same perturbed starts
    cart = run_cart(("kernel", "ipopt"), starts=starts)
    scaling = _horizon_scaling()
    # the same step exported as C, timed by its own harness beside the numba engine
    c_target = run_c_target(repeats=max(3, repeats))
    result = {"benchmark": "mpc", "c_target": c_target,
              "machine": {"python": platform.python_version(), "platform": platform.platform(),
                          "cpus": os.cpu_count()},
              "kernel_load": loads, "tasks": tasks, "cart-track": cart, "horizon_scaling": scaling,
              "targets": TARGETS, "total_seconds": time.perf_counter() - t_start}
    result["meets_targets"] = _meets_targets(tasks, cart, loads, scaling["linear_fit"])
    return result


def _task(name: str, repeats: int, cvxpy_steps: int) -> dict:
    """One task's engines side by side: step times, costs and output feedback."""
    sc = load_mpc_scenario(name)
    x0 = np.asarray(sc.task.x0, float)
    K = round(sc.task.duration / sc.mpc.settings.Ts)
    plant, _ = _controller(sc, "slmpc", "osqp")
    # the engines alternate run by run, so machine noise hits both alike
    t_ker, t_osq, r_ker, r_osq = [], [], None, None
    for _ in range(repeats):
        r_ker = simulate_mpc(plant, _controller(sc, "slmpc", "kernel")[1], x0, K)
        r_osq = simulate_mpc(plant, _controller(sc, "slmpc", "osqp")[1], x0, K)
        t_ker.append(r_ker.step_seconds)
        t_osq.append(r_osq.step_seconds)
    t_ker, t_osq = np.concatenate(t_ker), np.concatenate(t_osq)
    _, ip = _controller(sc, "nmpc")
    r_ip = simulate_mpc(plant, ip, x0, K)
    t_cvx = _cvxpy_step_times(_controller(sc, "slmpc", "osqp")[1], x0, cvxpy_steps)
    med_k, med_o = np.median(t_ker), np.median(t_osq)
    # output feedback: only the angles measured, through the compiled EKF, against the
    # whole state measured with the same noise
    s = sc.mpc.settings
    ekf = ExtendedKalmanFilter(plant, s.Ts, MEASURED[name], 1e-3, substeps=s.substeps)
    ctrl_k = _controller(sc, "slmpc", "kernel")[1]
    r_of = simulate_mpc(plant, ctrl_k, x0, K, estimator=ekf, seed=1)
    r_fs = simulate_mpc(plant, ctrl_k, x0, K, noise=1e-3, seed=1)
    return {
        "horizon": sc.mpc.settings.horizon, "steps": K,
        "output_feedback": {"measured": list(MEASURED[name]), "sigma": 1e-3,
                            "ekf_compiled": ekf.compiled,
                            "ekf_update_us": float(np.median(r_of.estimate_seconds) * 1e6),
                            "kernel_step_us": float(np.median(r_of.step_seconds) * 1e6),
                            "closed_loop_cost": r_of.closed_loop_cost,
                            "full_state_cost": r_fs.closed_loop_cost,
                            "cost_ratio": r_of.closed_loop_cost / r_fs.closed_loop_cost,
                            "estimation_rmse": r_of.estimation_rmse().tolist()},
        "kernel": {**_stats(t_ker), "median_us": float(med_k * 1e6),
                   "p95_us": float(np.percentile(t_ker, 95) * 1e6)},
        "slmpc": _stats(t_osq), "ipopt": _stats(r_ip.step_seconds),
        "cvxpy_rebuild": {**_stats(t_cvx), "note": f"first {cvxpy_steps} steps of the run"},
        "kernel_speedup_vs_osqp": float(med_o / med_k),
        "kernel_speedup_vs_ipopt": float(np.median(r_ip.step_seconds) / med_k),
        "speedup_vs_ipopt": float(np.median(r_ip.step_seconds) / med_o),
        "speedup_vs_cvxpy_rebuild": float(np.median(t_cvx) / med_o),
        "kernel_speedup_vs_cvxpy_rebuild": float(np.median(t_cvx) / med_k),
        "closed_loop_cost": {"kernel": r_ker.closed_loop_cost, "slmpc": r_osq.closed_loop_cost,
                             "ipopt": r_ip.closed_loop_cost,
                             "kernel_over_osqp": r_ker.closed_loop_cost / r_osq.closed_loop_cost,
                             "ratio": r_osq.closed_loop_cost / r_ip.closed_loop_cost},
    }


def _horizon_scaling() -> dict:
    """Step time against the horizon, both engines, with the log-log slope and a linear fit."""
    x0 = np.asarray(load_mpc_scenario("pendulum-balance").task.x0, float)
    scaling = {"kernel": [], "osqp": []}
    for T in (20, 40, 80, 160, 320):
        sct = load_mpc_scenario("pendulum-balance", overrides={"mpc.horizon": T})
        times = {eng: [] for eng in scaling}
        for _ in range(3):          # the engines alternate, so machine noise hits both alike
            for eng in scaling:
                plant, c = _controller(sct, "slmpc", eng)
                times[eng].append(simulate_mpc(plant, c, x0, 100).step_seconds)
        for eng in scaling:
            med = float(np.median(np.concatenate(times[eng])) * 1e3)
            scaling[eng].append({"horizon": T, "median_ms": med})
    slopes = {eng: float(np.polyfit(np.log([p["horizon"] for p in pts]),
                                    np.log([p["median_ms"] for p in pts]), 1)[0])
              for eng, pts in scaling.items()}
    # linear in T: a fixed cost plus a cost per stage, and how far the points are off it
    linear = {}
    for eng, pts in scaling.items():
        Tv, tv = np.array([p["horizon"] for p in pts], float), np.array([p["median_ms"] for p in pts])
        b, a = np.polyfit(Tv, tv, 1)
        linear[eng] = {"fixed_ms": float(a), "per_stage_ms": float(b),
                       "max_relative_residual": float(np.max(np.abs(a + b * Tv - tv) / tv))}
    return {"points": scaling, "loglog_slope": slopes, "linear_fit": linear}


def _meets_targets(tasks: dict, cart: dict, loads: dict, linear: dict) -> dict:
    """Each target of :data:`TARGETS` and the engine's own goals, met or not."""
    sw, ba, ar = tasks["pendulum-swingup"], tasks["pendulum-balance"], tasks["arm-reach"]
    # the issue-6 targets are for the SLMPC as shipped (the compiled engine by default);
    # the OSQP engine's figures are reported beside them
    return {
        "pendulum-swingup_median_ms": sw["kernel"]["median_ms"] <= TARGETS["pendulum-swingup_median_ms"],
        "arm-reach_median_ms": ar["kernel"]["median_ms"] <= TARGETS["arm-reach_median_ms"],
        "p95_over_median": all(t["kernel"]["p95_ms"] <= 3 * t["kernel"]["median_ms"] for t in tasks.values()),
        "speedup_vs_ipopt": all(t["kernel_speedup_vs_ipopt"] >= 20 for t in tasks.values()),
        "speedup_vs_cvxpy_rebuild": all(t["kernel_speedup_vs_cvxpy_rebuild"] >= 200 for t in tasks.values()),
        "osqp_engine_pendulum-swingup_median_ms":
            sw["slmpc"]["median_ms"] <= TARGETS["pendulum-swingup_median_ms"],
        "osqp_engine_speedup_vs_ipopt": all(t["speedup_vs_ipopt"] >= 20 for t in tasks.values()),
        "kernel_pendulum_median_us": all(t["kernel"]["median_us"] <= 20 for t in (sw, ba)),
        "kernel_pendulum_p95_us": all(t["kernel"]["p95_us"] <= 80 for t in (sw, ba)),
        "kernel_arm-reach_median_us": ar["kernel"]["median_us"] <= 40,
        "kernel_cold_compile_s": loads.get("cold", {}).get("load_s", np.inf) <= 20,
        "kernel_step_linear_in_horizon": linear["kernel"]["max_relative_residual"] <= 0.25,
        "kernel_cached_load_s": loads.get("cached", {}).get("load_s", np.inf) <= 0.5,
        "cart_bound_violation_m": cart["kernel"]["bound_violation_m"] <= 1e-6,
        "cart_swung_up_as_often_as_ipopt": cart["kernel"]["swung_up"] >= cart["ipopt"]["swung_up"],
        "cart_kernel_speedup_vs_ipopt": cart["kernel_speedup_vs_ipopt"] >= 100,
        "cart_kernel_p95_over_median": cart["kernel"]["p95_over_median"] <= 5,
        "ekf_update_us": all(t["output_feedback"]["ekf_update_us"] <= TARGETS["ekf_update_us"]
                             for t in tasks.values()),
        "output_feedback_cost_ratio": all(t["output_feedback"]["cost_ratio"]
                                          <= TARGETS["output_feedback_cost_ratio"] for t in tasks.values()),
    }
