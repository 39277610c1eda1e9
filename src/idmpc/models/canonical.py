"""An identifiable parametrization of multivariable state-space models: the observable
canonical form with observability indices.

A fully parametrized (A, B, C, D, K) is not identifiable: every similarity transform
x ↦ T x gives the same input-output behaviour, so the information matrix is singular and
no confidence ellipsoid exists. Fixing the basis removes that freedom. With observability
indices ν₁ … ν_ny (summing to n), the state is

    x = (c₁ x, c₁ A x, …, c₁ A^{ν₁−1} x,  c₂ x, …,  c_ny A^{ν_ny−1} x),

so C selects the first state of each output's block, each block of A shifts, and only
the last row of each block of A is free (ny rows of n entries). B, K (and D, when the
model has a direct feedthrough) stay free. The d = n·ny + n·nu + n·ny (+ ny·nu) parameters
are identifiable for every system whose rows {c_i A^k, k < ν_i} are independent — all
systems of order n for the indices chosen as equal as possible (the generic case).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, InputTypeError
from idmpc.models.innovations import InnovationsModel

__all__ = ["CanonicalStateSpace", "canonical_form", "generic_indices"]


def generic_indices(n: int, ny: int) -> tuple[int, ...]:
    """Observability indices as equal as possible (the larger ones first), summing to n.

    Parameters
    ----------
    n : int
        Model order.
    ny : int
        Number of outputs.

    Returns
    -------
    tuple of int
        ν₁ ≥ … ≥ ν_ny, e.g. (2, 2) for n = 4, ny = 2 and (3, 2) for n = 5.
    """
    n = _checks.integer(n, "order", minimum=1)
    ny = _checks.integer(ny, "ny", minimum=1)
    if n < ny:
        raise InputError(f"the order n = {n} must be at least the number of outputs ({ny}) for the "
                         "canonical form (each output needs a state); raise the order", field="order")
    return tuple(n // ny + (1 if i < n % ny else 0) for i in range(ny))


@dataclass(frozen=True, eq=False)
class CanonicalStateSpace:
    """A multivariable innovations model in observable canonical form (identifiable).

    Parameters
    ----------
    indices : tuple of int
        Observability indices ν₁ … ν_ny (each ≥ 1), summing to the order n.
    nu : int
        Number of inputs.
    theta : array_like, shape (d,)
        The free entries: A's ny free rows (row-major), B, then K (when ``noise``), then
        D (when ``feedthrough``), each row-major.
    Ts : float
        Sampling period [s].
    noise : bool
        Estimate the innovations gain K (True) or assume output error (K = None).
    feedthrough : bool
        Estimate D (True) or fix D = 0 (a sampled plant with a zero-order hold).
    input_names, output_names : tuple of str, optional
    noise_covariance : array_like, shape (ny, ny), optional
        Λ, the innovations' covariance (the information and a simulated experiment read it).
    """

    indices: tuple
    nu: int
    theta: np.ndarray
    Ts: float = 1.0
    noise: bool = True
    feedthrough: bool = False
    input_names: tuple | None = None
    output_names: tuple | None = None
    noise_covariance: np.ndarray | None = None   # Λ of the innovations at θ₀ (checked by matrices())

    def __post_init__(self):
        idx = tuple(_checks.integer(v, "indices", minimum=1) for v in self.indices)
        if not idx:
            raise InputError("indices must name at least one output's observability index", field="indices")
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "nu", _checks.integer(self.nu, "nu", minimum=1))
        theta = _checks.vector(self.theta, "theta").copy()
        if theta.size != self.n_params_for(idx, self.nu, self.noise, self.feedthrough):
            raise DimensionError(f"theta has {theta.size} entries; the canonical form with indices {idx}, "
                                 f"{self.nu} inputs, noise={self.noise}, feedthrough={self.feedthrough} "
                                 f"has {self.n_params_for(idx, self.nu, self.noise, self.feedthrough)}",
                                 field="theta")
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))

    @staticmethod
    def n_params_for(indices, nu: int, noise: bool, feedthrough: bool) -> int:
        """d for the given structure (see the class docstring).

        Parameters
        ----------
        indices : sequence of int
            The observability indices (one per output).
        nu : int
            Inputs.
        noise : bool
            With a Kalman gain K.
        feedthrough : bool
            With a D matrix.

        Returns
        -------
        int
            The number of parameters d.
        """
        n, ny = sum(indices), len(indices)
        return n * ny + n * nu + (n * ny if noise else 0) + (ny * nu if feedthrough else 0)

    # ------------------------------------------------------------------ facts
    @property
    def order(self) -> int:
        """n = Σ ν_i."""
        return int(sum(self.indices))

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return len(self.indices)

    @property
    def n_params(self) -> int:
        """d, the number of free parameters."""
        return int(self.theta.size)

    @property
    def free_rows(self) -> tuple[int, ...]:
        """The rows of A that hold parameters (the last of each output's block)."""
        return tuple(int(r) for r in np.cumsum(self.indices) - 1)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names a[row,col], b[…], k[…], d[…] (1-based indices of the matrices)."""
        n, ny, nu = self.order, self.ny, self.nu
        out = [f"a[{r + 1},{c + 1}]" for r in self.free_rows for c in range(n)]
        out += [f"b[{r + 1},{c + 1}]" for r in range(n) for c in range(nu)]
        if self.noise:
            out += [f"k[{r + 1},{c + 1}]" for r in range(n) for c in range(ny)]
        if self.feedthrough:
            out += [f"d[{r + 1},{c + 1}]" for r in range(ny) for c in range(nu)]
        return tuple(out)

    def with_theta(self, theta) -> CanonicalStateSpace:
        """The same structure with parameters ``theta``.

        Parameters
        ----------
        theta : array_like, shape (d,)
            The parameters.

        Returns
        -------
        CanonicalStateSpace
        """
        return dataclasses.replace(self, theta=theta)

    # --------------------------------------------------------------- matrices
    def _split(self, theta):
        n, ny, nu = self.order, self.ny, self.nu
        sizes = [ny * n, n * nu, n * ny if self.noise else 0, ny * nu if self.feedthrough else 0]
        parts = np.split(np.asarray(theta), np.cumsum(sizes)[:-1])
        return (parts[0].reshape(ny, n), parts[1].reshape(n, nu),
                parts[2].reshape(n, ny) if self.noise else None,
                parts[3].reshape(ny, nu) if self.feedthrough else np.zeros((ny, nu)))

    def _structure(self) -> tuple[np.ndarray, np.ndarray]:
        """A's fixed shift part and C (both constant)."""
        n = self.order
        A0, C = np.zeros((n, n)), np.zeros((self.ny, n))
        start = 0
        for i, nu_i in enumerate(self.indices):
            C[i, start] = 1.0
            for r in range(start, start + nu_i - 1):
                A0[r, r + 1] = 1.0
            start += nu_i
        return A0, C

    def matrices(self) -> InnovationsModel:
        """(A, B, C, D, K) at θ as an :class:`InnovationsModel`.

        Returns
        -------
        InnovationsModel
        """
        rows, B, K, D = self._split(self.theta)
        A, C = self._structure()
        A[list(self.free_rows)] = rows
        return InnovationsModel(A, B, C, D, K=K, Ts=self.Ts, input_names=self.input_names,
                                output_names=self.output_names, noise_covariance=self.noise_covariance)

    def derivatives(self) -> list[tuple]:
        """Per parameter, (∂A, ∂B, ∂C, ∂D, ∂K): a single 1 where that entry sits (the
        parametrization is linear).

        Returns
        -------
        list of tuple of ndarray
            d tuples (∂A, ∂B, ∂C, ∂D, ∂K).
        """
        out = []
        zero = np.zeros(self.n_params)
        n, ny = self.order, self.ny
        for i in range(self.n_params):
            e = zero.copy()
            e[i] = 1.0
            rows, dB, dK, dD = self._split(e)
            dA = np.zeros((n, n))
            dA[list(self.free_rows)] = rows
            out.append((dA, dB, np.zeros((ny, n)), dD, dK if self.noise else None))
        return out

    def __repr__(self) -> str:
        return (f"CanonicalStateSpace(indices = {self.indices}, n = {self.order}, {self.ny} × {self.nu}, "
                f"d = {self.n_params}, noise = {self.noise}, Ts = {self.Ts:g} s)")


def canonical_form(model: InnovationsModel, indices=None, *, noise: bool | None = None,
                   feedthrough: bool = False) -> tuple[CanonicalStateSpace, np.ndarray]:
    """The canonical structure equivalent to ``model``, and the transform T (x_c = T x).

    Parameters
    ----------
    model : InnovationsModel
    indices : tuple of int, optional
        Observability indices; as equal as possible by default (:func:`generic_indices`).
    noise : bool, optional
        Keep K free; default: whether the model has a K.
    feedthrough : bool
        Keep D free (else D must be zero).

    Returns
    -------
    structure : CanonicalStateSpace
    T : ndarray, shape (n, n)

    Raises
    ------
    InputError
        When the rows {c_i A^k, k < ν_i} are not independent (the indices do not fit
        this system): the message gives the conditioning.
    """
    if not isinstance(model, InnovationsModel):
        raise InputTypeError(f"canonical_form takes an InnovationsModel (n4sid(...).model, "
                             f"innovations_from_control(sys)), got {type(model).__name__}", field="model")
    n, ny = model.order, model.ny
    idx = generic_indices(n, ny) if indices is None else tuple(int(v) for v in indices)
    if sum(idx) != n or len(idx) != ny:
        raise DimensionError(f"indices {idx} must be {ny} numbers summing to the order {n}", field="indices")
    rows = []
    for i, nu_i in enumerate(idx):
        r = model.C[i]
        for _ in range(nu_i):
            rows.append(r)
            r = r @ model.A
    T = np.array(rows)
    cond = np.linalg.cond(T)
    if not np.isfinite(cond) or cond > 1e12:
        raise InputError(f"the observability rows for indices {idx} are dependent (cond {cond:.2g}): this "
                         "system has other observability indices; pass indices=", field="indices")
    Ti = np.linalg.inv(T)
    A, B = T @ model.A @ Ti, T @ model.B
    noise = model.K is not None if noise is None else bool(noise)
    if not feedthrough and np.abs(model.D).max(initial=0.0) > 1e-12 * max(1.0, np.abs(model.B).max()):
        raise InputError("the model has a direct feedthrough D ≠ 0: pass feedthrough=True",
                         field="feedthrough")
    free = list(np.cumsum(idx) - 1)
    parts = [A[free].ravel(), B.ravel()]
    if noise:
        K = model.K if model.K is not None else np.zeros((n, ny))
        parts.append((T @ K).ravel())
    if feedthrough:
        parts.append(model.D.ravel())
    structure = CanonicalStateSpace(idx, model.nu, np.concatenate(parts), Ts=model.Ts, noise=noise,
                                    feedthrough=feedthrough, input_names=model.input_names,
                                    output_names=model.output_names)
    return structure, T
