"""Discrete-time SISO state-space models and exact ZOH discretization.

    x(t+1) = A x(t) + B u(t) + K e(t),    y(t) = C x(t) + D u(t) + e(t)

so G(q) = C (qI − A)⁻¹ B + D and H(q) = C (qI − A)⁻¹ K + 1 (H = 1 when K is
None: output error).

Simulation is exact and free of loops over time: in the complex Schur basis
A = Z T Zᴴ (T upper triangular) the state equations decouple into first-order
recursions solved by back substitution, each one call to scipy.signal.lfilter.
Unlike a transfer-function conversion this stays accurate for repeated or
clustered poles (integrators, sensitivity systems).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import schur
from scipy.signal import cont2discrete, lfilter, ss2tf

from idmpc import _checks
from idmpc.errors import DimensionError
from idmpc.models.convert import to_control, to_scipy

__all__ = ["StateSpaceModel", "simulate_statespace", "zoh"]


def ss_arrays(A, B, C, D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) checked and converted: finite float arrays of consistent sizes (SISO).

    Parameters
    ----------
    A, B, C, D : array_like
        The state-space matrices (n × n, n × 1, 1 × n, 1 × 1).

    Returns
    -------
    tuple of ndarray
    """
    A = _checks.matrix(A, "A")
    n = A.shape[0]
    if A.shape != (n, n):
        raise DimensionError(f"A must be square, got shape {A.shape}")
    B = _checks.matrix(np.reshape(B, (n, -1)) if np.size(B) == n else B, "B", shape=(n, 1))
    C = _checks.matrix(np.reshape(C, (1, -1)) if np.size(C) == n else C, "C", shape=(1, n))
    D = _checks.matrix(np.reshape(D, (1, 1)), "D", shape=(1, 1))
    return A, B, C, D


def zoh(A, B, C, D, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization of a continuous SISO system.

    Ad = e^{A Ts}, Bd = ∫₀^Ts e^{As} ds B (scipy's matrix-exponential method).

    Parameters
    ----------
    A, B, C, D : array_like
        The continuous system (n × n, n × 1, 1 × n, 1 × 1).
    Ts : float
        Sampling period [s].

    Returns
    -------
    tuple of ndarray
        (Ad, Bd, C, D).
    """
    Ts = _checks.positive(Ts, "Ts")
    A, B, C, D = ss_arrays(A, B, C, D)
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), Ts, method="zoh")
    return Ad, Bd, Cd, Dd


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """A discrete SISO state-space model (innovations form).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, 1)
    C : array_like, shape (1, n)
    D : array_like, shape (1, 1)
    Ts : float
        Sampling period [s].
    K : array_like, shape (n, 1), optional
        Innovations (Kalman) gain; None means H = 1 (output error).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ts: float = 1.0
    K: np.ndarray | None = None

    def __post_init__(self):
        A, B, C, D = ss_arrays(self.A, self.B, self.C, self.D)
        for name, val in (("A", A), ("B", B), ("C", C), ("D", D)):
            val.setflags(write=False)
            object.__setattr__(self, name, val)
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))
        if self.K is not None:
            K = _checks.matrix(np.reshape(self.K, (-1, 1)), "K", shape=(A.shape[0], 1))
            K.setflags(write=False)
            object.__setattr__(self, "K", K)

    @classmethod
    def from_continuous(cls, A, B, C, D, Ts: float) -> StateSpaceModel:
        """ZOH discretization of ẋ = A x + B u, y = C x + D u with period ``Ts`` [s].

        Parameters
        ----------
        A, B, C, D : array_like
            The continuous-time matrices (SISO: B (n, 1), C (1, n), D (1, 1)).
        Ts : float
            The sampling period [s].

        Returns
        -------
        StateSpaceModel
        """
        return cls(*zoh(A, B, C, D, Ts), Ts=Ts)

    @property
    def order(self) -> int:
        """n, the number of states."""
        return int(self.A.shape[0])

    def transfer_functions(self):
        """((num_G, den_G), (num_H, den_H)) in powers of q⁻¹.

        Returns
        -------
        tuple
            ((num_G, den_G), (num_H, den_H)).
        """
        num, den = ss2tf(self.A, self.B, self.C, self.D)
        if self.K is None:
            return (num[0], den), (np.array([1.0]), np.array([1.0]))
        numh, denh = ss2tf(self.A, self.K, self.C, np.ones((1, 1)))
        return (num[0], den), (numh[0], denh)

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
        """G(e^{iω}) and H(e^{iω}), each shape (n_omega,).

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        G, H : ndarray, shape (n_omega,), complex
        """
        z = np.exp(1j * np.asarray(omega, dtype=float))
        R = resolvent(self.A, z)  # (n_omega, n, n)
        g = (self.C @ R @ self.B)[:, 0, 0] + self.D[0, 0]
        if self.K is None:
            return g, np.ones_like(g)
        h = (self.C @ R @ self.K)[:, 0, 0] + 1.0
        return g, h

    def simulate(self, u, e=None) -> np.ndarray:
        """y = G(q)u + H(q)e from x(0) = 0, shape (N,).

        Parameters
        ----------
        u : array_like, shape (N,)
            The input.
        e : array_like, shape (N,), optional
            The innovations (default zero).

        Returns
        -------
        ndarray, shape (N,)
            y.
        """
        u = _checks.vector(u, "u", min_length=1)
        if e is None or self.K is None:
            y = simulate_statespace(self.A, self.B, self.C, self.D, u)
            if e is not None:
                y = y + _checks.vector(e, "e", length=u.shape[0])
            return y
        e = _checks.vector(e, "e", length=u.shape[0])
        Bw = np.hstack([self.B, self.K])
        Dw = np.hstack([self.D, np.ones((1, 1))])
        return simulate_statespace(self.A, Bw, self.C, Dw, np.column_stack([u, e]))

    def poles(self) -> np.ndarray:
        """Eigenvalues of A.

        Returns
        -------
        ndarray, complex
        """
        return np.linalg.eigvals(self.A)


def resolvent(A: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(zI − A)⁻¹ for each z.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    z : ndarray, shape (n_z,)
        Complex points (e^{iω} for a frequency response).

    Returns
    -------
    ndarray, shape (n_z, n, n)
    """

    n = A.shape[0]
    return np.linalg.inv(z[:, None, None] * np.eye(n) - A)


def simulate_statespace(A, B, C, D, u) -> np.ndarray:
    """Output of x(t+1) = A x + B u, y = C x + D u from x(0) = 0, exactly.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (p, n)
    D : ndarray, shape (p, m)
    u : ndarray, shape (N,) for m = 1 or (N, m)

    Returns
    -------
    y : ndarray, shape (N,) for p = 1, else (N, p)

    Notes
    -----
    With A = Z T Zᴴ and z = Zᴴ x, row k of z(t+1) = T z(t) + Zᴴ B u(t) reads
    z_k(t+1) = T_kk z_k(t) + [Σ_{j>k} T_kj z_j(t) + (ZᴴB u)_k(t)], a first-order
    filter of already computed signals (back substitution from k = n−1).
    """
    u2 = u.reshape(u.shape[0], -1)
    T, Z = schur(np.asarray(A, dtype=float), output="complex")
    drive = u2 @ (Z.conj().T @ B).T  # (N, n): Zᴴ B u(t)
    n, N = T.shape[0], u2.shape[0]
    z = np.zeros((n, N), dtype=complex)
    for k in range(n - 1, -1, -1):
        inp = drive[:, k] + T[k, k + 1 :] @ z[k + 1 :]
        z[k] = lfilter([0.0, 1.0], [1.0, -T[k, k]], inp)
    y = np.real((C @ Z) @ z).T + u2 @ np.asarray(D, dtype=float).T
    return y[:, 0] if y.shape[1] == 1 else y
