"""Excitation for several inputs at once, with channels that do not mask each other.

An experiment on a multivariable plant needs input channels whose effects can be told
apart: uncorrelated at the lags the plant's memory spans.

* ``independent``: white noise or random binary signals from independent seeds (spawned
  from one seed) — uncorrelated in expectation, correlated by chance (≈ 1/√N) in a record;
* PRBS ``shifted``: one maximum-length sequence delayed by P/m per channel — its periodic
  cross-correlation is −a²/P except at the shift, so channels are uncorrelated for lags
  below P/m;
* PRBS ``hadamard``: the sequence repeated over h periods (h a power of two ≥ m), period k
  of channel j multiplied by the Hadamard entry H[j, k] — over whole blocks every
  cross-correlation sum is exactly zero;
* multisine ``zippered``: the lines of one period dealt out to the channels in turn (line
  k to channel k mod m), so the cross-spectra are exactly zero and each channel's power
  is its own lines'.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import hadamard

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.signals.generators import multisine, prbs, random_binary, white_noise

__all__ = ["COMBINATIONS", "MultiSignal", "multichannel_signal"]

#: signal kind → how its channels are made distinct (the first is the default).
COMBINATIONS = {"white": ("independent",), "rbs": ("independent",), "prbs": ("shifted", "hadamard"),
                "multisine": ("zippered",)}


@dataclass(frozen=True, eq=False)
class MultiSignal:
    """Input samples for m channels.

    Attributes
    ----------
    values : ndarray, shape (N, m)
    kind : str
        Generator ("prbs", "multisine", …).
    combination : str
        How the channels were made distinct (see the module docstring).
    powers : ndarray, shape (m,)
        Each channel's power (exact for periodic signals over whole periods).
    period : int or None
        Period in samples of the whole multichannel pattern.
    seed : int or None
    info : dict
    """

    values: np.ndarray
    kind: str
    combination: str
    powers: np.ndarray
    period: int | None = None
    seed: int | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        v = np.array(self.values, dtype=float)
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return int(self.values.shape[0])

    @property
    def channels(self) -> int:
        """m, the number of channels."""
        return int(self.values.shape[1])

    def cross_correlation(self, maxlag: int) -> np.ndarray:
        """Sample correlations R_ij(τ) = (1/N) Σ u_i(t) u_j(t − τ), τ = 0 … maxlag.

        Parameters
        ----------
        maxlag : int

        Returns
        -------
        ndarray, shape (maxlag + 1, m, m)
        """
        maxlag = _checks.integer(maxlag, "maxlag", minimum=0)
        U, N = self.values, len(self)
        return np.array([U[tau:].T @ U[:N - tau] / N for tau in range(maxlag + 1)])


def multichannel_signal(kind: str, n: int, channels: int, *, power: float = 1.0, combination=None,
                        hold: int = 1, band=(0.0, 1.0), period: int | None = None, seed=None) -> MultiSignal:
    """An excitation for ``channels`` inputs.

    Parameters
    ----------
    kind : {"white", "rbs", "prbs", "multisine"}
    n : int
        Samples.
    channels : int
        m ≥ 1.
    power : float
        Power of each channel.
    combination : str, optional
        See :data:`COMBINATIONS` (default: the kind's first).
    hold : int
        PRBS samples per bit.
    band : (float, float)
        RBS and multisine band, fractions of the Nyquist frequency.
    period : int, optional
        Multisine period (default n).
    seed : int, optional
        One seed for every channel (independent kinds spawn one per channel from it).

    Returns
    -------
    MultiSignal
    """
    if kind not in COMBINATIONS:
        raise InputError(f"kind must be one of {sorted(COMBINATIONS)}, got {kind!r}", field="kind")
    n = _checks.integer(n, "n", minimum=1)
    m = _checks.integer(channels, "channels", minimum=1)
    power = _checks.positive(power, "power")
    how = COMBINATIONS[kind][0] if combination is None else combination
    if how not in COMBINATIONS[kind]:
        raise InputError(f"{kind} channels combine as {' or '.join(COMBINATIONS[kind])}, not {how!r}",
                         field="combination")
    if how == "independent":
        seeds = np.random.SeedSequence(seed).spawn(m)
        cols = [white_noise(n, power, seed=s).values if kind == "white" else
                random_binary(n, band=band, amplitude=np.sqrt(power), seed=s).values for s in seeds]
        return MultiSignal(np.column_stack(cols), kind, how, np.full(m, power), None, seed)
    if kind == "prbs":
        return _prbs(n, m, np.sqrt(power), hold, how, seed)
    return _zippered(n, m, power, band, period)


def _prbs(n: int, m: int, amp: float, hold: int, how: str, seed) -> MultiSignal:
    if how == "shifted":
        # the longest period the record holds whole (its cross-correlations are exact)
        order = max(2, int(np.floor(np.log2(max(n // hold, 3) + 1))))
        base = prbs((2**order - 1) * hold, order=order, amplitude=amp, hold=hold, seed=seed)
        P = base.period                                  # samples of one period (bits × hold)
        one = base.values
        shift = (P // hold // m) * hold                  # whole bits
        if shift < hold:
            raise InputError(f"a PRBS of {P // hold} bits cannot be shifted into {m} channels; lengthen "
                             "it", field="channels")
        cols = [np.resize(np.roll(one, j * shift), n) for j in range(m)]
        return MultiSignal(np.column_stack(cols), "prbs", how, np.full(m, amp**2), P, seed,
                           {"order": base.info["order"], "shift": shift, "hold": hold})
    h = 1 << (m - 1).bit_length()                        # blocks: a power of two ≥ m
    bits = n // (h * hold)                               # bits a block may hold
    if bits < 3:
        raise InputError(f"a Hadamard PRBS for {m} channels needs {h} whole periods of at least 3 bits "
                         f"× hold {hold}; n = {n} is too short: lengthen it or lower hold", field="n")
    order = int(np.floor(np.log2(bits + 1)))             # the longest period that fits h times
    base = prbs((2**order - 1) * hold, order=order, amplitude=amp, hold=hold, seed=seed)
    one = base.values
    H = hadamard(h)
    cols = [np.resize(np.concatenate([H[j, k] * one for k in range(h)]), n) for j in range(m)]
    return MultiSignal(np.column_stack(cols), "prbs", how, np.full(m, amp**2), h * one.size, seed,
                       {"order": order, "blocks": h, "hold": hold})


def _zippered(n: int, m: int, power: float, band, period) -> MultiSignal:
    P = n if period is None else _checks.integer(period, "period", minimum=2)
    k = np.arange(1, P // 2 + 1)
    frac = k / (P / 2.0)
    k = k[(frac >= band[0]) & (frac <= band[1])]
    if k.size < m:
        raise InputError(f"the band holds {k.size} lines of period {P}, fewer than the {m} channels; "
                         "widen the band or lengthen the period", field="band")
    cols = []
    for j in range(m):
        mine = k[j::m]
        cols.append(multisine(n, 2 * np.pi * mine / P, np.full(mine.size, power / mine.size),
                              period=P).values)
    return MultiSignal(np.column_stack(cols), "multisine", "zippered", np.full(m, power), P, None,
                       {"lines_per_channel": [int(k[j::m].size) for j in range(m)]})
