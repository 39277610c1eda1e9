"""``idmpc bench scaling``: one 10⁴-run validation, serial, 2 local processes, 2 Dask workers.

Reports wall time, speed-up, parallel efficiency (speed-up / workers) and the per-task
overhead ((parallel time × workers − serial time) / tasks), and checks that the three
backends give identical numbers.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from idmpc.scenario import load_scenario
from idmpc.studies.design import design_experiment

__all__ = ["run"]


def _validate(jobs, runs):
    sc = load_scenario("fir-mpc-unconstrained", overrides={"design.application_set": "ellipsoid"})
    t0 = time.perf_counter()
    r = design_experiment(sc, runs=runs, jobs=jobs)
    return time.perf_counter() - t0 - r.timing["hessian_seconds"] - r.timing["design_seconds"], r


def run(*, runs: int = 10_000, workers: int = 2) -> dict:
    from dask.distributed import Client, LocalCluster

    results = {}
    t_serial, r_serial = _validate(1, runs)
    t_procs, r_procs = _validate(workers, runs)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    try:
        t_dask, r_dask = _validate(client, runs)
    finally:
        client.close()
        cluster.close()
    tasks = -(-runs // 25)
    for name, t in (("serial", t_serial), ("joblib_processes", t_procs), ("dask_local_cluster", t_dask)):
        n = 1 if name == "serial" else workers
        results[name] = {"seconds": t, "speedup": t_serial / t, "efficiency": t_serial / t / n,
                         "overhead_ms_per_task": (t * n - t_serial) / tasks * 1e3 if n > 1 else 0.0}
    same = all(np.array_equal(r.validation.estimates, r_serial.validation.estimates)
               for r in (r_procs, r_dask))
    return {"benchmark": "scaling", "runs": runs, "tasks": tasks, "runs_per_task": 25,
            "workers": workers, "backends": results, "identical_results": bool(same),
            "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                        "platform": platform.platform()},
            "note": "validation of fir-mpc-unconstrained (designed + white input per run); "
                    "times exclude the Hessian and the SDP, which are serial"}
