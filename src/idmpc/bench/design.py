"""``idmpc bench design``: solve times of the design SDP for d = 2…8 and M = 10…80."""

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
    return {"benchmark": "design",
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "cpus": os.cpu_count()},
            "note": "wall time of design_input (affine maps + SDP + result), median of repeats",
            "rows": rows, "total_seconds": time.perf_counter() - t_start}
