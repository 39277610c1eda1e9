"""Multivariable grey-box models: physical parameters of a continuous model, sampled exactly.

The user writes θ ↦ (A_c, B_c, C_c, D_c) once, with any numbers of states, inputs and
outputs. The model is its zero-order-hold sampling (exact, e^{A_c Ts}); the derivatives
that prediction-error identification needs are exact too: ∂(A_c, …)/∂θ by complex step and
∂(A_d, B_d) by Van Loan's block exponential (:mod:`idmpc.models.zoh_sensitivity`).
The noise model is output error (K = None), or a free innovations gain K (``noise=True``:
its n·ny entries follow the physical parameters in θ) for disturbances the physics does
not describe.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, InputTypeError
from idmpc.models.innovations import InnovationsModel
from idmpc.models.zoh_sensitivity import complex_step_jacobians, zoh_with_derivatives

__all__ = ["MIMOGreyBox"]


@dataclass(frozen=True, eq=False)
class MIMOGreyBox:
    """y = G(q, θ) u + H(q, θ) e from a continuous multivariable model.

    Parameters
    ----------
    continuous : callable
        ``continuous(theta_physical) -> (A, B, C, D)`` with shapes (n, n), (n, nu), (ny, n),
        (ny, nu), written in numpy arithmetic that accepts a complex θ (exact
        sensitivities); picklable (a module-level function or a functools.partial of one)
        for parallel runs.
    theta : array_like, shape (d,)
        The physical parameters, followed by K's n·ny entries (row-major) when ``noise``.
    names : tuple of str
        Names of the physical parameters (K's are named k[i,j]).
    Ts : float
        Sampling period [s].
    noise : bool
        Estimate an innovations gain K (True) or assume output error.
    input_names, output_names : tuple of str, optional
    noise_covariance : array_like, shape (ny, ny), optional
        Λ, the innovations' covariance (the information and a simulated experiment read it).
    """

    continuous: Callable
    theta: np.ndarray
    names: tuple
    Ts: float
    noise: bool = False
    input_names: tuple | None = None
    output_names: tuple | None = None
    noise_covariance: np.ndarray | None = None   # Λ of the innovations at θ₀ (checked by matrices())

    def __post_init__(self):
        if not callable(self.continuous):
            raise InputTypeError("continuous must be a function theta -> (A, B, C, D)", field="continuous")
        theta = _checks.vector(self.theta, "theta", min_length=1).copy()
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))
        physical = tuple(self.names)
        n, ny = self._sizes(theta[: len(physical)])
        expected = len(physical) + (n * ny if self.noise else 0)
        if theta.size != expected:
            raise DimensionError(f"theta has {theta.size} entries; {len(physical)} named physical "
                                 f"parameters{' and ' + str(n * ny) + ' entries of K' if self.noise else ''} "
                                 f"make {expected}", field="theta")
        object.__setattr__(self, "names", physical)

    # ------------------------------------------------------------------ facts
    def _continuous(self, physical):
        try:
            mats = self.continuous(physical)
        except Exception as exc:
            raise InputError(f"continuous(theta) failed at theta={physical}: {type(exc).__name__}: {exc}",
                             field="continuous") from exc
        if not (isinstance(mats, tuple | list) and len(mats) == 4):
            raise InputTypeError("continuous(theta) must return the tuple (A, B, C, D)", field="continuous")
        A, B, C, D = (np.asarray(m) for m in mats)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape[0] != A.shape[0] \
                or C.ndim != 2 or C.shape[1] != A.shape[0] or D.shape != (C.shape[0], B.shape[1]):
            raise DimensionError(f"continuous(theta) returned shapes {A.shape}, {B.shape}, {C.shape}, "
                                 f"{D.shape}; need (n, n), (n, nu), (ny, n), (ny, nu)", field="continuous")
        return A, B, C, D

    def _sizes(self, physical) -> tuple[int, int]:
        A, _, C, _ = self._continuous(physical)
        return A.shape[0], C.shape[0]

    @property
    def physical(self) -> np.ndarray:
        """The physical parameters (θ without K)."""
        return self.theta[: len(self.names)]

    @property
    def n_params(self) -> int:
        """d, physical parameters plus K's entries."""
        return int(self.theta.size)

    @property
    def all_names(self) -> tuple[str, ...]:
        """Names of every entry of θ."""
        if not self.noise:
            return self.names
        n, ny = self._sizes(self.physical)
        return self.names + tuple(f"k[{r + 1},{c + 1}]" for r in range(n) for c in range(ny))

    def with_theta(self, theta) -> MIMOGreyBox:
        """The same structure with parameters ``theta``.

        Parameters
        ----------
        theta : array_like, shape (d,)
            The physical parameters.

        Returns
        -------
        MIMOGreyBox
        """
        return dataclasses.replace(self, theta=theta)

    # --------------------------------------------------------------- matrices
    def _noise_gain(self, n: int, ny: int):
        return self.theta[len(self.names):].reshape(n, ny) if self.noise else None

    def matrices(self) -> InnovationsModel:
        """The ZOH-sampled model at θ.

        Returns
        -------
        InnovationsModel
        """
        A, B, C, D = (np.asarray(m, dtype=float) for m in self._continuous(self.physical))
        Ad, Bd, _ = zoh_with_derivatives(A, B, [], self.Ts)
        return InnovationsModel(Ad, Bd, C, D, K=self._noise_gain(A.shape[0], C.shape[0]), Ts=self.Ts,
                                input_names=self.input_names, output_names=self.output_names,
                                noise_covariance=self.noise_covariance)

    def derivatives(self) -> list[tuple]:
        """Per parameter, (∂A_d, ∂B_d, ∂C, ∂D, ∂K), exactly.

        Returns
        -------
        list of tuple of ndarray
            d tuples (∂A_d, ∂B_d, ∂C, ∂D, ∂K).
        """
        A, B, C, D = (np.asarray(m, dtype=float) for m in self._continuous(self.physical))
        n, ny = A.shape[0], C.shape[0]
        shapes = (A.shape, B.shape, C.shape, D.shape)
        dc = complex_step_jacobians(self.continuous, np.asarray(self.physical, dtype=float), shapes)
        _, _, dd = zoh_with_derivatives(A, B, [(dA, dB) for dA, dB, _, _ in dc], self.Ts)
        zero_k = np.zeros((n, ny)) if self.noise else None
        out = [(dAd, dBd, dC, dD, zero_k) for (dAd, dBd), (_, _, dC, dD) in zip(dd, dc, strict=True)]
        if self.noise:
            for i in range(n * ny):
                dK = np.zeros(n * ny)
                dK[i] = 1.0
                out.append((np.zeros((n, n)), np.zeros_like(B), np.zeros_like(C), np.zeros_like(D),
                            dK.reshape(n, ny)))
        return out

    def __repr__(self) -> str:
        pars = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.names, self.physical, strict=True))
        return f"MIMOGreyBox({pars}, Ts={self.Ts}{', noise' if self.noise else ''})"
