"""Multi-input single-output polynomial models (output error and Box–Jenkins per input):

    y(t) = Σᵢ Bᵢ(q)/Fᵢ(q) uᵢ(t) + C(q)/D(q) e(t),

each input with its own numerator Bᵢ = b_{i,1} q^{−nkᵢ} + … + b_{i,nbᵢ} q^{−(nkᵢ+nbᵢ−1)} and
monic denominator Fᵢ = 1 + f_{i,1} q⁻¹ + … (its own poles), and one noise model C/D (monic
both; C = D = 1 is output error). A record with several outputs takes one such model per
output: the multivariable OE/BJ of the linear-baseline comparison.

θ stacks (b₁, …, b_nu, f₁, …, f_nu, c, d). The one-step predictor is
ŷ(t|t−1) = Σ Gᵢ uᵢ + (1 − D/C)(y − Σ Gᵢ uᵢ), so the prediction error is
ε = (D/C)(y − Σ Gᵢ uᵢ); its sensitivities are exact rational filters of the data
(∂ε/∂b = −(D/C) q^{−(nk+k−1)} u/F, ∂ε/∂f = (D/C) q^{−k} B u/F², ∂ε/∂c = −q^{−k} ε/C,
∂ε/∂d = q^{−k} (y − Σ Gᵢ uᵢ)/C), all from rest.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from idmpc import _checks
from idmpc.errors import DimensionError, StabilityError
from idmpc.models.polynomial import delayed, max_root

__all__ = ["MISOPolynomial"]


def _stable(poly: np.ndarray) -> bool:
    return max_root(poly) < 1.0


@dataclass(frozen=True, eq=False)
class MISOPolynomial:
    """y = Σᵢ Bᵢ/Fᵢ uᵢ + C/D e for one output of nu inputs.

    Parameters
    ----------
    theta : array_like, shape (Σ nb + Σ nf + nc + nd,)
        (b₁ … b_nu, f₁ … f_nu, c, d).
    nb, nf, nk : tuple of int, one per input
        Numerator coefficients (≥ 1), denominator orders (≥ 0) and delays [samples] (≥ 0).
    nc, nd : int
        Noise-model orders (0, 0: output error).
    Ts : float, optional
        Sampling period [s].
    """

    theta: np.ndarray
    nb: tuple
    nf: tuple
    nk: tuple
    nc: int = 0
    nd: int = 0
    Ts: float | None = None

    def __post_init__(self):
        nu = len(self.nb)
        if nu < 1 or len(self.nf) != nu or len(self.nk) != nu:
            raise DimensionError(f"nb, nf and nk must have one entry per input, got {self.nb}, {self.nf}, "
                                 f"{self.nk}", field="nb")
        for name, minimum in (("nb", 1), ("nf", 0), ("nk", 0)):
            object.__setattr__(self, name, tuple(_checks.integer(v, name, minimum=minimum)
                                                 for v in getattr(self, name)))
        _checks.integer(self.nc, "nc", minimum=0)
        _checks.integer(self.nd, "nd", minimum=0)
        object.__setattr__(self, "theta", _checks.vector(self.theta, "theta", length=self.n_params))

    # ---------------------------------------------------------------- structure
    @property
    def n_inputs(self) -> int:
        return len(self.nb)

    @property
    def n_params(self) -> int:
        return sum(self.nb) + sum(self.nf) + self.nc + self.nd

    @property
    def names(self) -> tuple:
        out = [f"b{k + 1}_u{i}" for i in range(self.n_inputs) for k in range(self.nb[i])]
        out += [f"f{k + 1}_u{i}" for i in range(self.n_inputs) for k in range(self.nf[i])]
        return (*out, *(f"c{k + 1}" for k in range(self.nc)), *(f"d{k + 1}" for k in range(self.nd)))

    @property
    def label(self) -> str:
        """The structure as a spec (the orders, per input where they differ)."""
        def one(v):
            return str(v[0]) if len(set(v)) == 1 else "[" + ",".join(map(str, v)) + "]"

        kind = "bj" if self.nc or self.nd else "oe"
        noise = f",nc={self.nc},nd={self.nd}" if kind == "bj" else ""
        return f"{kind}(nb={one(self.nb)}{noise},nf={one(self.nf)},nk={one(self.nk)})"

    def with_theta(self, theta) -> MISOPolynomial:
        """The same structure at another θ.

        Parameters
        ----------
        theta : array_like, shape (n_params,)

        Returns
        -------
        MISOPolynomial
        """
        return dataclasses.replace(self, theta=np.asarray(theta, dtype=float))

    def _split(self):
        th, o, b, f = self.theta, 0, [], []
        for n in self.nb:
            b.append(th[o : o + n])
            o += n
        for n in self.nf:
            f.append(np.concatenate(([1.0], th[o : o + n])))
            o += n
        c = np.concatenate(([1.0], th[o : o + self.nc]))
        d = np.concatenate(([1.0], th[o + self.nc : o + self.nc + self.nd]))
        return b, f, c, d

    def transfer_functions(self) -> list:
        """(numerator, denominator) of each Gᵢ in powers of q⁻¹ (the delay in the numerator).

        Returns
        -------
        list of (ndarray, ndarray)
            One pair per input.
        """
        b, f, _, _ = self._split()
        return [(np.concatenate((np.zeros(self.nk[i]), b[i])), f[i]) for i in range(self.n_inputs)]

    @property
    def n_poles(self) -> int:
        """The poles of the input dynamics, Σ nfᵢ."""
        return sum(self.nf)

    def check_predictor(self) -> None:
        """Raise StabilityError unless every Fᵢ and C is stable (the simulation and the
        predictor's inverse noise filter)."""
        _, f, c, _ = self._split()
        for i, fi in enumerate(f):
            if not _stable(fi):
                raise StabilityError(f"F of input {i} has a root on or outside the unit circle")
        if not _stable(c):
            raise StabilityError("C has a root on or outside the unit circle")

    # ---------------------------------------------------------------- signals
    def _inputs(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        u = u.reshape(-1, 1) if u.ndim == 1 else u
        if u.ndim != 2 or u.shape[1] != self.n_inputs:
            raise DimensionError(f"u must be (N, {self.n_inputs}), got {np.shape(u)}", field="u")
        return u

    def simulate(self, u) -> np.ndarray:
        """Σᵢ Gᵢ uᵢ from rest.

        Parameters
        ----------
        u : array_like, shape (N, nu)

        Returns
        -------
        ndarray, shape (N,)
        """
        u = self._inputs(u)
        return sum(lfilter(num, den, u[:, i]) for i, (num, den) in enumerate(self.transfer_functions()))

    def residuals(self, y, u) -> np.ndarray:
        """ε(t) = (D/C)(y − Σ Gᵢ uᵢ), the one-step prediction errors from rest.

        Parameters
        ----------
        y : array_like, shape (N,)
        u : array_like, shape (N, nu)

        Returns
        -------
        ndarray, shape (N,)
        """
        _, _, c, d = self._split()
        return lfilter(d, c, np.asarray(y, float).reshape(-1) - self.simulate(u))

    def residual_jacobian(self, y, u):
        """The prediction errors and their sensitivities, by the exact filters of the module
        docstring.

        Parameters
        ----------
        y : array_like, shape (N,)
        u : array_like, shape (N, nu)

        Returns
        -------
        eps : ndarray, shape (N,)
        J : ndarray, shape (N, n_params)
            ∂ε/∂θ.
        """
        u = self._inputs(u)
        _, f, c, d = self._split()
        v = np.asarray(y, float).reshape(-1) - self.simulate(u)
        eps = lfilter(d, c, v)
        cols = []
        for i in range(self.n_inputs):       # ∂ε/∂b_{i,k}: −(D/C) q^{−(nkᵢ+k−1)} uᵢ/Fᵢ
            z = lfilter(d, np.convolve(c, f[i]), u[:, i])
            cols += [-delayed(z, self.nk[i] + k) for k in range(self.nb[i])]
        tf = self.transfer_functions()
        for i in range(self.n_inputs):       # ∂ε/∂f_{i,k}: (D/C) q^{−k} Bᵢ uᵢ/Fᵢ²
            z = lfilter(np.convolve(d, tf[i][0]), np.convolve(c, np.convolve(f[i], f[i])), u[:, i])
            cols += [delayed(z, k + 1) for k in range(self.nf[i])]
        ze = lfilter([1.0], c, eps)
        cols += [-delayed(ze, k + 1) for k in range(self.nc)]
        zv = lfilter([1.0], c, v)
        cols += [delayed(zv, k + 1) for k in range(self.nd)]
        return eps, np.column_stack(cols) if cols else np.zeros((eps.size, 0))

    def predict(self, y, u, horizon: int | None = None) -> np.ndarray:
        """ŷ(t | t − k) from rest: the simulation for ``horizon`` None (or output error), else
        Σ Gᵢ uᵢ + (1 − H̄ₖ D/C)(y − Σ Gᵢ uᵢ) with H̄ₖ the first k terms of C/D's impulse
        response (k = 1: y − ε).

        Parameters
        ----------
        y : array_like, shape (N,)
        u : array_like, shape (N, nu)
        horizon : int, optional
            k ≥ 1.

        Returns
        -------
        ndarray, shape (N,)
        """
        g = self.simulate(u)
        if horizon is None or (self.nc == 0 and self.nd == 0):
            return g
        k = _checks.integer(horizon, "horizon", minimum=1)
        _, _, c, d = self._split()
        imp = np.zeros(k)
        imp[0] = 1.0
        hk = lfilter(c, d, imp)             # C/D's first k impulse-response terms
        v = np.asarray(y, float).reshape(-1) - g
        return g + v - lfilter(np.convolve(hk, d), c, v)
