"""Polynomial (transfer-function) model structures.

One family covers FIR, ARX, OE, ARMAX and Box–Jenkins (Ljung's general form):

    A(q) y(t) = B(q)/F(q) u(t) + C(q)/D(q) e(t),

so G(q, θ) = B / (A F) and H(q, θ) = C / (A D), with polynomials in q⁻¹

    A = 1 + a₁q⁻¹ + … + a_na q⁻ⁿᵃ  (theory §3 sign convention),
    B = b₁q⁻ⁿᵏ + … + b_nb q⁻⁽ⁿᵏ⁺ⁿᵇ⁻¹⁾,  C, D, F monic like A.

θ stacks (a, b, c, d, f) in that order, with names ``a1 … b1 … c1 … d1 … f1 …``.
Simulation and prediction are exact rational filtering (scipy.signal.lfilter)
from zero initial conditions; sensitivities ∂G/∂θ, ∂H/∂θ and ∂ε/∂θ are analytic.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P
from scipy.signal import lfilter

from idmpc import _checks
from idmpc.errors import DimensionError, StabilityError
from idmpc.models.convert import to_control, to_scipy

__all__ = ["PolynomialModel"]

_BLOCKS = ("a", "b", "c", "d", "f")


def delayed(x: np.ndarray, k: int) -> np.ndarray:
    """q⁻ᵏ x with zero initial conditions (along the first axis; the polynomial models'
    sensitivities)."""
    out = np.zeros_like(x)
    if k < x.shape[0]:
        out[k:] = x[: x.shape[0] - k]
    return out


def max_root(poly: np.ndarray) -> float:
    """The largest |root| of a polynomial in q⁻¹ with leading 1 (0 for a constant)."""
    return float(np.max(np.abs(np.roots(poly)))) if poly.shape[0] > 1 else 0.0


@dataclass(frozen=True, eq=False)
class PolynomialModel:
    """SISO polynomial model A y = (B/F) u + (C/D) e with parameters θ.

    Use the constructors :func:`fir`, :func:`arx`, :func:`output_error`,
    :func:`armax` and :func:`box_jenkins` rather than this class directly.

    Parameters
    ----------
    theta : array_like, shape (na + nb + nc + nd + nf,)
        Parameters in the order (a, b, c, d, f).
    na, nb, nc, nd, nf : int
        Polynomial orders (nb ≥ 1: the number of b coefficients).
    nk : int
        Input delay in samples (B starts at q⁻ⁿᵏ), ≥ 0.
    structure : str
        Name of the structure ("fir", "arx", "oe", "armax", "bj"), for reports.
    integrators : int
        Known poles at z = 1 of G (not parameters): G = B / (A F (1 − q⁻¹)^integrators).
        For integrating plants: a free pole at z = 1 makes ∂G/∂f a double pole there and
        the stationary information unbounded near ω = 0; a known one does not.
    Ts : float, optional
        Sampling period [s], when known (set by identification from the data's); None
        means time in samples.
    """

    theta: np.ndarray
    na: int = 0
    nb: int = 1
    nc: int = 0
    nd: int = 0
    nf: int = 0
    nk: int = 1
    structure: str = "polynomial"
    integrators: int = 0
    Ts: float | None = None

    def __post_init__(self):
        if self.Ts is not None:
            object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))
        for name in ("na", "nc", "nd", "nf", "nk", "integrators"):
            _checks.integer(getattr(self, name), name, minimum=0)
        _checks.integer(self.nb, "nb", minimum=1)
        theta = _checks.vector(self.theta, "theta")
        d = self.na + self.nb + self.nc + self.nd + self.nf
        if theta.shape[0] != d:
            raise DimensionError(
                f"theta must have na+nb+nc+nd+nf = {d} entries for this {self.structure} "
                f"structure (na={self.na}, nb={self.nb}, nc={self.nc}, nd={self.nd}, "
                f"nf={self.nf}), got {theta.shape[0]}"
            )
        theta = theta.copy()
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)

    # ----------------------------------------------------------------- layout
    @property
    def orders(self) -> dict[str, int]:
        """Orders of the five polynomials, keyed by block name."""
        return {"a": self.na, "b": self.nb, "c": self.nc, "d": self.nd, "f": self.nf}

    @property
    def n_params(self) -> int:
        """d, the number of parameters."""
        return int(self.theta.shape[0])

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, e.g. ``("a1", "b1", "b2")``."""
        return tuple(f"{blk}{i + 1}" for blk, n in self.orders.items() for i in range(n))

    def _slice(self, block: str) -> slice:
        start = 0
        for blk, n in self.orders.items():
            if blk == block:
                return slice(start, start + n)
            start += n
        raise KeyError(block)

    def _monic(self, block: str) -> np.ndarray:
        return np.concatenate(([1.0], self.theta[self._slice(block)]))

    @property
    def A(self) -> np.ndarray:
        """Coefficients [1, a₁, …] of A(q) in powers of q⁻¹."""
        return self._monic("a")

    @property
    def B(self) -> np.ndarray:
        """Coefficients of B(q) in powers of q⁻¹, delay included (leading zeros)."""
        return np.concatenate((np.zeros(self.nk), self.theta[self._slice("b")]))

    @property
    def C(self) -> np.ndarray:
        """Coefficients [1, c₁, …] of C(q)."""
        return self._monic("c")

    @property
    def D(self) -> np.ndarray:
        """Coefficients [1, d₁, …] of D(q)."""
        return self._monic("d")

    @property
    def F(self) -> np.ndarray:
        """Coefficients [1, f₁, …] of F(q) (the free part of G's denominator)."""
        return self._monic("f")

    @property
    def F_total(self) -> np.ndarray:
        """F(q) (1 − q⁻¹)^integrators: all of G's denominator but A."""
        out = self.F
        for _ in range(self.integrators):
            out = P.polymul(out, [1.0, -1.0])
        return out

    def with_theta(self, theta) -> PolynomialModel:
        """The same structure with parameters ``theta``.

        Parameters
        ----------
        theta : array_like, shape (d,)
            The coefficients, in the order of ``names``.

        Returns
        -------
        PolynomialModel
        """
        return dataclasses.replace(self, theta=theta)

    def to_scipy(self, which: str = "G"):
        """G (or H) as a ``scipy.signal.dlti`` (see :func:`idmpc.models.convert.to_scipy`).

        Parameters
        ----------
        which : {"G", "H"}
            The transfer function.

        Returns
        -------
        scipy.signal.dlti
        """
        return to_scipy(self, which)

    def to_control(self, which: str = "G", *, form: str = "tf"):
        """G (or H) as a python-control system (see :func:`idmpc.models.convert.to_control`).

        Parameters
        ----------
        which : {"G", "H"}
            The transfer function.
        form : {"tf", "ss"}
            Transfer function or state space.

        Returns
        -------
        control.TransferFunction or control.StateSpace
        """
        return to_control(self, which, form=form)

    # ----------------------------------------------------------- transfer fns
    def transfer_functions(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """((num_G, den_G), (num_H, den_H)) in powers of q⁻¹.

        Numerator and denominator may differ in length: these are q⁻¹ coefficients, not
        the descending z powers of scipy.signal and python-control; use :meth:`to_scipy`
        or :meth:`to_control` to hand the model to those.

        Returns
        -------
        tuple
            ((num_G, den_G), (num_H, den_H)).
        """
        return (self.B, P.polymul(self.A, self.F_total)), (self.C, P.polymul(self.A, self.D))

    def freqresp(self, omega) -> tuple[np.ndarray, np.ndarray]:
        """G(e^{iω}) and H(e^{iω}), each shape (n_omega,), ω in rad/sample.

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        G, H : ndarray, shape (n_omega,), complex
        """
        z1 = np.exp(-1j * np.asarray(omega, dtype=float))
        ev = lambda c: P.polyval(z1, c)  # noqa: E731 - polynomial in q⁻¹
        g = ev(self.B) / (ev(self.A) * ev(self.F_total))
        h = ev(self.C) / (ev(self.A) * ev(self.D))
        return g, h

    def sensitivity(self, omega) -> tuple[np.ndarray, np.ndarray]:
        """∂G/∂θ and ∂H/∂θ at e^{iω}, each shape (n_omega, d), analytic.

        ∂G/∂a_k = −q⁻ᵏ G/A, ∂G/∂b_k = q⁻⁽ⁿᵏ⁺ᵏ⁻¹⁾/(AF̄), ∂G/∂f_k = −q⁻ᵏ G/F
        (F̄ = F (1 − q⁻¹)^integrators),
        ∂H/∂a_k = −q⁻ᵏ H/A, ∂H/∂c_k = q⁻ᵏ/(AD), ∂H/∂d_k = −q⁻ᵏ H/D.

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        dG, dH : ndarray, shape (n_omega, d), complex
        """
        omega = np.asarray(omega, dtype=float)
        z1 = np.exp(-1j * omega)
        ev = lambda c: P.polyval(z1, c)  # noqa: E731
        a, f, c, d = ev(self.A), ev(self.F), ev(self.C), ev(self.D)
        ft = ev(self.F_total)
        g, h = ev(self.B) / (a * ft), c / (a * d)
        zk = lambda n, first=1: z1[:, None] ** np.arange(first, first + n)  # noqa: E731
        zeros = lambda n: np.zeros((omega.shape[0], n), dtype=complex)  # noqa: E731
        dG = np.hstack([
            -zk(self.na) * (g / a)[:, None],
            zk(self.nb, self.nk) / (a * ft)[:, None],
            zeros(self.nc),
            zeros(self.nd),
            -zk(self.nf) * (g / f)[:, None],
        ])
        dH = np.hstack([
            -zk(self.na) * (h / a)[:, None],
            zeros(self.nb),
            zk(self.nc) / (a * d)[:, None],
            -zk(self.nd) * (h / d)[:, None],
            zeros(self.nf),
        ])
        return dG, dH

    # ------------------------------------------------------------- simulation
    def simulate(self, u, e=None) -> np.ndarray:
        """y = G(q)u + H(q)e from zero initial conditions, exactly.

        Parameters
        ----------
        u : array_like, shape (N,)
            Input.
        e : array_like, shape (N,), optional
            White noise realization (already scaled by √λ0); zero if omitted.

        Returns
        -------
        y : ndarray, shape (N,)
        """
        u = _checks.vector(u, "u", min_length=1)
        (bg, ag), (bh, ah) = self.transfer_functions()
        y = lfilter(bg, ag, u)
        if e is not None:
            e = _checks.vector(e, "e", length=u.shape[0])
            y = y + lfilter(bh, ah, e)
        return y

    def check_predictor(self) -> None:
        """Raise :class:`StabilityError` unless the predictor filters are stable.

        The one-step predictor filters with 1/C and 1/F, so C must be minimum
        phase (H⁻¹ stable) and F stable.
        """
        # 1/C must be strictly stable (H⁻¹); 1/F may be marginal (an integrator in an
        # OE model of an integrating plant) since finite data keep the prediction finite.
        for block, what, limit in (("c", "C (noise numerator; H⁻¹ = AD/C)", 1.0),
                                   ("f", "F (input denominator)", 1.0 + 1e-8)):
            r = max_root(self._monic(block))
            if r >= limit:
                raise StabilityError(
                    f"{what} has a root with |z| = {r:.6g} ≥ 1: the predictor is unstable. "
                    f"Reflect the root inside the unit circle (same spectrum) or change theta."
                )

    def residuals(self, y, u) -> np.ndarray:
        """Prediction errors ε = H⁻¹(y − G u) = (D/C)(A y − (B/F) u), shape (N,).

        Parameters
        ----------
        y, u : array_like, shape (N,)
            The measured output and input.

        Returns
        -------
        ndarray, shape (N,)
            ε.
        """
        y, u = self._data(y, u)
        self.check_predictor()
        v = lfilter(self.A, [1.0], y) - lfilter(self.B, self.F_total, u)
        return lfilter(self.D, self.C, v)

    def residual_jacobian(self, y, u) -> tuple[np.ndarray, np.ndarray]:
        """ε and ∂ε/∂θ (shape (N,), (N, d)), analytic. ψ = −∂ε/∂θ is the gradient of ŷ.

        Parameters
        ----------
        y, u : array_like, shape (N,)
            The measured output and input.

        Returns
        -------
        eps : ndarray, shape (N,)
        jac : ndarray, shape (N, d)
            ∂ε/∂θ.
        """
        y, u = self._data(y, u)
        self.check_predictor()
        A, B, C, D, F, Ft = self.A, self.B, self.C, self.D, self.F, self.F_total
        v = lfilter(A, [1.0], y) - lfilter(B, Ft, u)
        eps = lfilter(D, C, v)
        cols = []
        if self.na:  # ∂ε/∂a_k = (D/C) q⁻ᵏ y
            base = lfilter(D, C, y)
            cols += [delayed(base, k) for k in range(1, self.na + 1)]
        # ∂ε/∂b_k = −(D/(CF̄)) q⁻⁽ⁿᵏ⁺ᵏ⁻¹⁾ u
        base = -lfilter(D, P.polymul(C, Ft), u)
        cols += [delayed(base, self.nk + k) for k in range(self.nb)]
        if self.nc:  # ∂ε/∂c_k = −q⁻ᵏ ε / C
            base = -lfilter([1.0], C, eps)
            cols += [delayed(base, k) for k in range(1, self.nc + 1)]
        if self.nd:  # ∂ε/∂d_k = q⁻ᵏ v / C
            base = lfilter([1.0], C, v)
            cols += [delayed(base, k) for k in range(1, self.nd + 1)]
        if self.nf:  # ∂ε/∂f_k = (D B)/(C F F̄) q⁻ᵏ u
            base = lfilter(P.polymul(D, B), P.polymul(C, P.polymul(F, Ft)), u)
            cols += [delayed(base, k) for k in range(1, self.nf + 1)]
        return eps, np.column_stack(cols)

    def _data(self, y, u) -> tuple[np.ndarray, np.ndarray]:
        y = _checks.vector(y, "y")
        u = _checks.vector(u, "u", length=y.shape[0])
        return y, u

    @property
    def is_linear_regression(self) -> bool:
        """True for FIR and ARX (ŷ linear in θ: least squares applies)."""
        return self.nc == 0 and self.nd == 0 and self.nf == 0 and self.integrators == 0

    def __repr__(self) -> str:
        pars = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.names, self.theta, strict=True))
        extra = f", integrators={self.integrators}" if self.integrators else ""
        return f"PolynomialModel[{self.structure}]({pars}, nk={self.nk}{extra})"
