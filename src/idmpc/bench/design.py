"""``idmpc bench design``: solve times of the design SDP for d = 2…8 and M = 10…80, and the
two-input design of the quadruple tank end to end (MA(20) matrix spectrum, 1000 Monte Carlo
runs on 2 workers)."""

from __future__ import annotations

import os
import platform
import time

import numpy as np

import idmpc
from idmpc.design import (
    ApplicationEllipsoid,
    Experiment,
    MovingAverage,
    Multisine,
    PartialCorrelation,
    design_input,
)
from idmpc.design.mimo_ma import design_mimo_ma
from idmpc.scenario import load_scenario
from idmpc.studies.mimo_design import design_mimo_experiment

__all__ = ["run"]


def run(*, repeats: int = 3, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    rows = []
    t_start = time.perf_counter()
    for d in (2, 4, 6, 8):
        # an ARX model with na = 1 and nb = d − 1 (d parameters), and a random PSD V''
        b = rng.uniform(0.2, 1.0, d - 1)
        model = idmpc.arx([-0.6], b)
        A = rng.standard_normal((d, d))
        H = A @ A.T / d + 0.1 * np.eye(d)
        exp = Experiment(500, 0.1)
        for fam in [MovingAverage(M) for M in (10, 20, 40, 80)] + [Multisine.grid(128)]:
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                res = design_input(model, exp, fam, [ApplicationEllipsoid(H, 100.0)],
                                   white_reference=False)
                times.append(time.perf_counter() - t0)
            rows.append({"d": d, "family": fam.name, "order": fam.order,
                         "seconds_median": float(np.median(times)), "seconds_min": float(np.min(times)),
                         "solver": res.solver, "status": res.status, "input_power": res.input_power})
        fir = idmpc.fir(b[: d] if d - 1 >= d else np.concatenate([b, [0.3]]))
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = design_input(fir, exp, PartialCorrelation(d), [ApplicationEllipsoid(H, 100.0)],
                               white_reference=False)
            times.append(time.perf_counter() - t0)
        rows.append({"d": d, "family": "partial_correlation (FIR)", "order": d,
                     "seconds_median": float(np.median(times)), "seconds_min": float(np.min(times)),
                     "solver": res.solver, "status": res.status, "input_power": res.input_power})
    mimo = _mimo(repeats)
    return {"benchmark": "design",
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "cpus": os.cpu_count()},
            "note": "wall time of design_input (affine maps + SDP + result), median of repeats",
            "rows": rows, "mimo": mimo, "total_seconds": time.perf_counter() - t_start}


def _mimo(repeats: int, runs: int = 1000, jobs: int = 2) -> dict:
    """quadtank-nmp-mpc: the nu = 2 MA(20) SDP alone (median of repeats), then the whole study
    (V''_app, both designs, the calibrated realization and ``runs`` Monte Carlo
    identifications of the design; white noise and the power searches left out) on ``jobs``
    workers."""
    sc = load_scenario("quadtank-nmp-mpc", overrides={"validation.power_runs": 0,
                                                      "validation.white": False})
    t0 = time.perf_counter()
    res = design_mimo_experiment(sc, runs=runs, jobs=jobs)
    total = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        design_mimo_ma(res.structure, sc.experiment.N, sc.design.order, res.requirement,
                       noise_covariance=res.noise_covariance)
        times.append(time.perf_counter() - t0)
    v = res.validation
    return {"scenario": sc.name, "inputs": 2, "order": sc.design.order, "runs": runs, "jobs": jobs,
            "sdp_seconds_median": float(np.median(times)), "study_seconds": total,
            "stages": res.timing, "fraction_app_ok": v.fraction_app_ok,
            "stderr": v.stderr["fraction_app_ok"], "total_power": res.signal.total_power}
