"""The full-length references a segment design is compared with: the least-amplitude PRBS
(over clock periods) or Gaussian white noise whose exact information meets the same
requirement (:func:`least_reference_power`)."""

from __future__ import annotations

import numpy as np

from idmpc import _checks
from idmpc.design.problem import generalized_eig_max
from idmpc.identification.plant import plant_information
from idmpc.signals import prbs

__all__ = ["information_margin", "least_reference_power", "reference_signal"]


def information_margin(info, R) -> float:
    """Smallest generalized eigenvalue − 1 of the per-sample information I against the
    requirement R = ``ApplicationEllipsoid.required(N, λ₀)`` (≥ 0: the LMI I ⪰ R holds)."""
    if R is None or not np.any(R):
        return float("inf")
    s = generalized_eig_max(R, info)   # least s with s I ⪰ R
    return float(1.0 / s - 1.0) if s > 0 else float("inf")


def reference_signal(kind: str, N: int, m: int, *, hold: int = 1, seed=0) -> np.ndarray:
    """A unit-peak PRBS (``hold`` samples per bit) or a unit-variance Gaussian white sequence (N, m),
    independent per channel."""
    rng = _checks.rng(seed)
    if kind == "white":
        return rng.standard_normal((N, m))
    order = max(2, int(np.ceil(np.log2(np.ceil(N / hold) + 1))))
    return np.column_stack([prbs(N, order=min(order, 24), hold=hold,
                                 seed=int(rng.integers(1, 2**31))).values for _ in range(m)])


def least_reference_power(model, N: int, lambda0: float, required, *, kind: str = "prbs",
                          holds=(1,), seed=0, steps: int = 40, by: str = "excitation_power") -> dict:
    """The least applied input power of a full-length PRBS (or white noise) whose exact
    per-sample information meets I ⪰ ``required`` (= ``ApplicationEllipsoid.required(N, λ₀)``).

    For each clock period in ``holds``, a bisection on the amplitude a (the excitation a·w
    with w a unit PRBS or a unit-variance white sequence): the information is evaluated
    exactly on the N-sample experiment (the plant is nonlinear: it is not a² times one
    matrix). PRBS amplitudes stop at the input bound; white noise is not bounded.

    Parameters
    ----------
    model : PlantModel
        At θ₀.
    N : int
        Samples.
    lambda0 : float
        Noise variance.
    required : ndarray, shape (d, d)
        R of the application LMI (per-sample information units).
    kind : {"prbs", "white"}
    holds : sequence of int
        PRBS clock periods tried (the best is kept).
    seed : seed
        Of the sequences.
    steps : int
        Bisection steps (on log a).
    by : {"excitation_power", "input_power"}
        Which power picks the best clock period.

    Returns
    -------
    dict
        ``input_power`` (None when no amplitude within the bound suffices), ``excitation_power``,
        ``amplitude``, ``hold``, ``kind``.
    """
    plant = model.plant
    lower, upper = model.excitation_bounds      # of the deviation from the operating input
    bound = float(np.min(np.minimum(np.abs(lower), np.abs(upper))))
    best = {"kind": kind, "input_power": None, "excitation_power": None, "amplitude": None, "hold": None}
    for h in (holds if kind == "prbs" else (1,)):
        w = reference_signal(kind, N, plant.m, hold=h, seed=seed)

        def ok(a, w=w):
            u = a * w
            try:
                _, _, ua = model.simulate(u, jacobian=True)
                info = plant_information(model, u)
            except (ValueError, RuntimeError):
                return None, None          # the loop broke down: too large, not too small
            if not (np.all(np.isfinite(ua)) and np.all(np.isfinite(info))):
                return None, None          # (a stabilized loop driven out of its region)
            if kind == "prbs" and (np.any(ua < lower - 1e-12) or np.any(ua > upper + 1e-12)):
                return None, None          # leaves the bounds: too large
            return information_margin(info, required) >= 0, float(np.mean(np.sum(ua**2, axis=1)))

        hi = bound if kind == "prbs" and np.isfinite(bound) else 10.0 * bound if np.isfinite(bound) else 10.0
        hi = _least_amplitude(ok, hi, steps)
        if hi is None:
            continue
        _, p = ok(hi)
        cand = {"kind": kind, "input_power": p,
                "excitation_power": float(np.mean(np.sum((hi * w) ** 2, axis=1))),
                "amplitude": float(hi), "hold": int(h)}
        if best[by] is None or cand[by] < best[by]:
            best = cand
    return best


def _least_amplitude(ok, hi: float, steps: int) -> float | None:
    """The least amplitude a ≤ ``hi`` with ``ok(a)[0]`` true, by bisection on log a (None when
    even the largest admissible amplitude fails). ``ok(a)[0]`` is None where a is too large
    to judge (the input leaves its bounds, the loop is no longer finite): the largest a
    that can be judged is found first."""
    good, _ = ok(hi)
    if good is None:   # the feedback's reaction takes the input past its bound: the largest a inside
        lo_b, hi_b = 0.0, hi
        for _ in range(30):
            mid = 0.5 * (lo_b + hi_b)
            lo_b, hi_b = (mid, hi_b) if ok(mid)[0] is not None else (lo_b, mid)
        hi = lo_b
        good = ok(hi)[0] if hi > 0 else False
    if not good:
        return None
    lo = hi * 1e-4
    if ok(lo)[0]:
        hi = lo
    for _ in range(steps):
        mid = np.sqrt(lo * hi)
        if ok(mid)[0]:
            hi = mid
        else:
            lo = mid
        if hi / lo < 1 + 1e-4:
            break
    return hi
