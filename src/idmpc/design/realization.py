"""Realizing a design as a signal (THEORY §4, last column of the table)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from idmpc.errors import InputError
from idmpc.signals.generators import multisine
from idmpc.signals.realize import realize, realize_correlations
from idmpc.spectra import MovingAverageSpectrum

__all__ = ["load_design_spectrum", "realize_design", "realize_parameters"]


def _periodic_lines(spectrum, n: int):
    """Lines 2πk/n with powers from Φ sampled on the n-point DFT grid.

    Their periodic correlation is Σ_j R(τ + jn), i.e. exactly R(τ) for an MA
    spectrum of order < n/2 (and R(τ) up to aliasing for an AR one).
    """
    k = np.arange(n // 2 + 1)
    w = 2.0 * np.pi * k / n
    phi = np.maximum(spectrum.density(w), 0.0)
    a = 2.0 * phi / n
    a[0] = phi[0] / n
    if n % 2 == 0:
        a[-1] = phi[-1] / n
    return w, a


def realize_parameters(family: str, parameters, n: int, *, frequencies=None, seed=None,
                       period: int | None = None, method: str = "filter"):
    """A signal of length ``n`` from a design's family and parameters.

    ``method="filter"`` (THEORY §4): partial correlation → the maximum-entropy AR
    process (Carathéodory–Fejér lines when the Toeplitz matrix is singular);
    moving average → the spectral factor on white noise. ``method="periodic"``:
    a multisine on the n-point DFT grid whose periodic correlations equal the
    design's (exactly for MA, up to negligible aliasing for the AR extension), so
    the record's power and correlations are the design's, not a random draw of
    them. Multisine designs are always periodic (``period``, default n).
    """
    c = np.asarray(parameters, dtype=float)
    if method not in ("filter", "periodic"):
        raise InputError(f"method must be 'filter' or 'periodic', got {method!r}")
    if family == "multisine":
        w = np.asarray(frequencies, dtype=float)
        keep = c > 1e-12 * max(c.max(), 1e-300)
        return multisine(n, w[keep], np.maximum(c[keep], 0.0), period=period or n)
    if family not in ("partial_correlation", "moving_average"):
        raise InputError(f"unknown design family {family!r}")
    if method == "filter":
        if family == "partial_correlation":
            return realize_correlations(c, n, seed=seed, tol=1e-7)
        c = c.copy()
        c[0] = max(c[0], 0.0)
        return realize(MovingAverageSpectrum(c), n, seed=seed)
    from idmpc.signals.realize import caratheodory_fejer, max_entropy_spectrum

    if family == "moving_average":
        c = c.copy()
        c[0] = max(c[0], 0.0)
        spectrum = MovingAverageSpectrum(c)
    else:
        T = np.array([[c[abs(i - j)] for j in range(c.size)] for i in range(c.size)])
        vals = np.linalg.eigvalsh(T)
        # an SDP optimum on the boundary of the Toeplitz cone is singular only to the
        # solver's accuracy: treat eigenvalues below 1e-6 relative as zero
        if c.size > 1 and vals[0] <= 1e-6 * vals[-1]:
            lines = caratheodory_fejer(c, tol=1e-6)
            kf = lines.frequencies * n / (2 * np.pi)
            if np.max(np.abs(kf - np.rint(kf))) < 1e-6:  # on the grid (a DC level, say)
                return multisine(n, lines.frequencies, lines.powers, period=n)
            return realize_correlations(c, n, seed=seed, tol=1e-7)
        spectrum = max_entropy_spectrum(c)
    w, a = _periodic_lines(spectrum, n)
    if abs(a.sum() / c[0] - 1.0) > 1e-3:
        # a spectrum too peaked for an n-point grid (a pole next to the unit circle):
        # its samples do not integrate to the power; use the random realization
        return realize(spectrum, n, seed=seed) if family == "moving_average" else \
            realize_correlations(c, n, seed=seed, tol=1e-6)
    keep = a > 1e-14 * a.max()
    return multisine(n, w[keep], a[keep], period=n)


def realize_design(result, n: int, *, seed=None, period: int | None = None, method: str = "filter"):
    """A signal of length ``n`` with the spectrum of a :class:`DesignResult`."""
    return realize_parameters(result.family, result.parameters, n, frequencies=result.frequencies,
                              seed=seed, period=period, method=method)


def load_design_spectrum(path) -> dict:
    """Read ``family``, ``parameters`` and ``frequencies`` from a design JSON file.

    Accepts a file whose top level is a design summary or one with a ``design`` entry
    (``idmpc design``'s result.json).
    """
    data = json.loads(Path(path).read_text())
    d = data.get("design", data)
    missing = [k for k in ("family", "parameters") if k not in d]
    if missing:
        raise InputError(f"{path}: no design found (missing {missing}); expected a result.json "
                         "written by idmpc design")
    return {"family": d["family"], "parameters": d["parameters"],
            "frequencies": d.get("frequencies"), "period": d.get("period")}
