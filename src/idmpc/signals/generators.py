"""Classical identification inputs, each with its exact power and spectrum.

Every random generator takes a ``seed`` (int, SeedSequence or Generator) and
never touches numpy's global state. Frequencies are in rad/sample; a band is
given as fractions of the Nyquist frequency, (lo, hi) ⊂ [0, 1], as in
MATLAB's ``idinput``.
"""

from __future__ import annotations

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.signals.signal import Signal
from idmpc.spectra import LineSpectrum, white_spectrum

__all__ = [
    "PRBS_TAPS",
    "line_spectrum_of_period",
    "multisine",
    "prbs",
    "random_binary",
    "schroeder_phases",
    "white_noise",
]

# Feedback taps of maximal-length linear feedback shift registers (primitive
# polynomials x^n + … + 1), one per register length n. A test checks that each
# gives period 2ⁿ − 1.
PRBS_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
    14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11),
    19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17),
}


def seed_int(seed) -> int | None:
    """``seed`` as an int where it is one (recorded in a signal's provenance), else None.

    Parameters
    ----------
    seed : int, Generator, SeedSequence or None

    Returns
    -------
    int or None
    """
    return int(seed) if isinstance(seed, int | np.integer) else None


def white_noise(n: int, power: float = 1.0, *, seed=None) -> Signal:
    """White Gaussian noise of variance ``power``.

    Parameters
    ----------
    n : int
        Number of samples.
    power : float
        Variance σ² (the power).
    seed : int, SeedSequence or Generator, optional

    Returns
    -------
    Signal
        Kind "white", of exact spectrum ``power``.

    Examples
    --------
    >>> idmpc.white_noise(1000, 0.5, seed=1).power
    0.5
    """
    n = _checks.integer(n, "n", minimum=1)
    power = _checks.positive(power, "power")
    values = np.sqrt(power) * _checks.rng(seed).standard_normal(n)
    return Signal(values, "white", power, white_spectrum(power), seed=seed_int(seed))


def line_spectrum_of_period(one_period: np.ndarray) -> LineSpectrum:
    """The exact line spectrum of the periodic extension of ``one_period``.

    Lines at ω_k = 2πk/P, k = 0 … ⌊P/2⌋, with power |X_k|²/P² (doubled for
    0 < ω_k < π, where the ±ω_k pair is folded into one line).

    Parameters
    ----------
    one_period : array_like, shape (P,)
        One period of the signal.

    Returns
    -------
    LineSpectrum
        Lines at 2πk/P with their powers.
    """
    P = one_period.shape[0]
    X = np.fft.rfft(one_period)
    powers = np.abs(X) ** 2 / P**2
    powers[1 : (P + 1) // 2] *= 2.0  # fold negative frequencies (not 0, not Nyquist)
    return LineSpectrum(2.0 * np.pi * np.arange(X.shape[0]) / P, powers)


def _lfsr(order: int, state: int) -> np.ndarray:
    """One period (2ⁿ − 1 bits) of the Fibonacci LFSR with taps PRBS_TAPS[order]."""
    taps = PRBS_TAPS[order]
    period = 2**order - 1
    bits = np.empty(period + order, dtype=np.uint8)
    for i in range(order):
        bits[i] = (state >> i) & 1
    # s[t] = XOR_i s[t − tap_i]: a linear recurrence, computed in blocks whose
    # length is the smallest tap (within a block no term depends on another).
    step = min(taps)
    t = order
    while t < period + order:
        end = min(t + step, period + order)
        acc = np.zeros(end - t, dtype=np.uint8)
        for tap in taps:
            acc ^= bits[t - tap : end - tap]
        bits[t:end] = acc
        t = end
    return bits[order:]


def prbs(
    n: int,
    *,
    order: int | None = None,
    amplitude: float = 1.0,
    hold: int = 1,
    seed=None,
) -> Signal:
    """Maximum-length pseudo-random binary sequence (m-sequence), levels ±amplitude.

    The sequence has period P = 2ⁿᵒʳᵈᵉʳ − 1 (times ``hold``) and, for hold = 1, the
    textbook periodic autocorrelation R(0) = a², R(k) = −a²/P for 0 < k < P.
    Holding each bit for ``hold`` samples concentrates power below ω ≈ π/hold.

    Parameters
    ----------
    n : int
        Number of samples (the period repeats as needed).
    order : int, optional
        Register length (2 … 24). Default: the smallest with period ≥ n/hold.
    amplitude : float
        Level a; the power is a².
    hold : int
        Samples per bit (clock divider), ≥ 1.
    seed : optional
        Chooses the (nonzero) initial register state; None gives the all-ones state.

    Returns
    -------
    Signal
        Kind "prbs", with its exact periodic line spectrum.

    Examples
    --------
    >>> idmpc.prbs(7, order=3).values
    array([ 1.,  1., -1.,  1., -1., -1., -1.])
    """
    n = _checks.integer(n, "n", minimum=1)
    hold = _checks.integer(hold, "hold", minimum=1)
    amplitude = _checks.positive(amplitude, "amplitude")
    if order is None:
        order = max(2, int(np.ceil(np.log2(np.ceil(n / hold) + 1))))
        order = min(order, max(PRBS_TAPS))
    order = _checks.integer(order, "order")
    if order not in PRBS_TAPS:
        raise InputError(f"order must be in {min(PRBS_TAPS)}…{max(PRBS_TAPS)}, got {order}")
    if seed is None:
        state = 2**order - 1
    else:
        state = int(_checks.rng(seed).integers(1, 2**order))
    bits = _lfsr(order, state)
    one_period = np.repeat(amplitude * (1.0 - 2.0 * bits.astype(float)), hold)
    values = np.resize(one_period, n)
    return Signal(
        values, "prbs", amplitude**2, line_spectrum_of_period(one_period),
        period=one_period.shape[0], seed=seed_int(seed),
        info={"order": order, "hold": hold, "bits_period": 2**order - 1},
    )


def _band_mask(n: int, band) -> np.ndarray:
    lo, hi = (float(b) for b in band)
    if not 0.0 <= lo < hi <= 1.0:
        raise InputError(
            f"band must be (lo, hi) with 0 ≤ lo < hi ≤ 1 (fractions of Nyquist), got {band}"
        )
    frac = np.arange(n // 2 + 1) / (n / 2.0)  # rfft bin frequency / Nyquist
    mask = (frac >= lo - 1e-12) & (frac <= hi + 1e-12)
    if not np.any(mask[1:] if lo > 0 else mask):
        raise InputError(f"band {band} contains no DFT frequency for n = {n}; widen it")
    return mask


def random_binary(n: int, *, band=(0.0, 1.0), amplitude: float = 1.0, seed=None) -> Signal:
    """Random binary signal ±amplitude with its power in ``band`` (idinput's "rbs").

    White Gaussian noise is band-passed by an ideal (circular, FFT) filter and
    its sign taken. The power is exactly a². The expected spectrum follows from
    the arcsine law: with ρ(k) the circular correlation of the band-limited
    Gaussian, R_u(k) = a² (2/π) arcsin ρ(k).

    Parameters
    ----------
    n : int
        Number of samples.
    band : (float, float)
        Pass band as fractions of Nyquist, 0 ≤ lo < hi ≤ 1.
    amplitude : float
        Level a.
    seed : optional

    Returns
    -------
    Signal
        Kind "rbs".

    Examples
    --------
    >>> sorted(set(idmpc.random_binary(8, seed=1).values.tolist()))
    [-1.0, 1.0]
    """
    n = _checks.integer(n, "n", minimum=2)
    amplitude = _checks.positive(amplitude, "amplitude")
    mask = _band_mask(n, band)
    g = _checks.rng(seed).standard_normal(n)
    G = np.fft.rfft(g) * mask
    filtered = np.fft.irfft(G, n)
    values = amplitude * np.where(filtered >= 0.0, 1.0, -1.0)
    # Circular correlation of the filtered Gaussian: inverse DFT of its (flat-in-band) spectrum.
    rho = np.fft.irfft(mask.astype(float), n)
    rho /= rho[0]
    r_u = amplitude**2 * (2.0 / np.pi) * np.arcsin(np.clip(rho, -1.0, 1.0))
    lines = np.fft.rfft(r_u).real / n
    lines[1 : (n + 1) // 2] *= 2.0
    spectrum = LineSpectrum(2.0 * np.pi * np.arange(lines.shape[0]) / n, np.maximum(lines, 0.0))
    return Signal(values, "rbs", amplitude**2, spectrum, period=n, seed=seed_int(seed),
                  info={"band": [float(b) for b in band]})


def schroeder_phases(powers) -> np.ndarray:
    """Schroeder's low-crest phases φ_k = −2π Σ_{i<k} (k − i) p_i, p = powers/Σ powers.

    Parameters
    ----------
    powers : array_like, shape (L,)
        The lines' powers (≥ 0, not all zero).

    Returns
    -------
    ndarray
        φ_k [rad], one per line.
    """
    p = np.asarray(powers, dtype=float)
    p = p / p.sum()
    k = np.arange(p.shape[0])
    return -2.0 * np.pi * np.array([np.sum((kk - k[:kk]) * p[:kk]) for kk in k])


def _synthesize(P: int, bins: np.ndarray, amplitudes: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """One period of Σ_j A_j cos(2π k_j t/P + φ_j) via the inverse real FFT."""
    X = np.zeros(P // 2 + 1, dtype=complex)
    scale = np.where((bins == 0) | (2 * bins == P), float(P), P / 2.0)
    X[bins] = scale * amplitudes * np.exp(1j * phases)
    return np.fft.irfft(X, P)


def _lower_crest(x, P: int, bins, amps, edge, iterations: int) -> np.ndarray:
    """Clip-and-reproject iterations on the phases (the amplitudes stay exact): the lowest
    peak found over ``iterations`` rounds."""
    best, best_cf = x, np.max(np.abs(x))
    clip = 0.9 * best_cf
    for _ in range(iterations):
        X = np.fft.rfft(np.clip(x, -clip, clip))
        phi = np.where(edge, 0.0, np.angle(X[bins]))
        x = _synthesize(P, bins, amps, phi)
        peak = np.max(np.abs(x))
        if peak < best_cf:
            best, best_cf = x, peak
        clip = 0.9 * peak
    return best


def multisine(
    n: int,
    frequencies,
    powers,
    *,
    period: int | None = None,
    phases: str = "crest",
    iterations: int = 200,
    seed=None,
) -> Signal:
    """Sum of sinusoids with given line powers, periodic, with low crest factor.

    Parameters
    ----------
    n : int
        Number of samples.
    frequencies : array_like, shape (L,)
        Line frequencies ω_j [rad/sample], each a multiple of 2π/period.
    powers : array_like, shape (L,)
        Line powers a_j ≥ 0 (a line at 0 < ω < π is √(2a_j) cos(ω_j t + φ_j)).
    period : int, optional
        Period P in samples (default n). Over whole periods the sample power is
        exactly Σ a_j and the lines are exact.
    phases : {"crest", "schroeder", "random"}
        "schroeder": Schroeder's phases; "random": uniform (seeded); "crest":
        Schroeder's phases improved by iterative clipping (L∞ crest-factor
        minimization), keeping the amplitudes exact.
    iterations : int
        Clipping iterations for "crest".
    seed : optional
        Used by "random".

    Returns
    -------
    Signal
        Kind "multisine", with its exact line spectrum and period.

    Examples
    --------
    >>> s = idmpc.multisine(100, [2 * np.pi * 5 / 100], [0.5])
    >>> round(float(np.mean(s.values ** 2)), 12)   # exact over whole periods
    0.5
    """
    n = _checks.integer(n, "n", minimum=1)
    P = n if period is None else _checks.integer(period, "period", minimum=1)
    spectrum = LineSpectrum(frequencies, powers)
    w, a = spectrum.frequencies, spectrum.powers
    kf = w * P / (2.0 * np.pi)
    bins = np.rint(kf).astype(int)
    if np.max(np.abs(kf - bins)) > 1e-7:
        raise InputError(
            f"frequencies must be multiples of 2π/period = {2 * np.pi / P:.6g} rad/sample so "
            "the multisine is periodic and its power exact; round them to that grid or change "
            "period", field="frequencies"
        )
    keep = a > 0
    bins, a, w = bins[keep], a[keep], w[keep]
    if bins.size == 0:
        raise InputError("powers are all zero: nothing to synthesize")
    edge = (bins == 0) | (2 * bins == P)
    amps = np.where(edge, np.sqrt(a), np.sqrt(2.0 * a))
    if phases == "random":
        phi = _checks.rng(seed).uniform(-np.pi, np.pi, bins.size)
    elif phases in ("schroeder", "crest"):
        phi = schroeder_phases(a)
    else:
        raise InputError(f"phases must be 'crest', 'schroeder' or 'random', got {phases!r}")
    phi = np.where(edge, 0.0, phi)  # DC and Nyquist lines carry full power at phase 0
    x = _synthesize(P, bins, amps, phi)
    if phases == "crest" and np.count_nonzero(~edge) > 1:
        x = _lower_crest(x, P, bins, amps, edge, _checks.integer(iterations, "iterations", minimum=0))
    values = np.resize(x, n)
    exact = LineSpectrum(w, a)
    cf = float(np.max(np.abs(x)) / np.sqrt(np.mean(x**2)))
    return Signal(values, "multisine", exact.power, exact, period=P,
                  seed=seed_int(seed) if phases == "random" else None,
                  info={"phases": phases, "crest_factor": cf, "lines": int(bins.size)})
