"""Spectrum and correlation estimates, for checking signals and designs."""

from __future__ import annotations

import numpy as np
from scipy import signal as sps

from idmpc import _checks
from idmpc.errors import InputError

__all__ = ["cross_correlation", "sample_correlation", "welch_spectrum"]


def sample_correlation(x, maxlag: int, *, periodic: bool = False) -> np.ndarray:
    """R̂(k) = (1/N) Σ_t x(t) x(t−k), k = 0 … maxlag (biased; circular if ``periodic``).

    Parameters
    ----------
    x : array_like, shape (N,)
    maxlag : int
        The largest lag k.
    periodic : bool
        Circular correlation (for one period of a periodic signal).

    Returns
    -------
    ndarray, shape (maxlag + 1,)

    Examples
    --------
    >>> idmpc.sample_correlation([1.0, -1.0, 1.0, -1.0], 1)
    array([ 1.  , -0.75])
    """
    x = _checks.vector(x, "x", min_length=1)
    maxlag = _checks.integer(maxlag, "maxlag", minimum=0)
    N = x.shape[0]
    if maxlag >= N:
        raise InputError(f"maxlag must be < len(x) = {N}, got {maxlag}")
    if periodic:
        return np.array([x @ np.roll(x, k) for k in range(maxlag + 1)]) / N
    return np.array([x[k:] @ x[: N - k] for k in range(maxlag + 1)]) / N


def cross_correlation(x, y, maxlag: int) -> np.ndarray:
    """R̂_xy(k) = (1/N) Σ_t x(t) y(t−k), k = −maxlag … maxlag, shape (2·maxlag + 1,).

    Parameters
    ----------
    x, y : array_like, shape (N,)
        The two signals.
    maxlag : int
        The largest lag.

    Returns
    -------
    ndarray, shape (2·maxlag + 1,)
        R̂_xy(−maxlag), …, R̂_xy(maxlag).
    """
    x = _checks.vector(x, "x", min_length=1)
    y = _checks.vector(y, "y", length=x.shape[0])
    N = x.shape[0]
    out = []
    for k in range(-maxlag, maxlag + 1):
        out.append(x[k:] @ y[: N - k] if k >= 0 else x[: N + k] @ y[-k:])
    return np.array(out) / N


def welch_spectrum(x, *, nperseg: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Welch estimate of Φ(ω) in idmpc's convention (white noise σ² ↦ Φ = σ²).

    Parameters
    ----------
    x : array_like, shape (N,)
    nperseg : int
        Segment length of Welch's average.

    Returns
    -------
    omega : ndarray, shape (nperseg//2 + 1,)
        Frequencies in [0, π] rad/sample.
    phi : ndarray
        Φ̂(ω).
    """
    x = _checks.vector(x, "x", min_length=2)
    nperseg = min(_checks.integer(nperseg, "nperseg", minimum=2), x.shape[0])
    # scipy's one-sided density with fs = 2π integrates over [0, π] to the
    # variance, i.e. it equals Φ(ω)/π; the two-sided Φ is π times it.
    f, pxx = sps.welch(x, fs=2 * np.pi, nperseg=nperseg, detrend=False, scaling="density")
    phi = np.pi * pxx
    phi[0] *= 2.0
    if nperseg % 2 == 0:
        phi[-1] *= 2.0
    return f, phi
