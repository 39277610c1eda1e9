"""Signals with a prescribed spectrum (theory §4, last column).

* finite MA spectrum → minimum-phase spectral factor h, u = h(q) w;
* partial correlation sequence (Toeplitz PSD) → its maximum-entropy AR extension
  (Levinson), u = w / A(q); when the Toeplitz matrix is singular the extension is
  a unique line spectrum (Carathéodory–Fejér), realized as a multisine;
* line spectrum → multisine with crest-factor-minimized phases.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cholesky, eigh, solve_toeplitz, toeplitz
from scipy.signal import lfilter

from idmpc import _checks
from idmpc.errors import InputError, InputTypeError
from idmpc.signals.generators import multisine, seed_int
from idmpc.signals.signal import Signal
from idmpc.spectra import AutoregressiveSpectrum, LineSpectrum, MovingAverageSpectrum

__all__ = [
    "caratheodory_fejer",
    "max_entropy_spectrum",
    "realize",
    "realize_correlations",
    "spectral_factor",
]


def _ma_correlations(h: np.ndarray) -> np.ndarray:
    return np.array([h[: h.size - k] @ h[k:] for k in range(h.size)])


def spectral_factor(correlations, *, rtol: float = 1e-8) -> np.ndarray:
    """Minimum-phase h (length M) with Σ_j h_j h_{j+k} = c_k: Φ(ω) = |h(e^{iω})|².

    Roots of the Laurent polynomial z^{M−1} Φ(z) come in pairs (r, 1/r̄); the
    factor keeps those inside the unit circle. Zeros of Φ on the unit circle
    (common in optimal designs) make that split ill-conditioned; then Bauer's
    method (Cholesky of a large Toeplitz matrix, whose last row converges to the
    factor) is used instead. Either way the result is checked against c.

    Parameters
    ----------
    correlations : array_like, shape (M,)
        c_0, …, c_{M−1} of a nonnegative MA spectrum.
    rtol : float
        Relative tolerance of the check against c.

    Returns
    -------
    ndarray, shape (M,)
        The minimum-phase factor h.
    """
    c = _checks.vector(correlations, "correlations", min_length=1)
    M = c.size
    spec = MovingAverageSpectrum(c)
    if spec.min_density() < -1e-9 * max(c[0], 1e-300):
        raise InputError(
            f"correlations do not form a spectrum: Φ(ω) reaches {spec.min_density():.3g} < 0"
        )
    scale = np.linalg.norm(c)
    # Negligible trailing correlations would put roots at ~1/ε: factor the shorter
    # sequence and pad the factor with zeros.
    significant = np.nonzero(np.abs(c) > 1e-13 * scale)[0]
    M_eff = int(significant[-1]) + 1 if significant.size else 1
    if M_eff < M:
        return np.concatenate((spectral_factor(c[:M_eff], rtol=rtol), np.zeros(M - M_eff)))
    if M == 1:
        return np.array([np.sqrt(c[0])])
    laurent = np.concatenate((c[:0:-1], c))  # coefficients of z^{M−1}Φ(z), degree 2M−2
    roots = np.roots(laurent[::-1])
    inside = roots[np.argsort(np.abs(roots))][: M - 1]
    h = np.real(np.poly(inside))
    h *= np.sqrt(c[0] / (h @ h))
    if np.max(np.abs(_ma_correlations(h) - c)) <= rtol * scale:
        return h
    # Bauer: rows of the Cholesky factor of Toeplitz(c) converge to the factor.
    n = 64 * M
    while True:
        T = toeplitz(np.concatenate((c, np.zeros(n - M))))
        T[np.diag_indices(n)] += 1e-14 * c[0]
        L = cholesky(T, lower=True)
        h = L[-1, n - M :][::-1]
        err = np.max(np.abs(_ma_correlations(h) - c))
        if err <= rtol * scale or n >= 2048:
            break
        n *= 2
    if err > 1e-5 * scale:
        raise InputError(f"spectral factorization failed (correlation error {err:.3g})")
    return h


def max_entropy_spectrum(correlations) -> AutoregressiveSpectrum:
    """The maximum-entropy (AR) extension of R(0…M−1) by Levinson–Durbin.

    Requires Toeplitz(c) positive definite; see :func:`caratheodory_fejer` for
    the singular case.

    Parameters
    ----------
    correlations : array_like, shape (M,)
        R(0) … R(M−1).

    Returns
    -------
    AutoregressiveSpectrum
        The AR spectrum matching R(0…M−1).
    """
    c = _checks.vector(correlations, "correlations", min_length=1)
    if c.size == 1:
        return AutoregressiveSpectrum(np.zeros(0), c[0])
    # Yule–Walker: Toeplitz(c[:-1]) a = −c[1:]
    a = solve_toeplitz(c[:-1], -c[1:])
    sigma2 = float(c[0] + a @ c[1:])
    return AutoregressiveSpectrum(a, sigma2)


def caratheodory_fejer(correlations, *, tol: float = 1e-9) -> LineSpectrum:
    """The unique line spectrum of a singular PSD Toeplitz correlation sequence.

    If Toeplitz(c) (M × M) has rank r < M, the smallest eigenvector's polynomial
    has its roots on the unit circle at the r line frequencies (Pisarenko); the
    powers follow from least squares on R(k) = Σ a_j cos(ω_j k).

    Parameters
    ----------
    correlations : array_like, shape (M,)
        R(0), …, R(M−1), a singular PSD Toeplitz sequence.
    tol : float
        Relative eigenvalue threshold of the rank.

    Returns
    -------
    LineSpectrum
        The lines and their powers.
    """
    c = _checks.vector(correlations, "correlations", min_length=2)
    T = toeplitz(c)
    vals, _vecs = eigh(T)
    if vals[0] > tol * max(vals[-1], 1e-300):
        raise InputError("Toeplitz(correlations) is positive definite: use max_entropy_spectrum")
    rank = int(np.sum(vals > tol * vals[-1]))
    M = c.size
    # Use a leading (rank+1) block: it is singular with a 1-D null space.
    Tr = T[: rank + 1, : rank + 1]
    v = eigh(Tr)[1][:, 0]
    roots = np.roots(v)
    w = np.sort(np.abs(np.angle(roots)))
    # roots of a double zero split by rounding: snap near-DC / near-Nyquist lines
    w[w < 1e-5] = 0.0
    w[w > np.pi - 1e-5] = np.pi
    w = np.unique(np.round(w, 10))
    k = np.arange(M)
    V = np.cos(np.multiply.outer(k, w))
    a, *_ = np.linalg.lstsq(V, c, rcond=None)
    a = np.maximum(a, 0.0)
    keep = a > tol * c[0]
    return LineSpectrum(w[keep], a[keep])


def realize(spectrum, n: int, *, seed=None, period: int | None = None) -> Signal:
    """A signal of length ``n`` whose spectrum is ``spectrum``.

    MA and AR spectra give a stationary random signal (white Gaussian noise
    filtered, started in steady state); a line spectrum gives a multisine whose
    frequencies must lie on the grid 2πk/period (default period n).

    Parameters
    ----------
    spectrum : MovingAverageSpectrum, AutoregressiveSpectrum or LineSpectrum
    n : int
        Samples.
    seed : seed
        Of the white noise (random spectra).
    period : int, optional
        Period of a line spectrum's multisine.

    Returns
    -------
    Signal
        Of length ``n``, spectrum ``spectrum`` (exact over whole periods for line spectra).
    """
    n = _checks.integer(n, "n", minimum=1)
    gen = _checks.rng(seed)
    if isinstance(spectrum, MovingAverageSpectrum):
        h = spectral_factor(spectrum.correlations)
        w = gen.standard_normal(n + h.size - 1)
        values = np.convolve(w, h, mode="valid")  # stationary from the first sample
        return Signal(values, "realized-ma", spectrum.power, spectrum, seed=seed_int(seed),
                      info={"filter": h.tolist()})
    if isinstance(spectrum, AutoregressiveSpectrum):
        roots = np.roots(spectrum.polynomial) if spectrum.a.size else np.zeros(1)
        radius = float(np.max(np.abs(roots)))
        burn = 0 if radius < 1e-12 else int(np.ceil(-40.0 / np.log(radius)))
        w = np.sqrt(spectrum.sigma2) * gen.standard_normal(n + burn)
        values = lfilter([1.0], spectrum.polynomial, w)[burn:]
        return Signal(values, "realized-ar", spectrum.power, spectrum, seed=seed_int(seed),
                      info={"a": spectrum.a.tolist(), "sigma2": spectrum.sigma2, "burn_in": burn})
    if isinstance(spectrum, LineSpectrum):
        return multisine(n, spectrum.frequencies, spectrum.powers, period=period, seed=gen)
    raise InputTypeError(f"cannot realize a {type(spectrum).__name__}")


def realize_correlations(correlations, n: int, *, seed=None, tol: float = 1e-9) -> Signal:
    """A signal whose first M correlations are ``correlations`` (partial correlation design).

    Positive definite Toeplitz → maximum-entropy AR process; singular →
    Carathéodory–Fejér lines as a multisine over the record (its frequencies need
    not lie on the DFT grid, so the record's power is exact only to O(1/n)).

    Parameters
    ----------
    correlations : array_like, shape (M,)
        R(0) … R(M−1) (a positive semidefinite Toeplitz sequence).
    n : int
        Samples.
    seed : seed
    tol : float
        Relative eigenvalue below which the Toeplitz matrix counts as singular.

    Returns
    -------
    Signal
        Of length ``n``.
    """
    c = _checks.vector(correlations, "correlations", min_length=1)
    vals = np.linalg.eigvalsh(toeplitz(c))
    if vals[0] < -tol * max(vals[-1], 1e-300):
        raise InputError(
            f"Toeplitz(correlations) is not PSD (min eigenvalue {vals[0]:.3g}): no signal has "
            "these correlations"
        )
    if c.size == 1 or vals[0] > tol * vals[-1]:
        return realize(max_entropy_spectrum(c), n, seed=seed)
    lines = caratheodory_fejer(c, tol=tol)
    t = np.arange(n)
    phases = _checks.rng(seed).uniform(-np.pi, np.pi, lines.frequencies.size)
    edge = (lines.frequencies == 0) | np.isclose(lines.frequencies, np.pi)
    amps = np.where(edge, np.sqrt(lines.powers), np.sqrt(2 * lines.powers))
    phases = np.where(edge, 0.0, phases)
    values = np.cos(np.multiply.outer(t, lines.frequencies) + phases) @ amps
    return Signal(values, "realized-lines", lines.power, lines, seed=seed_int(seed),
                  info={"lines": lines.frequencies.tolist()})
