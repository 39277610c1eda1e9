"""Design constraints (theory §2, §5). Each is a small frozen value; the problem
builder (:mod:`idmpc.design.problem`) turns it into cvxpy constraints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from idmpc import _checks
from idmpc.errors import InputError

__all__ = [
    "AmplitudeBound",
    "ApplicationEllipsoid",
    "ApplicationScenarios",
    "ExcitationFloor",
    "FrequencyVariance",
    "PowerBound",
    "SpectrumBound",
    "chi2_quantile",
]

_DOF = ("full", "rank")


def _psd_matrix(H, name: str) -> np.ndarray:
    H = _checks.matrix(H, name)
    if H.shape[0] != H.shape[1]:
        raise InputError(f"{name} must be square, got shape {H.shape}")
    if np.max(np.abs(H - H.T)) > 1e-9 * max(np.max(np.abs(H)), 1e-300):
        raise InputError(f"{name} must be symmetric")
    H = 0.5 * (H + H.T)
    w = np.linalg.eigvalsh(H)
    if w[0] < -1e-9 * max(w[-1], 1e-300):
        raise InputError(
            f"{name} must be positive semidefinite (V''_app at a minimum of V_app), got min "
            f"eigenvalue {w[0]:.3g}; project it (e.g. quadratic_fit_hessian does) or re-estimate"
        )
    return H


def _rank(H: np.ndarray, tol: float = 1e-6) -> int:
    # 1e-6 relative: an estimated V''_app carries numerical noise of about that size in
    # the directions the application ignores (a rank-one static-gain requirement, say)
    # judged on D H D with D = diag(H)^(-1/2): the rank must not depend on the parameters'
    # units (a plant's J = 4.6e-3 kg m² beside Jr = 2.5e-5 kg m² spreads the eigenvalues of H
    # over 11 decades while every direction matters to the application)
    dg = np.sqrt(np.maximum(np.diag(H), 0.0))
    keep = dg > 0
    if not np.any(keep):
        return 0
    Hs = H[np.ix_(keep, keep)] / np.outer(dg[keep], dg[keep])
    w = np.linalg.eigvalsh(0.5 * (Hs + Hs.T))
    return int(np.sum(w > tol * max(w[-1], 1e-300)))


def chi2_quantile(alpha: float, dof: str, H: np.ndarray) -> tuple[float, int]:
    """χ²_α(d) for dof="full" (the thesis) or χ²_α(rank V'') for dof="rank" (theory §2)."""
    if dof not in _DOF:
        raise InputError(f"dof must be 'full' or 'rank', got {dof!r}")
    k = H.shape[0] if dof == "full" else max(_rank(H), 1)
    return float(chi2.ppf(alpha, k)), k


@dataclass(frozen=True, eq=False)
class ApplicationEllipsoid:
    """E_SI ⊆ E_app:  I(Φ) ⪰ (γ λ₀ χ²_α(·) / (2N)) V''_app (theory §2).

    Parameters
    ----------
    hessian : array_like, shape (d, d)
        V''_app(θ₀), PSD.
    gamma : float
        Accuracy γ > 0: the model must satisfy V_app(θ̂) ≤ 1/γ.
    alpha : float
        Confidence α ∈ (0, 1).
    dof : {"full", "rank"}
        χ² degrees of freedom: d (thesis) or rank V''_app (less conservative).
    name : str
        The constraint group's name in reports.

    Examples
    --------
    >>> need = idmpc.ApplicationEllipsoid(np.eye(2), gamma=100.0)
    >>> np.round(need.required(N=1000, lambda0=0.1), 6)   # γ λ₀ χ²₀.₉₅(2) / (2N) · V''
    array([[0.029957, 0.      ],
           [0.      , 0.029957]])
    """

    hessian: np.ndarray
    gamma: float
    alpha: float = 0.95
    dof: str = "full"
    name: str = "application_ellipsoid"

    def __post_init__(self):
        object.__setattr__(self, "hessian", _psd_matrix(self.hessian, "hessian"))
        _checks.positive(self.gamma, "gamma")
        _checks.probability(self.alpha, "alpha")
        chi2_quantile(self.alpha, self.dof, self.hessian)

    def required(self, N: int, lambda0: float) -> np.ndarray:
        """The right-hand side (γ λ₀ χ² / (2N)) V''_app."""
        q, _ = chi2_quantile(self.alpha, self.dof, self.hessian)
        return self.gamma * lambda0 * q / (2.0 * N) * self.hessian


@dataclass(frozen=True, eq=False)
class ApplicationScenarios:
    """Scenario form: (N/λ₀)(θᵢ − θ₀)ᵀ I (θᵢ − θ₀) ≥ χ²_α γ V_app(θᵢ) for each sample θᵢ.

    Parameters
    ----------
    deltas : array_like, shape (K, d)
        θᵢ − θ₀.
    values : array_like, shape (K,)
        V_app(θᵢ) (finite, ≥ 0).
    gamma, alpha, dof : as for :class:`ApplicationEllipsoid` (dof "rank" needs ``rank``).
    rank : int, optional
        Rank of V''_app for dof="rank".
    name : str
        The constraint group's name in reports.
    """

    deltas: np.ndarray
    values: np.ndarray
    gamma: float
    alpha: float = 0.95
    dof: str = "full"
    rank: int | None = None
    name: str = "application_scenarios"

    def __post_init__(self):
        D = _checks.matrix(self.deltas, "deltas")
        v = _checks.vector(self.values, "values", length=D.shape[0])
        if np.any(v < 0):
            raise InputError("values must be ≥ 0 (V_app is a degradation)")
        object.__setattr__(self, "deltas", D)
        object.__setattr__(self, "values", v)
        _checks.positive(self.gamma, "gamma")
        _checks.probability(self.alpha, "alpha")
        if self.dof not in _DOF:
            raise InputError(f"dof must be 'full' or 'rank', got {self.dof!r}")

    def quantile(self) -> float:
        k = self.deltas.shape[1] if self.dof == "full" else (self.rank or self.deltas.shape[1])
        return float(chi2.ppf(self.alpha, k))


@dataclass(frozen=True, eq=False)
class FrequencyVariance:
    """|W(e^{iω})|² Var G(e^{iω}) ≤ bound on a grid, Var G ≈ (λ₀/N) Γ* I⁻¹ Γ, Γ = ∂G/∂θ.

    As an LMI per frequency (Schur complement, real form of the complex Γ):
    [[I, 0, Γ_r], [0, I, Γ_i], [Γ_rᵀ, Γ_iᵀ, N·bound/(λ₀|W|²)]] ⪰ 0.

    Parameters
    ----------
    frequencies : array_like, shape (n_ω,)
        The grid ω_j [rad/sample].
    bound : float or array_like, shape (n_ω,)
        The largest allowed |W|² Var Ĝ(e^{iω_j}).
    weight : array_like, shape (n_ω,), optional
        |W(e^{iω_j})|² (default 1); zero drops a frequency.
    name : str
        The constraint group's name in reports.
    """

    frequencies: np.ndarray
    bound: float | np.ndarray
    weight: np.ndarray | None = None  # |W|² on the grid (default 1)
    name: str = "frequency_variance"

    def __post_init__(self):
        w = _checks.vector(self.frequencies, "frequencies", min_length=1)
        object.__setattr__(self, "frequencies", w)
        b = np.broadcast_to(np.asarray(self.bound, dtype=float), w.shape).copy()
        if np.any(b <= 0) or not np.all(np.isfinite(b)):
            raise InputError("bound must be positive and finite")
        object.__setattr__(self, "bound", b)
        W = np.ones_like(w) if self.weight is None else _checks.vector(self.weight, "weight", length=w.size)
        if np.any(W < 0):
            raise InputError("weight is |W|² and must be ≥ 0")
        object.__setattr__(self, "weight", W)


@dataclass(frozen=True)
class PowerBound:
    """lower ≤ power of ``signal`` ≤ upper, signal ∈ {"input", "output", "reference"}.

    Parameters
    ----------
    signal : {"input", "output", "reference"}
        Whose power is bounded (the reference exists in closed-loop experiments).
    lower, upper : float, optional
        The bounds (at least one).
    """

    signal: str = "input"
    lower: float | None = None
    upper: float | None = None

    def __post_init__(self):
        if self.signal not in ("input", "output", "reference"):
            raise InputError(f"signal must be 'input', 'output' or 'reference', got {self.signal!r}")
        if self.lower is None and self.upper is None:
            raise InputError("PowerBound needs lower, upper or both")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise InputError(f"PowerBound: lower {self.lower} > upper {self.upper}")

    @property
    def name(self) -> str:
        return f"{self.signal}_power"


@dataclass(frozen=True, eq=False)
class SpectrumBound:
    """Φ(ω) ≤ upper(ω) on a grid (MA family) or line power ≤ upper at each line (multisine).

    Parameters
    ----------
    frequencies : array_like or None
        The grid ω_j [rad/sample] (MA family); None for a multisine (its own lines).
    upper : float or array_like
        Φ(ω_j) ≤ upper_j (or line power ≤ upper_j).
    name : str
        The constraint group's name in reports.
    """

    frequencies: np.ndarray | None
    upper: np.ndarray | float
    name: str = "spectrum_bound"


@dataclass(frozen=True)
class AmplitudeBound:
    """|u(t)| ≤ amplitude for the realized multisine.

    Enforced in the SDP as P ≤ (amplitude / κ)² and checked on the realized signal;
    :func:`~idmpc.design.design_input` starts from the design without the bound and
    re-solves with the realized crest factor κ until the realized peak is within the
    bound. ``crest_factor`` (optional) is a lower bound on κ to start from.

    Parameters
    ----------
    amplitude : float
        The largest |u(t)| allowed [input units].
    crest_factor : float, optional
        A lower bound on the realized crest factor κ = peak / rms to start from (default:
        found by realizing the design).
    name : str
        The constraint group's name in reports.
    """

    amplitude: float
    crest_factor: float | None = None
    name: str = "amplitude"

    def __post_init__(self):
        _checks.positive(self.amplitude, "amplitude")
        if self.crest_factor is not None and self.crest_factor < 1.0:
            raise InputError(f"crest_factor must be ≥ 1, got {self.crest_factor}")

    @property
    def crest_factor_given(self) -> bool:
        return self.crest_factor is not None


@dataclass(frozen=True)
class ExcitationFloor:
    """I(Φ) ⪰ ε I_d: every parameter stays identifiable (ε relative to the scale of I₀ + …).

    Parameters
    ----------
    epsilon : float
        ε > 0, relative to the scale of the information at the white reference.
    name : str
        The constraint group's name in reports.
    """

    epsilon: float
    name: str = "excitation_floor"

    def __post_init__(self):
        _checks.positive(self.epsilon, "epsilon")
