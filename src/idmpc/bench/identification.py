"""``idmpc bench identification``: identification times, SISO beside MIMO, in one run.

N = 2000 samples each. SISO: least squares ARX(2, 2) and prediction error OE(2, 2).
MIMO (2 inputs, 2 outputs, order 4, 24 canonical parameters): the subspace method, the
prediction-error refinement from it, and least squares ARX(2, 2, 1); nfoursid's N4SID on
the same data when it is installed. The methods are interleaved repetition by repetition
(a noisy shared machine slows them alike) and reported as medians, with ratios.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
from scipy.linalg import solve_discrete_are

import idmpc
from idmpc.identification.data import IOData
from idmpc.models.innovations import InnovationsModel

__all__ = ["run"]

N = 2000


def _mimo_system(rng) -> InnovationsModel:
    """A random stable 2 × 2 order-4 innovations model with a Kalman-gain K."""
    poles = np.array([0.9, 0.7, 0.5, -0.4])
    V = rng.standard_normal((4, 4))
    A = V @ np.diag(poles) @ np.linalg.inv(V)
    B, C = rng.standard_normal((4, 2)), rng.standard_normal((2, 4))
    P = solve_discrete_are(A.T, C.T, 0.2 * np.eye(4), np.eye(2))
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + np.eye(2))
    return InnovationsModel(A, B, C, np.zeros((2, 2)), K=K)


def _cases(seed: int):
    rng = np.random.default_rng(seed)
    siso_true = idmpc.output_error([0.5, 0.3], [-1.2, 0.5])
    u = rng.standard_normal(N)
    siso = IOData(u, siso_true.simulate(u, 0.3 * rng.standard_normal(N)))
    true = _mimo_system(rng)
    U = rng.standard_normal((N, 2))
    mimo = IOData(U, true.simulate(U, 0.5 * rng.standard_normal((N, 2))))
    sub = idmpc.n4sid(mimo, order=4)
    start, _ = idmpc.canonical_form(sub.model)
    cases = {
        "siso_arx_least_squares": lambda: idmpc.least_squares(idmpc.arx([0.0, 0.0], [0.0, 0.0]), siso),
        "siso_oe_pem": lambda: idmpc.pem(idmpc.output_error([0.1, 0.1], [-1.0, 0.3]), siso),
        "mimo_n4sid": lambda: idmpc.n4sid(mimo, order=4),
        "mimo_pem_ss": lambda: idmpc.pem_ss(start, mimo, x0="zero"),
        "mimo_arx_least_squares": lambda: idmpc.arx_mimo(mimo, 2, 2, 1),
    }
    try:
        import pandas as pd
        from nfoursid.nfoursid import NFourSID
    except ImportError:
        return cases, None
    frame = pd.DataFrame({"u1": U[:, 0], "u2": U[:, 1], "y1": mimo.Y[:, 0], "y2": mimo.Y[:, 1]})

    def other():
        n4 = NFourSID(frame, output_columns=["y1", "y2"], input_columns=["u1", "u2"], num_block_rows=10)
        n4.subspace_identification()
        return n4.system_identification(rank=4)

    cases["nfoursid_n4sid"] = other
    return cases, "nfoursid"


def run(*, repeats: int = 5, seed: int = 0) -> dict:
    """Time each identification ``repeats`` times, interleaved.

    Parameters
    ----------
    repeats : int
        Repetitions of each method.
    seed : int
        Of the simulated data.

    Returns
    -------
    dict
        Per method the median and min wall time [s]; ratios against idmpc's N4SID.
    """
    cases, other = _cases(seed)
    for f in cases.values():     # warm: imports, first-call allocations
        f()
    times = {k: [] for k in cases}
    t_start = time.perf_counter()
    for _ in range(repeats):
        for name, f in cases.items():
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    ratios = {f"{k}_over_mimo_n4sid": med[k] / med["mimo_n4sid"] for k in med if k != "mimo_n4sid"}
    return {"benchmark": "identification",
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "cpus": os.cpu_count()},
            "note": f"N = {N}; MIMO: 2 inputs, 2 outputs, order 4; medians of {repeats} interleaved runs"
                    + ("" if other else "; nfoursid not installed, so not compared"),
            "seconds_median": med, "seconds_min": {k: float(np.min(v)) for k, v in times.items()},
            "ratios": ratios, "total_seconds": time.perf_counter() - t_start}
