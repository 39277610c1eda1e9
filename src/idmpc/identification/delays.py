"""Input delays of a multivariable plant: estimated from a long FIR fit, applied by shifting.

A plant whose input j acts only after d_j samples (transport, a slow actuator, a sensor
that reports late) needs either d_j extra states or the delay itself. The delay of each
input–output pair is read from a least-squares FIR model of many lags: the first lag whose
coefficient is significant (|b̂_k| above z·σ(b̂_k) at the stated level, the standard errors
from the estimate's own covariance). A state-space model then takes each input's smallest
delay over the outputs by shifting that input (:func:`shift_inputs`).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.identification.arx_mimo import arx_mimo
from idmpc.identification.data import IOData

__all__ = ["estimate_delays", "shift_inputs"]


def estimate_delays(data: IOData, max_delay: int = 20, *, lags: int | None = None,
                    level: float = 0.999) -> np.ndarray:
    """Delays [samples] of every input–output pair from a long FIR least-squares fit.

    Parameters
    ----------
    data : IOData
        nu inputs, ny outputs (an input that is white or broadband reads best).
    max_delay : int
        Largest delay looked for.
    lags : int, optional
        FIR length beyond the largest delay (default max_delay + 20).
    level : float
        Confidence of the significance test of each coefficient (0.999: one false alarm in
        a thousand coefficients).

    Returns
    -------
    ndarray of int, shape (ny, nu)
        The first significant lag of each pair (0 is a direct feedthrough); ``max_delay + 1``
        where no coefficient up to ``max_delay`` is significant (no effect seen).
    """
    max_delay = _checks.integer(max_delay, "max_delay", minimum=0)
    lags = max_delay + 20 if lags is None else _checks.integer(lags, "lags", minimum=max_delay + 1)
    level = _checks.probability(level, "level")
    fir = arx_mimo(data, 0, lags + 1, 0)
    z = norm.ppf(0.5 + level / 2)
    out = np.full((data.ny, data.nu), max_delay + 1, dtype=int)
    pos = 0
    for i in range(data.ny):
        for j in range(data.nu):
            b = fir.b[i, j]
            sd = fir.std[pos:pos + b.size]
            hits = np.flatnonzero(np.abs(b[: max_delay + 1]) > z * sd[: max_delay + 1])
            if hits.size:
                out[i, j] = int(hits[0])
            pos += b.size
    return out


def shift_inputs(data: IOData, delays) -> IOData:
    """The record with input j delayed by ``delays[j]`` samples, so that a model without
    delays sees u_j(t − d_j); the first max d samples of each experiment are dropped.

    Parameters
    ----------
    data : IOData
    delays : array_like of int, shape (nu,)
        Per input, ≥ 0 (e.g. the column minima of :func:`estimate_delays`).

    Returns
    -------
    IOData
    """
    d = np.asarray(delays)
    if d.shape != (data.nu,) or not np.issubdtype(d.dtype, np.integer) or np.any(d < 0):
        raise DimensionError(f"delays must be {data.nu} whole numbers ≥ 0 (one per input), got {delays!r}",
                             field="delays")
    top = int(d.max(initial=0))
    parts = []
    for exp in data.experiments():
        N = len(exp)
        if N - top < 2:
            raise InputError(f"an experiment of {N} samples is too short for delays {d.tolist()}",
                             field="delays")
        U = np.column_stack([exp.U[top - d[j]:N - d[j], j] for j in range(data.nu)])
        parts.append(IOData(U if data.nu > 1 else U[:, 0], exp.y[top:], Ts=data.Ts,
                            input_name=data.input_name, output_name=data.output_name,
                            input_unit=data.input_unit, output_unit=data.output_unit,
                            t0=exp.t0 + top * data.Ts, source=data.source))
    return parts[0].merge(*parts[1:]) if len(parts) > 1 else parts[0]
