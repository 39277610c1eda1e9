"""Grey-box models: physical parameters θ of a continuous model, sampled by ZOH.

The user supplies θ ↦ (A_c, B_c, C_c, D_c) once. Everything else follows:
the ZOH model, its frequency response, and exact parameter sensitivities:

* ∂A_c/∂θ_i … by complex step (exact to rounding for any function written in
  plain numpy arithmetic, which accepts complex θ);
* ∂(A_d, B_d)/∂θ_i by Van Loan's block matrix exponential: with
  M = [[A_c, B_c], [0, 0]] Ts, the upper-right block of exp([[M, ∂M], [0, M]]) is
  ∂ exp(M) — exact, no finite differences;
* ∂G/∂θ_i(z) = ∂C R B + C R ∂A R B + C R ∂B + ∂D with R = (zI − A_d)⁻¹.

The noise model is output error (H = 1), as theory §3 states for the grey box.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, InputTypeError
from idmpc.models.convert import to_control, to_scipy
from idmpc.models.statespace import StateSpaceModel, resolvent, simulate_statespace, ss_arrays
from idmpc.models.zoh_sensitivity import complex_step_jacobians, zoh_with_derivatives

__all__ = ["GreyBoxModel"]


@dataclass(frozen=True, eq=False)
class GreyBoxModel:
    """Output-error grey-box model y = G(q, θ) u + e from a continuous model.

    Parameters
    ----------
    continuous : callable
        ``continuous(theta) -> (A, B, C, D)`` with shapes (n, n), (n, 1), (1, n),
        (1, 1). Must use numpy arithmetic that accepts complex ``theta`` (no
        ``abs``, ``float()`` or ``np.real``), so that sensitivities are exact.
        Must be picklable (a module-level function or a functools.partial of one)
        for parallel evaluation.
    theta : array_like, shape (d,)
        Parameter values.
    names : tuple of str
        Parameter names, length d.
    Ts : float
        Sampling period [s].
    structure : str
        Name of the structure in reports ("greybox", "dcmotor").
    """

    continuous: Callable
    theta: np.ndarray
    names: tuple[str, ...]
    Ts: float
    structure: str = "greybox"

    def __post_init__(self):
        theta = _checks.vector(self.theta, "theta", min_length=1).copy()
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)
        names = tuple(self.names)
        if len(names) != theta.shape[0]:
            raise DimensionError(f"names has {len(names)} entries but theta has {theta.shape[0]}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))

    @property
    def n_params(self) -> int:
        """d, the number of parameters."""
        return int(self.theta.shape[0])

    def with_theta(self, theta) -> GreyBoxModel:
        """The same structure with parameters ``theta``.

        Parameters
        ----------
        theta : array_like, shape (d,)
            The physical parameters.

        Returns
        -------
        GreyBoxModel
        """
        return dataclasses.replace(self, theta=theta)

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A_c, B_c, C_c, D_c) at θ, validated.

        Returns
        -------
        tuple of ndarray
            A_c (n, n), B_c (n, 1), C_c (1, n), D_c (1, 1).
        """
        try:
            mats = self.continuous(self.theta)
        except Exception as exc:
            raise InputError(f"continuous(theta) failed at theta={self.theta}: {exc}") from exc
        if not (isinstance(mats, tuple | list) and len(mats) == 4):
            raise InputTypeError("continuous(theta) must return the tuple (A, B, C, D)")
        return ss_arrays(*mats)

    def discretize(self) -> StateSpaceModel:
        """The ZOH-sampled model at θ.

        Returns
        -------
        StateSpaceModel
            With sampling period Ts.
        """
        return StateSpaceModel.from_continuous(*self.continuous_matrices(), Ts=self.Ts)

    def _continuous_derivatives(self) -> list[tuple[np.ndarray, ...]]:
        """∂(A_c, B_c, C_c, D_c)/∂θ_i by complex step, one tuple per parameter."""
        n = self.continuous_matrices()[0].shape[0]
        shapes = ((n, n), (n, 1), (1, n), (1, 1))
        return complex_step_jacobians(self.continuous, self.theta, shapes)

    def discrete_sensitivities(self) -> tuple[StateSpaceModel, list[tuple[np.ndarray, ...]]]:
        """The ZOH model and, per parameter, (∂A_d, ∂B_d, ∂C, ∂D), exactly (Van Loan).

        Returns
        -------
        model : StateSpaceModel
            The ZOH model at θ.
        derivatives : list of tuple of ndarray
            d tuples (∂A_d, ∂B_d, ∂C, ∂D).
        """
        A, B, C, D = self.continuous_matrices()
        derivs = self._continuous_derivatives()
        Ad, Bd, dd = zoh_with_derivatives(A, B, [(dA, dB) for dA, dB, _, _ in derivs], self.Ts)
        model = StateSpaceModel(Ad, Bd, C, D, Ts=self.Ts)
        return model, [(dAd, dBd, dC, dD) for (dAd, dBd), (_, _, dC, dD) in zip(dd, derivs, strict=True)]

    def transfer_functions(self):
        """((num_G, den_G), (1, 1)) in powers of q⁻¹ of the ZOH model (output error).

        Returns
        -------
        tuple
            ((num_G, den_G), (num_H, den_H)) of q⁻¹ coefficients.
        """
        return self.discretize().transfer_functions()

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

    def freqresp(self, omega) -> tuple[np.ndarray, np.ndarray]:
        """G(e^{iω}) and H(e^{iω}) = 1, each shape (n_omega,).

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        G, H : ndarray, shape (n_omega,), complex
        """
        return self.discretize().freqresp(omega)

    def sensitivity(self, omega) -> tuple[np.ndarray, np.ndarray]:
        """∂G/∂θ and ∂H/∂θ (zero) at e^{iω}, each shape (n_omega, d).

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        dG, dH : ndarray, shape (n_omega, d), complex
        """
        model, derivs = self.discrete_sensitivities()
        z = np.exp(1j * np.asarray(omega, dtype=float))
        R = resolvent(model.A, z)
        RB = R @ model.B  # (n_omega, n, 1)
        CR = model.C @ R  # (n_omega, 1, n)
        cols = []
        for dA, dB, dC, dD in derivs:
            dg = (dC @ RB + CR @ dA @ RB + CR @ dB)[:, 0, 0] + dD[0, 0]
            cols.append(dg)
        dG = np.column_stack(cols)
        return dG, np.zeros_like(dG)

    def simulate(self, u, e=None) -> np.ndarray:
        """y = G(q)u + e from rest, shape (N,).

        Parameters
        ----------
        u : array_like, shape (N,)
            The input.
        e : array_like, shape (N,), optional
            The noise added to the output.

        Returns
        -------
        ndarray, shape (N,)
            y.
        """
        return self.discretize().simulate(u, e)

    def residuals(self, y, u) -> np.ndarray:
        """ε = y − G(q, θ) u, shape (N,).

        Parameters
        ----------
        y, u : array_like, shape (N,)
            The measured output and input.

        Returns
        -------
        ndarray, shape (N,)
            ε.
        """
        y = _checks.vector(y, "y")
        u = _checks.vector(u, "u", length=y.shape[0])
        return y - self.discretize().simulate(u)

    def residual_jacobian(self, y, u) -> tuple[np.ndarray, np.ndarray]:
        """ε and ∂ε/∂θ = −∂ŷ/∂θ, shapes (N,), (N, d).

        ∂ŷ/∂θ_i is the output of the sensitivity system
        ``[x; ∂x](t+1) = [[A, 0], [∂A, A]] [x; ∂x] + [B; ∂B] u``, ``∂ŷ = [∂C, C][x; ∂x] + ∂D u``,
        simulated exactly (Schur back substitution, see :func:`simulate_statespace`).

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
        y = _checks.vector(y, "y")
        u = _checks.vector(u, "u", length=y.shape[0])
        model, derivs = self.discrete_sensitivities()
        eps = y - model.simulate(u)
        n = model.order
        cols = []
        for dA, dB, dC, dD in derivs:
            Aa = np.block([[model.A, np.zeros((n, n))], [dA, model.A]])
            Ba = np.vstack([model.B, dB])
            Ca = np.hstack([dC, model.C])
            cols.append(-simulate_statespace(Aa, Ba, Ca, dD, u))
        return eps, np.column_stack(cols)

    def check_predictor(self) -> None:
        """Output error: the predictor is G itself; nothing to check beyond finiteness."""

    def __repr__(self) -> str:
        pars = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.names, self.theta, strict=True))
        return f"GreyBoxModel({pars}, Ts={self.Ts})"
