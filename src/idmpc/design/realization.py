"""Realizing a design as a signal (THEORY §4, last column of the table)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from idmpc.signals.generators import multisine
from idmpc.signals.realize import realize, realize_correlations
from idmpc.spectra import MovingAverageSpectrum

__all__ = ["load_design_spectrum", "realize_design", "realize_parameters"]


def realize_parameters(family: str, parameters, n: int, *, frequencies=None, seed=None,
                       period: int | None = None):
    """A signal of length ``n`` from a design's family and parameters.

    Partial correlation: the maximum-entropy AR process (Carathéodory–Fejér lines
    when the Toeplitz matrix is singular); moving average: the spectral factor on
    white noise; multisine: the lines with crest-factor-minimized phases, periodic
    with ``period`` (default n) so its power and lines are exact over whole periods.
    """
    c = np.asarray(parameters, dtype=float)
    if family == "multisine":
        w = np.asarray(frequencies, dtype=float)
        keep = c > 1e-12 * max(c.max(), 1e-300)
        return multisine(n, w[keep], np.maximum(c[keep], 0.0), period=period or n)
    if family == "partial_correlation":
        return realize_correlations(c, n, seed=seed, tol=1e-7)
    if family == "moving_average":
        c = c.copy()
        c[0] = max(c[0], 0.0)
        return realize(MovingAverageSpectrum(c), n, seed=seed)
    raise ValueError(f"unknown design family {family!r}")


def realize_design(result, n: int, *, seed=None, period: int | None = None):
    """A signal of length ``n`` with the spectrum of a :class:`DesignResult`."""
    return realize_parameters(result.family, result.parameters, n, frequencies=result.frequencies,
                              seed=seed, period=period)


def load_design_spectrum(path) -> dict:
    """Read ``family``, ``parameters`` and ``frequencies`` from a design JSON file.

    Accepts a file whose top level is a design summary or one with a ``design`` entry
    (``idmpc design``'s result.json).
    """
    data = json.loads(Path(path).read_text())
    d = data.get("design", data)
    missing = [k for k in ("family", "parameters") if k not in d]
    if missing:
        raise ValueError(f"{path}: no design found (missing {missing}); expected a result.json "
                         "written by idmpc design")
    return {"family": d["family"], "parameters": d["parameters"],
            "frequencies": d.get("frequencies"), "period": d.get("period")}
