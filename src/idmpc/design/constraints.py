"""Design constraints (theory §2, §5). Each is a small frozen value that knows how to add
itself to the design SDP: ``sdp_constraints(ctx)`` returns its cvxpy constraints and a
function of the solution that says how much slack each has (what the infeasibility report
and the active-set summary read). A new constraint is a class with ``name`` and that
method; :func:`idmpc.design.problem.build` needs no change."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from idmpc import _checks
from idmpc.design.context import DesignContext
from idmpc.design.families import MovingAverage, Multisine, ma_basis
from idmpc.errors import InputError
from idmpc.identification.confidence import DOF_CHOICES, chi2_quantile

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
        """The right-hand side (γ λ₀ χ² / (2N)) V''_app.

        Parameters
        ----------
        N : int
            The experiment's length [samples].
        lambda0 : float
            The noise variance λ₀.

        Returns
        -------
        ndarray, shape (d, d)
            The matrix the information N I(Φu)/λ₀ must dominate.
        """
        q, _ = chi2_quantile(self.alpha, self.dof, self.hessian)
        return self.gamma * lambda0 * q / (2.0 * N) * self.hessian

    def sdp_constraints(self, ctx: DesignContext):
        """T I T ⪰ T R T with R the requirement (scaled by a dual's variable).

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        if ctx.scale_variable == "inverse_N":       # RHS = t · (γ λ₀ χ²/2) V''
            R = self.required(1, ctx.lambda0)
        elif ctx.scale_variable == "gamma":         # RHS = g · (λ₀ χ²/(2N)) V''
            R = self.required(ctx.N, ctx.lambda0) / self.gamma
        else:
            R = self.required(ctx.N, ctx.lambda0)
        TIT, rhs = ctx.scaled_information, ctx.scaled(ctx.T @ R @ ctx.T)
        return [TIT - rhs >> 0], lambda: ("lmi", TIT, rhs)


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
        if self.dof not in DOF_CHOICES:
            raise InputError(f"dof must be 'full' or 'rank', got {self.dof!r}")

    def quantile(self) -> float:
        """χ²_α of the scenarios' degrees of freedom (all their directions, or the rank).

        Returns
        -------
        float
            The quantile.
        """
        k = self.deltas.shape[1] if self.dof == "full" else (self.rank or self.deltas.shape[1])
        return float(chi2.ppf(self.alpha, k))

    def sdp_constraints(self, ctx: DesignContext):
        """δᵢᵀ I δᵢ ≥ χ² γ V_app,ᵢ λ₀ / N at every scenario point (normalized).

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        import cvxpy as cp  # lazy: cvxpy loads only when a design is built

        q, lam, N = self.quantile(), ctx.lambda0, ctx.N
        maps = ctx.maps
        quad = np.einsum("ki,nij,kj->kn", self.deltas, maps.info, self.deltas)  # (S, K)
        base = np.einsum("ki,ij,kj->k", self.deltas, maps.info0, self.deltas)
        req = q * self.gamma * self.values * lam / N
        if ctx.scale_variable == "inverse_N":
            req = q * self.gamma * self.values * lam
        elif ctx.scale_variable == "gamma":
            req = q * self.values * lam / N
        norm = np.maximum(req, 1e-300)
        lhs = (base + quad @ ctx.parameters) / norm
        rhs = req / norm
        rhs_e = cp.multiply(rhs, ctx.scale) if ctx.scale is not None else rhs
        return [lhs >= rhs_e], lambda: ("vec", lhs, rhs_e)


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
        w = _checks.frequencies(self.frequencies)
        object.__setattr__(self, "frequencies", w)
        b = np.broadcast_to(np.asarray(self.bound, dtype=float), w.shape).copy()
        if np.any(b <= 0) or not np.all(np.isfinite(b)):
            raise InputError(f"bound must be positive and finite, got {self.bound}", field="bound")
        object.__setattr__(self, "bound", b)
        W = np.ones_like(w) if self.weight is None else _checks.vector(self.weight, "weight", length=w.size)
        if np.any(W < 0):
            raise InputError("weight is |W|² and must be ≥ 0", field="weight")
        object.__setattr__(self, "weight", W)

    def sdp_constraints(self, ctx: DesignContext):
        """Var G(ω_j) |W_j|² ≤ bound_j at each frequency, as a Schur-complement LMI.

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        import cvxpy as cp  # lazy: cvxpy loads only when a design is built

        d, T, TIT, lam, N = ctx.d, ctx.T, ctx.scaled_information, ctx.lambda0, ctx.N
        dG, _ = ctx.model.sensitivity(self.frequencies)
        items = []
        for j in range(self.frequencies.size):
            if self.weight[j] == 0:
                continue
            beta = N * self.bound[j] / (lam * self.weight[j])
            gr, gi = T @ dG[j].real, T @ dG[j].imag
            blk = cp.bmat([[TIT, np.zeros((d, d)), gr[:, None]],
                           [np.zeros((d, d)), TIT, gi[:, None]],
                           [gr[None, :], gi[None, :], np.array([[beta]])]])
            items.append(0.5 * (blk + blk.T) >> 0)
        keep = self.weight > 0
        # Var G(ω_j) · |W|² / bound_j = Γ* (N I/λ₀)⁻¹ Γ |W|²/bound_j ≤ 1 after the solve
        scale = lam * self.weight[keep] / (N * self.bound[keep])
        return items, lambda: ("variance", ctx.information, dG[keep], scale)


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
            raise InputError(f"signal must be 'input', 'output' or 'reference', got {self.signal!r}",
                             field="signal")
        if self.lower is None and self.upper is None:
            raise InputError("PowerBound needs lower, upper or both", field="upper")
        if self.lower is not None:
            object.__setattr__(self, "lower", _checks.positive(self.lower, "lower", allow_zero=True))
        if self.upper is not None:
            object.__setattr__(self, "upper", _checks.positive(self.upper, "upper"))
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise InputError(f"lower {self.lower} must be ≤ upper {self.upper}", field="lower")

    @property
    def name(self) -> str:
        return f"{self.signal}_power"

    def sdp_constraints(self, ctx: DesignContext):
        """lower ≤ P ≤ upper on the chosen signal's power (in σ units).

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        P, sigma = ctx.power[self.signal], ctx.sigma
        items = []
        if self.lower is not None:
            items.append(P / sigma >= self.lower / sigma)
        if self.upper is not None:
            items.append(P / sigma <= self.upper / sigma)
        return items, lambda: ("power", P, self.lower, self.upper)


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

    def __post_init__(self):
        if self.frequencies is not None:
            object.__setattr__(self, "frequencies", _checks.frequencies(self.frequencies))
        try:
            up = np.asarray(self.upper, dtype=float)
        except (TypeError, ValueError):
            up = np.array([np.nan])
        if up.ndim > 1 or np.any(up <= 0) or not np.all(np.isfinite(up)):
            raise InputError(f"upper must be positive and finite (a number, or one per frequency), got "
                             f"{self.upper}", field="upper")
        if self.frequencies is not None and up.ndim == 1 and up.size != self.frequencies.size:
            raise InputError(f"upper must be a number or one per frequency ({self.frequencies.size}), got "
                             f"{up.size}", field="upper")

    def sdp_constraints(self, ctx: DesignContext):
        """Φ(ω) ≤ upper: on the lines of a multisine, at given frequencies of an MA spectrum.

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        up, sigma, K = self.upper, ctx.sigma, ctx.scaled_parameters.shape[0]
        if isinstance(ctx.family, Multisine):
            upv = np.broadcast_to(np.asarray(up, dtype=float), (K,))
            return [ctx.scaled_parameters <= upv / sigma], lambda: ("vec", -ctx.parameters, -upv)
        if isinstance(ctx.family, MovingAverage):
            if self.frequencies is None:
                raise InputError("SpectrumBound for a MovingAverage family needs frequencies")
            w = _checks.vector(self.frequencies, "frequencies")
            upv = np.broadcast_to(np.asarray(up, dtype=float), w.shape)
            B = ma_basis(w, K)
            return [B @ ctx.scaled_parameters <= upv / sigma], lambda: ("vec", -(B @ ctx.parameters), -upv)
        raise InputError("SpectrumBound needs the MovingAverage or Multisine family (a "
                         "partial correlation sequence does not fix Φ(ω))")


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
            raise InputError(f"crest_factor must be ≥ 1, got {self.crest_factor}", field="crest_factor")

    @property
    def crest_factor_given(self) -> bool:
        return self.crest_factor is not None

    def sdp_constraints(self, ctx: DesignContext):
        """The multisine's power ≤ (amplitude / crest factor)²: its peak stays within the amplitude.

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        if not isinstance(ctx.family, Multisine):
            raise InputError("AmplitudeBound needs the Multisine family: only a multisine has "
                             "a guaranteed peak (a Gaussian signal has none)")
        bound = (self.amplitude / (self.crest_factor or 1.0)) ** 2
        P = ctx.power["reference"] if ctx.closed_loop else ctx.power["input"]
        return [P / ctx.sigma <= bound / ctx.sigma], lambda: ("power", P, None, bound)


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

    def sdp_constraints(self, ctx: DesignContext):
        """I ⪰ ε I: every parameter direction excited (in the SDP's scaling).

        Parameters
        ----------
        ctx : DesignContext
            The SDP being built.

        Returns
        -------
        constraints : list
            cvxpy constraints.
        slack : callable
            Of the solution: the constraint's slack (see :func:`idmpc.design.api.constraint_slack`).
        """
        TIT, TT = ctx.scaled_information, self.epsilon * ctx.T @ ctx.T
        return [TIT - TT >> 0], lambda: ("lmi", TIT, TT)

