"""A designed spectrum made exactly a spectrum: the SDP's positivity holds to the solver's
tolerance only, so the reported and realized design is certified (or minimally lifted) here,
with the size of any projection noted."""

from __future__ import annotations

import numpy as np

from idmpc.design.families import FlatMultisine, MovingAverage, Multisine

__all__ = ["certify_positive"]


def certify_positive(family, c: np.ndarray, notes: list) -> np.ndarray:
    """The designed parameters made exactly a spectrum where the solver's tolerance left
    them slightly outside, each projection noted with its size.

    The SDP's positivity (KYP for the MA family, line powers ≥ 0 for the multisine) holds to
    the solver's tolerance: an MA spectrum may dip to −1e-9 and a line power to −1e-12. The
    MA spectrum's exact minimum (the grid's local minima polished by a bounded scalar
    search) is lifted to zero by raising R(0) by it (white noise of that power added); a
    negative line power is set to zero.

    Parameters
    ----------
    family : spectrum family
        The design's family.
    c : ndarray
        Its parameters at the solver's optimum.
    notes : list
        Where the projection is reported.

    Returns
    -------
    ndarray
        The certified parameters (a copy).
    """
    c = np.array(c, dtype=float)
    if isinstance(family, Multisine) and not isinstance(family, FlatMultisine) and np.any(c < 0):
        notes.append(f"line powers down to {c.min():.3g} (the solver's tolerance) set to 0")
        return np.maximum(c, 0.0)
    if not isinstance(family, MovingAverage) or c.size == 0:
        return c
    low = _ma_minimum(c)
    if low < 0:
        c[0] -= low * (1 + 1e-9)
        notes.append(f"the designed spectrum was nonnegative only to the solver's tolerance (minimum "
                     f"{low:.3g}, {abs(low) / max(abs(c[0]), 1e-300):.2g} of R(0)); R(0) raised by that much "
                     "(white noise of that power added) to make it exactly a spectrum")
    return c


def _ma_minimum(c: np.ndarray) -> float:
    """min over ω of Φ(ω) = c₀ + 2 Σ c_k cos kω: a grid, then each local minimum polished."""
    from scipy.optimize import minimize_scalar  # lazy: only MA designs need it

    k = np.arange(1, c.size)

    def phi(w):
        return float(c[0] + 2.0 * np.sum(c[1:] * np.cos(k * w)))

    grid = np.linspace(0.0, np.pi, 16 * c.size + 65)
    vals = c[0] + 2.0 * np.cos(np.outer(grid, k)) @ c[1:]
    best = float(vals.min())
    h = grid[1] - grid[0]
    for i in np.flatnonzero((vals <= np.roll(vals, 1)) & (vals <= np.roll(vals, -1))):
        r = minimize_scalar(phi, bounds=(max(grid[i] - h, 0.0), min(grid[i] + h, np.pi)), method="bounded",
                            options={"xatol": 1e-12})
        best = min(best, float(r.fun))
    return best
