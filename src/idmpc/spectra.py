"""Input spectra: the objects a design produces and a signal realizes.

Convention (theory §4, Ljung): Φ(ω) = Σ_k R(k) e^{−ikω} and
R(k) = (1/2π) ∫_{−π}^{π} Φ(ω) e^{ikω} dω, so the power of the signal is R(0) and
white noise of variance σ² has Φ(ω) = σ² for all ω. Frequencies are in
rad/sample, ω ∈ [0, π] (spectra of real signals are even).

Three families, matching the three design parametrizations:

* :class:`MovingAverageSpectrum` — Φ(ω) = c₀ + 2 Σ_{k=1}^{M−1} c_k cos kω, a finite
  correlation sequence (white noise is the case M = 1);
* :class:`AutoregressiveSpectrum` — Φ(ω) = σ² / |A(e^{iω})|², the maximum-entropy
  extension of a partial correlation sequence;
* :class:`LineSpectrum` — sinusoids of power a_j at ω_j (a multisine or a periodic
  signal); R(k) = Σ_j a_j cos(ω_j k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError, InputTypeError, StabilityError

__all__ = [
    "AutoregressiveSpectrum",
    "LineSpectrum",
    "MovingAverageSpectrum",
    "white_spectrum",
]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MovingAverageSpectrum:
    """Finite correlation ("MA") spectrum Φ(ω) = c₀ + 2 Σ_{k≥1} c_k cos kω.

    Parameters
    ----------
    correlations : array_like, shape (M,)
        R(0), …, R(M−1); R(k) = 0 for |k| ≥ M. R(0) is the power.
    """

    correlations: np.ndarray

    def __post_init__(self):
        c = _checks.vector(self.correlations, "correlations", min_length=1)
        if c[0] < 0:
            raise InputError(f"correlations[0] is the power and must be ≥ 0, got {c[0]}")
        object.__setattr__(self, "correlations", _readonly(c))

    @property
    def order(self) -> int:
        """M, the number of correlation coefficients."""
        return int(self.correlations.shape[0])

    @property
    def power(self) -> float:
        """R(0), the input power."""
        return float(self.correlations[0])

    def density(self, omega) -> np.ndarray:
        """Φ(ω) at the frequencies ``omega`` [rad/sample].

        Parameters
        ----------
        omega : array_like
            Frequencies [rad/sample].

        Returns
        -------
        ndarray
            Φ(ω), the shape of ``omega``.
        """
        omega = np.asarray(omega, dtype=float)
        k = np.arange(1, self.order)
        return self.correlations[0] + 2.0 * np.cos(np.multiply.outer(omega, k)) @ self.correlations[1:]

    def correlation(self, lags) -> np.ndarray:
        """R(k) for integer ``lags`` (zero beyond the order).

        Parameters
        ----------
        lags : array_like of int
            The lags.

        Returns
        -------
        ndarray
            R(k), the shape of ``lags``.
        """
        lags = np.abs(np.asarray(lags, dtype=int))
        out = np.zeros(lags.shape)
        inside = lags < self.order
        out[inside] = self.correlations[lags[inside]]
        return out

    def min_density(self, n_grid: int = 4096) -> float:
        """Minimum of Φ on a dense grid (negative means not a valid spectrum).

        Parameters
        ----------
        n_grid : int
            Grid points on [0, π].

        Returns
        -------
        float
        """
        return float(np.min(self.density(np.linspace(0.0, np.pi, n_grid))))


def white_spectrum(power: float) -> MovingAverageSpectrum:
    """The spectrum of white noise with variance ``power``.

    Parameters
    ----------
    power : float
        The variance, ≥ 0.

    Returns
    -------
    MovingAverageSpectrum
        Φ(ω) = ``power`` at every ω.
    """
    return MovingAverageSpectrum(np.array([_checks.positive(power, "power", allow_zero=True)]))


@dataclass(frozen=True, eq=False)
class AutoregressiveSpectrum:
    """Autoregressive spectrum Φ(ω) = σ² / |A(e^{iω})|², A(q) = 1 + a₁q⁻¹ + … + a_n q⁻ⁿ.

    Parameters
    ----------
    a : array_like, shape (n,)
        a₁ … a_n (the leading 1 is implied). A must be stable.
    sigma2 : float
        Variance σ² of the white noise driving 1/A.
    """

    a: np.ndarray
    sigma2: float

    def __post_init__(self):
        a = _checks.vector(self.a, "a")
        _checks.positive(self.sigma2, "sigma2", allow_zero=True)
        poly = np.concatenate(([1.0], a))
        if a.size and np.max(np.abs(np.roots(poly))) >= 1.0:
            raise StabilityError(
                "AutoregressiveSpectrum: A(q) has roots on or outside the unit circle "
                f"(max |root| = {np.max(np.abs(np.roots(poly))):.6g}); the spectrum has no finite power"
            )
        object.__setattr__(self, "a", _readonly(a))
        object.__setattr__(self, "sigma2", float(self.sigma2))

    @property
    def polynomial(self) -> np.ndarray:
        """[1, a₁, …, a_n]."""
        return np.concatenate(([1.0], self.a))

    def density(self, omega) -> np.ndarray:
        """Φ(ω) at the frequencies ``omega`` [rad/sample].

        Parameters
        ----------
        omega : array_like
            Frequencies [rad/sample].

        Returns
        -------
        ndarray
            Φ(ω), the shape of ``omega``.
        """
        z = np.exp(-1j * np.asarray(omega, dtype=float))
        return self.sigma2 / np.abs(np.polynomial.polynomial.polyval(z, self.polynomial)) ** 2

    def correlation(self, lags) -> np.ndarray:
        """R(k) for integer ``lags``: R(0…n) from the Yule–Walker equations
        R(k) + Σᵢ aᵢ R(|k − i|) = σ² δ_k, then the recursion R(k) = −Σᵢ aᵢ R(k − i).

        Exact and O(n² + lags) even with poles next to the unit circle (a maximum-entropy
        extension of a correlation sequence on the positivity boundary), where an impulse
        response would need millions of samples to decay.

        Parameters
        ----------
        lags : array_like of int
            The lags.

        Returns
        -------
        ndarray
            R(k), the shape of ``lags``.
        """
        lags = np.abs(np.asarray(lags, dtype=int))
        a = self.polynomial
        n = a.size - 1
        kmax = int(np.max(lags, initial=0))
        M = np.zeros((n + 1, n + 1))
        for k in range(n + 1):
            for i in range(n + 1):
                M[k, abs(k - i)] += a[i]
        rhs = np.zeros(n + 1)
        rhs[0] = self.sigma2
        r = np.zeros(max(kmax, n) + 1)
        r[: n + 1] = np.linalg.solve(M, rhs)
        for k in range(n + 1, kmax + 1):
            r[k] = -(a[1:] @ r[k - n : k][::-1])    # a₁ R(k−1) + … + a_n R(k−n)
        return r[lags]

    @property
    def power(self) -> float:
        """R(0), the power."""
        return float(self.correlation([0])[0])


@dataclass(frozen=True, eq=False)
class LineSpectrum:
    """Line spectrum: sinusoids of power ``powers[j]`` at ``frequencies[j]``.

    A line at 0 < ω_j < π is the sinusoid √(2a_j) cos(ω_j t + φ_j); a line at
    ω = 0 is the constant √a_j and one at ω = π is √a_j (−1)ᵗ. Either way its
    power is a_j and R(k) = Σ_j a_j cos(ω_j k).

    Parameters
    ----------
    frequencies : array_like, shape (L,)
        ω_j in [0, π], distinct, in rad/sample.
    powers : array_like, shape (L,)
        a_j ≥ 0.

    Examples
    --------
    >>> idmpc.LineSpectrum([0.5], [2.0]).correlation([0, 1])   # R(k) = a cos(ω k)
    array([2.        , 1.75516512])
    """

    frequencies: np.ndarray
    powers: np.ndarray

    def __post_init__(self):
        w = _checks.frequencies(self.frequencies)
        a = _checks.vector(self.powers, "powers", length=w.shape[0])
        if np.any(a < 0):
            raise InputError(f"powers must be ≥ 0, got min {a.min():.6g}", field="powers")
        object.__setattr__(self, "frequencies", _readonly(w))
        object.__setattr__(self, "powers", _readonly(a))

    @property
    def power(self) -> float:
        """Σ a_j, the power."""
        return float(np.sum(self.powers))

    def correlation(self, lags) -> np.ndarray:
        """R(k) = Σ_j a_j cos(ω_j k) for integer ``lags``.

        Parameters
        ----------
        lags : array_like of int
            The lags.

        Returns
        -------
        ndarray
            R(k), the shape of ``lags``.
        """
        lags = np.asarray(lags, dtype=float)
        return np.cos(np.multiply.outer(lags, self.frequencies)) @ self.powers

    def density(self, omega):
        """A line spectrum has no density; raises :class:`TypeError`.

        Parameters
        ----------
        omega : array_like
            Frequencies [rad/sample].

        Returns
        -------
        NoReturn
            Always raises :class:`TypeError`.
        """
        raise InputTypeError("a LineSpectrum has no density (it is a sum of Dirac lines); use .powers")
