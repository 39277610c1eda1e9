"""The :class:`Signal` value: samples plus the exact power and spectrum they were made with."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Signal"]


@dataclass(frozen=True, eq=False)
class Signal:
    """An input signal and what it is known to be.

    Attributes
    ----------
    values : ndarray, shape (N,)
        The samples.
    kind : str
        Generator name ("white", "prbs", "rbs", "multisine", "realized-ma", …).
    power : float
        The exact power of the generating process (random signals) or of one
        period (periodic signals); the sample power of ``values`` equals it
        exactly for periodic signals over whole periods, within sampling error
        otherwise.
    spectrum : MovingAverageSpectrum, AutoregressiveSpectrum or LineSpectrum
        The exact (expected) spectrum, Φ(ω) = Σ R(k) e^{−ikω}.
    period : int or None
        Period in samples for periodic signals.
    seed : int or None
        The seed that produced the random parts (None for deterministic ones).
    info : dict
        Generator details (order of the PRBS, crest factor, filter taps, …).
    """

    values: np.ndarray
    kind: str
    power: float
    spectrum: object
    period: int | None = None
    seed: int | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        v = np.array(self.values, dtype=float)
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.values, dtype=dtype)

    @property
    def sample_power(self) -> float:
        """(1/N) Σ u(t)², the power of the samples."""
        return float(np.mean(self.values**2))

    @property
    def crest_factor(self) -> float:
        """max |u| / rms(u) of the samples."""
        return float(np.max(np.abs(self.values)) / np.sqrt(self.sample_power))
