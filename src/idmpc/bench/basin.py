"""``idmpc bench basin``: how far off a prior may be, output error against multiple shooting.

The rig: the reaction-wheel pendulum measured by its two encoders only (angles, noise 1e-3
rad), started away from rest (θp = 0.4 rad, θ̇p = −1 rad/s, wheel at 20 rad/s) under a
zero-mean multisine of 500 samples at 50 Hz; θ = (J, J_r, k) and the whole initial state are
estimated. The global minimum is the fit from the truth. From ``starts`` random priors drawn
uniformly within ±30 % and ±50 % of each parameter (the same priors for both criteria), each
criterion's single-start fit either reaches it (loss within 1e-6 of it) or stops in another
minimum. Reported: the fraction reached with its binomial standard error, and the median
wall time per start.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time

import numpy as np

from idmpc.errors import IdmpcError
from idmpc.identification.plant import PlantModel
from idmpc.identification.plant_fit import identify_plant
from idmpc.plants.builtin import reaction_wheel_pendulum
from idmpc.signals.generators import multisine

__all__ = ["encoder_record", "run"]

CRITERIA = ("output-error", "multiple-shooting")
SPREADS = (0.3, 0.5)


def encoder_record(seed: int = 0, N: int = 500):
    """(the true structure, u (N, 1), y (N, 2)): the pendulum's encoder record of the module
    docstring."""
    truth = PlantModel(reaction_wheel_pendulum(), ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r"),
                       x0=(0.4, -1.0, 0.5, 20.0))
    w = 2 * np.pi * np.arange(3, 40, 4) / N
    u = multisine(N, w, np.full(w.size, 0.25 / w.size), period=N).values
    rng = np.random.default_rng(seed)
    return truth, u, truth.simulate(u) + 1e-3 * rng.standard_normal((N, 2))


def run(*, starts: int = 20, seed: int = 0) -> dict:
    """Fractions of random priors that reach the global minimum, per criterion and spread.

    Parameters
    ----------
    starts : int
        Random priors per spread.
    seed : int
        Of the record's noise and of the priors.

    Returns
    -------
    dict
    """
    truth, u, y = encoder_record(seed)
    best = identify_plant(truth, u, y, n_starts=0, x0="estimate", criterion="output-error")
    prior = dataclasses.replace(truth, x0=None)        # the start knows nothing of x(0)
    rows, t_start = {}, time.perf_counter()
    for spread in SPREADS:
        rng = np.random.default_rng([seed, int(100 * spread)])
        thetas = truth.theta * (1 + spread * rng.uniform(-1, 1, (starts, truth.n_params)))
        for criterion in CRITERIA:
            reached, seconds = 0, []
            for th in thetas:
                t0 = time.perf_counter()
                try:
                    est = identify_plant(prior.with_theta(th), u, y, n_starts=0, x0="estimate",
                                         criterion=criterion)
                    reached += abs(est.loss - best.loss) <= 1e-6 * best.loss
                except IdmpcError:
                    pass                                    # a start that fails reaches nothing
                seconds.append(time.perf_counter() - t0)
            p = reached / starts
            rows[f"{criterion} ±{round(100 * spread)}%"] = {
                "reached": reached, "starts": starts, "fraction": p,
                "standard_error": float(np.sqrt(p * (1 - p) / starts)),
                "seconds_per_start_median": float(np.median(seconds))}
    return {"benchmark": "basin",
            "machine": {"python": platform.python_version(), "platform": platform.platform(),
                        "cpus": os.cpu_count()},
            "note": "reaction-wheel pendulum from its encoders, started away from rest, θ = (J, Jr, k) "
                    "and x(0) estimated; N = 500; a start reaches the global minimum when its loss is "
                    "within 1e-6",
            "global_minimum": {"loss": best.loss, "theta": best.theta, "theta_true": truth.theta},
            "results": rows, "total_seconds": time.perf_counter() - t_start}
