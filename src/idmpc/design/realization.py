"""Realizing a design as a signal, with a check against the design (THEORY §4)."""

from __future__ import annotations

import numpy as np

from idmpc.signals.generators import multisine
from idmpc.signals.realize import realize, realize_correlations

__all__ = ["realize_design"]


def realize_design(result, n: int, *, seed=None, period: int | None = None):
    """A signal of length ``n`` with the designed spectrum.

    Partial correlation: the maximum-entropy AR process (or Carathéodory–Fejér lines
    when singular); MA: the spectral factor on white noise; multisine: the lines
    with crest-factor-minimized phases over whole periods.
    """
    if result.family == "multisine":
        P = period or result.frequencies_period if hasattr(result, "frequencies_period") else period
        P = P or n
        keep = result.parameters > 1e-12 * max(result.parameters.max(), 1e-300)
        return multisine(n, result.frequencies[keep], np.maximum(result.parameters[keep], 0.0),
                         period=P)
    if result.family == "partial_correlation":
        return realize_correlations(np.asarray(result.parameters), n, seed=seed, tol=1e-7)
    return realize(result.spectrum, n, seed=seed)
