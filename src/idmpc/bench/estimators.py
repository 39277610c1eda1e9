"""``idmpc bench estimators``: output feedback through the EKF and the unscented filter,
against the whole state measured, over many noise seeds.

Plants and what is measured: the reaction-wheel pendulum's swing-up and the arm's reach from
their encoder angles (σ = 1e-3 rad), and the exothermic reactor (Seborg's CSTR, open-loop
unstable at 350 K, stiff near runaway) from its temperature alone (σ = 0.5 K) or from its
concentration alone (σ = 0.02 mol/L), started 0.1 mol/L away from its estimate; on the
reactor the EKF also predicts by the exact ZOH of its linearization (compiled), and both
filters by CVODES' adaptive implicit steps. Per plant and
estimator: the runs that failed (the filter diverged, or the MPC could not go on), the
closed-loop cost's median and worst ratio to the run that measures the whole state exactly,
and the median update time.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from idmpc.nmpc.engines import make_controller
from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.nmpc.settings import NMPCSettings
from idmpc.nmpc.unscented import UnscentedKalmanFilter
from idmpc.plants.builtin import exothermic_cstr
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.sim.nonlinear import simulate_mpc
from idmpc.studies.mpc import build_controller

__all__ = ["cases", "run"]

REACTOR = {"Ts": 0.05, "horizon": 20, "state_weight": [10.0, 1.0], "input_weight": [0.01],
           "target": [0.5, 350.0]}


def cases():
    """{name: (plant, controller, x0, x0_estimate, steps, measured, σ, substeps)}."""
    out = {}
    for name, measured in (("pendulum-swingup", ("theta_p", "theta_r")), ("arm-reach", ("theta1", "theta2"))):
        sc = load_mpc_scenario(name)
        plant, ctrl = build_controller(sc, "slmpc", "kernel")
        x0 = np.asarray(sc.task.x0, float)
        steps = round(sc.task.duration / sc.mpc.settings.Ts)
        out[name] = (plant, ctrl, x0, x0, steps, measured, 1e-3, sc.mpc.settings.substeps)
    plant = exothermic_cstr()
    ctrl = make_controller(plant, NMPCSettings(**REACTOR), "kernel")
    start, prior = np.array([0.6, 345.0]), np.array([0.5, 345.0])
    out["exothermic-cstr"] = (plant, ctrl, start, prior, 100, ("T",), 0.5, 2)
    # through the concentration only: the temperature seen through the Arrhenius rate
    out["exothermic-cstr-from-Ca"] = (plant, ctrl, start, prior, 100, ("Ca",), 0.02, 2)
    return out


def _estimators(plant, Ts, measured, sigma, substeps, stiff: bool) -> dict:
    est = {"ekf": lambda: ExtendedKalmanFilter(plant, Ts, measured, sigma, substeps=substeps),
           "ukf": lambda: UnscentedKalmanFilter(plant, Ts, measured, sigma, substeps=substeps)}
    if stiff:
        est["ekf-zoh"] = lambda: ExtendedKalmanFilter(plant, Ts, measured, sigma, integrator="zoh")
        est["ekf-cvodes"] = lambda: ExtendedKalmanFilter(plant, Ts, measured, sigma, integrator="cvodes")
        est["ukf-cvodes"] = lambda: UnscentedKalmanFilter(plant, Ts, measured, sigma, integrator="cvodes")
    return est


def run(*, seeds: int = 50) -> dict:
    """Failures, cost ratios and update times per plant and estimator.

    Parameters
    ----------
    seeds : int
        Noise seeds per plant and estimator.

    Returns
    -------
    dict
    """
    t_start, rows = time.perf_counter(), {}
    for name, (plant, ctrl, x0, x0_est, steps, measured, sigma, substeps) in cases().items():
        Ts = ctrl.settings.Ts
        full = simulate_mpc(plant, ctrl, x0, steps).closed_loop_cost       # the whole state, exactly
        rows[name] = {"measured": list(measured), "sigma": sigma, "steps": steps, "full_state_cost": full}
        filters = _estimators(plant, Ts, measured, sigma, substeps, stiff=name.startswith("exothermic"))
        for kind, make in filters.items():
            failed, ratios, update = [], [], []
            for s in range(seeds):
                r = simulate_mpc(plant, ctrl, x0, steps, seed=s, estimator=make(), x0_estimate=x0_est,
                                 on_failure="return")
                if r.error is not None:
                    failed.append({"seed": s, "status": str(r.status), "reason": str(r.reason)[:160]})
                    continue
                ratios.append(r.closed_loop_cost / full)
                update.append(np.median(r.estimate_seconds))
            rows[name][kind] = {"failed": len(failed), "runs": seeds, "failures": failed[:5],
                                "cost_ratio_median": float(np.median(ratios)) if ratios else None,
                                "cost_ratio_max": float(np.max(ratios)) if ratios else None,
                                "update_us_median": float(np.median(update) * 1e6) if update else None}
    return {"benchmark": "estimators",
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "cpus": os.cpu_count()},
            "note": "cost ratio: output feedback over the whole state measured exactly",
            "results": rows, "total_seconds": time.perf_counter() - t_start}
