"""Discrete multivariable state-space models in innovations form.

    x(t+1) = A x(t) + B u(t) + K e(t),    y(t) = C x(t) + D u(t) + e(t),   cov e = Λ

with nu inputs, ny outputs and n states, so that G(q) = C (qI − A)⁻¹ B + D and
H(q) = C (qI − A)⁻¹ K + I (H = I when K is None: output error). This is the form every
multivariable structure of idmpc (the canonical state space, grey boxes, ARX) is turned
into to be simulated, predicted, identified and handed to scipy or python-control.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigvals

from idmpc import _checks
from idmpc.errors import DimensionError, InputError, UnsupportedError
from idmpc.models.state_filter import predictor_sensitivities, state_filter
from idmpc.models.statespace import resolvent

__all__ = ["InnovationsModel", "frequency_sensitivities", "innovations_from_control"]


def _mat(value, name: str, shape: tuple[int, int]) -> np.ndarray:
    arr = _checks.matrix(np.reshape(value, shape) if np.size(value) == shape[0] * shape[1] else value,
                         name, shape=shape)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class InnovationsModel:
    """A discrete state-space model with nu inputs and ny outputs, in innovations form.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, nu)
    C : array_like, shape (ny, n)
    D : array_like, shape (ny, nu)
    K : array_like, shape (n, ny), optional
        Innovations (Kalman) gain; None means H = I (output error).
    Ts : float
        Sampling period [s].
    noise_covariance : array_like, shape (ny, ny), optional
        Λ = cov e, symmetric positive semidefinite; None when unknown.
    input_names, output_names : tuple of str, optional
        Channel names (default u1 … / y1 …).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray | None = None
    Ts: float = 1.0
    noise_covariance: np.ndarray | None = None
    input_names: tuple | None = None
    output_names: tuple | None = None

    def __post_init__(self):
        A = _checks.matrix(self.A, "A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise DimensionError(f"A must be square, got shape {A.shape}", field="A")
        B = _checks.matrix(self.B, "B")
        if B.ndim != 2 or B.shape[0] != n:
            raise DimensionError(f"B must have n = {n} rows (one column per input), got shape "
                                 f"{B.shape}", field="B")
        C = _checks.matrix(self.C, "C")
        if C.shape[1] != n:
            raise DimensionError(f"C must have n = {n} columns (one row per output), got shape "
                                 f"{C.shape}", field="C")
        nu, ny = B.shape[1], C.shape[0]
        for name, val, shape in (("A", A, (n, n)), ("B", B, (n, nu)), ("C", C, (ny, n)),
                                 ("D", self.D, (ny, nu))):
            object.__setattr__(self, name, _mat(val, name, shape))
        if self.K is not None:
            object.__setattr__(self, "K", _mat(self.K, "K", (n, ny)))
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))
        if self.noise_covariance is not None:
            L = _mat(self.noise_covariance, "noise_covariance", (ny, ny))
            if not np.allclose(L, L.T, rtol=1e-10, atol=1e-14 * max(1.0, np.abs(L).max())):
                raise InputError("noise_covariance Λ must be symmetric", field="noise_covariance")
            if np.linalg.eigvalsh(0.5 * (L + L.T))[0] < -1e-12 * max(1.0, np.abs(L).max()):
                raise InputError("noise_covariance Λ must be positive semidefinite (an eigenvalue is "
                                 f"{np.linalg.eigvalsh(L)[0]:.3g})", field="noise_covariance")
            object.__setattr__(self, "noise_covariance", L)
        for field, count, stem in (("input_names", nu, "u"), ("output_names", ny, "y")):
            names = getattr(self, field)
            names = tuple(f"{stem}{i + 1}" for i in range(count)) if names is None else tuple(names)
            if len(names) != count:
                raise DimensionError(f"{field} has {len(names)} names for {count} channels", field=field)
            object.__setattr__(self, field, names)

    # ------------------------------------------------------------------ facts
    @property
    def order(self) -> int:
        """n, the number of states."""
        return int(self.A.shape[0])

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    def poles(self) -> np.ndarray:
        """Eigenvalues of A.

        Returns
        -------
        ndarray, complex
        """
        return np.linalg.eigvals(self.A)

    def zeros(self) -> np.ndarray:
        """Finite transmission zeros of G (square systems): the z where the Rosenbrock
        pencil [[A − zI, B], [C, D]] loses rank.

        Returns
        -------
        ndarray, complex
        """
        if self.nu != self.ny:
            raise UnsupportedError(f"transmission zeros are computed for square systems; G is "
                                   f"{self.ny} × {self.nu}")
        n = self.order
        M = np.block([[self.A, self.B], [self.C, self.D]])
        E = np.zeros_like(M)
        E[:n, :n] = np.eye(n)
        z = eigvals(M, E)
        return z[np.isfinite(z) & (np.abs(z) < 1e12)]

    def with_noise(self, K=None, noise_covariance=None) -> InnovationsModel:
        """The same G with another noise model (K) and Λ.

        Parameters
        ----------
        K : array_like, shape (n, ny), optional
            The Kalman gain (None: output error).
        noise_covariance : array_like, shape (ny, ny), optional
            Λ.

        Returns
        -------
        InnovationsModel
        """
        return dataclasses.replace(self, K=K, noise_covariance=noise_covariance)

    def predictor_poles(self) -> np.ndarray:
        """Eigenvalues of A − K C (those of A for output error): the predictor is stable
        when all lie inside the unit circle.

        Returns
        -------
        ndarray, complex
        """
        if self.K is None:
            return self.poles()
        return np.linalg.eigvals(self.A - self.K @ self.C)

    # -------------------------------------------------------------- responses
    def freqresp(self, omega) -> tuple[np.ndarray, np.ndarray]:
        """G(e^{iω}) and H(e^{iω}).

        Parameters
        ----------
        omega : array_like, shape (n_omega,)
            Frequencies [rad/sample].

        Returns
        -------
        G : ndarray, shape (n_omega, ny, nu)
        H : ndarray, shape (n_omega, ny, ny)
        """
        z = np.exp(1j * np.asarray(omega, dtype=float).reshape(-1))
        R = resolvent(self.A, z)
        G = self.C @ R @ self.B + self.D
        if self.K is None:
            return G, np.broadcast_to(np.eye(self.ny, dtype=complex), (z.size, self.ny, self.ny)).copy()
        return G, self.C @ R @ self.K + np.eye(self.ny)

    def simulate(self, u, e=None, x0=None) -> np.ndarray:
        """y = G(q) u + H(q) e from x(0) = x0 (zero by default), exactly.

        Parameters
        ----------
        u : array_like, shape (N, nu) (or (N,) for one input)
        e : array_like, shape (N, ny), optional
            Innovations; none by default.
        x0 : array_like, shape (n,), optional

        Returns
        -------
        ndarray, shape (N, ny)
        """
        U = self._inputs(u)
        drive = U @ self.B.T
        E = None
        if e is not None:
            E = np.asarray(e, dtype=float).reshape(U.shape[0], -1)
            if E.shape[1] != self.ny or not np.all(np.isfinite(E)):
                raise DimensionError(f"e must be finite, shape (N, {self.ny}), got {np.shape(e)}",
                                     field="e")
            if self.K is not None:
                drive = drive + E @ self.K.T
        x = state_filter(self.A, drive, None if x0 is None else self._state(x0))
        y = x @ self.C.T + U @ self.D.T
        return y if E is None else y + E

    def predict(self, y, u, x0=None) -> np.ndarray:
        """One-step-ahead predictions ŷ(t | t−1), shape (N, ny) (the simulation for output
        error), from x̂(0) = x0.

        Parameters
        ----------
        y : array_like, shape (N, ny)
            The measured outputs.
        u : array_like, shape (N, nu)
            The inputs.
        x0 : array_like, shape (n,), optional
            The initial state (default zero).

        Returns
        -------
        ndarray, shape (N, ny)
            ŷ(t | t−1).
        """
        U = self._inputs(u)
        Y = np.asarray(y, dtype=float).reshape(U.shape[0], -1)
        if Y.shape[1] != self.ny:
            raise DimensionError(f"y has {Y.shape[1]} outputs, the model {self.ny}", field="y")
        x0 = None if x0 is None else self._state(x0)
        return predictor_sensitivities(self, [], Y, U, x0)[0]

    def _inputs(self, u) -> np.ndarray:
        U = np.asarray(u, dtype=float)
        U = U.reshape(-1, 1) if U.ndim == 1 else U
        if U.ndim != 2 or U.shape[1] != self.nu:
            raise DimensionError(f"u must have {self.nu} columns (one per input), got shape {np.shape(u)}",
                                 field="u")
        if not np.all(np.isfinite(U)):
            raise InputError("u has non-finite values", field="u")
        return U

    def _state(self, x0) -> np.ndarray:
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.order or not np.all(np.isfinite(x0)):
            raise DimensionError(f"x0 must be {self.order} finite values, got {x0}", field="x0")
        return x0

    # ---------------------------------------------------------------- interop
    def to_control(self, which: str = "G"):
        """G (or H, or [G H] with ``which="GH"``) as a python-control StateSpace with dt = Ts.

        Parameters
        ----------
        which : {"G", "H", "GH"}
            The system.

        Returns
        -------
        control.StateSpace
        """
        try:
            import control  # optional dependency
        except ImportError:  # pragma: no cover
            raise UnsupportedError("python-control is not installed: pip install 'idmpc[control]'") from None
        K = self.K if self.K is not None else np.zeros((self.order, self.ny))
        mats = {"G": (self.B, self.D), "H": (K, np.eye(self.ny)),
                "GH": (np.hstack([self.B, K]), np.hstack([self.D, np.eye(self.ny)]))}
        if which not in mats:
            raise InputError(f"which must be 'G', 'H' or 'GH', got {which!r}", field="which")
        B, D = mats[which]
        return control.ss(self.A, B, self.C, D, self.Ts)

    def to_scipy(self):
        """G as a ``scipy.signal.StateSpace`` with dt = Ts.

        Returns
        -------
        scipy.signal.StateSpace
        """
        import scipy.signal as ss

        return ss.StateSpace(self.A, self.B, self.C, self.D, dt=self.Ts)

    def to_dict(self) -> dict:
        """The model as JSON-ready data (:meth:`from_dict` reads it back).

        Returns
        -------
        dict
            The structure's name, Ts and the matrices, JSON-ready.
        """
        return {"structure": "innovations", "Ts": self.Ts, "A": self.A.tolist(), "B": self.B.tolist(),
                "C": self.C.tolist(), "D": self.D.tolist(),
                "K": None if self.K is None else self.K.tolist(),
                "noise_covariance": None if self.noise_covariance is None else self.noise_covariance.tolist(),
                "input_names": list(self.input_names), "output_names": list(self.output_names)}

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "model") -> InnovationsModel:
        """The model :meth:`to_dict` wrote.

        Parameters
        ----------
        d : dict
        where : str
            Where the data came from, for messages.

        Returns
        -------
        InnovationsModel
        """
        try:
            return cls(d["A"], d["B"], d["C"], d["D"], K=d.get("K"), Ts=d["Ts"],
                       noise_covariance=d.get("noise_covariance"), input_names=d.get("input_names"),
                       output_names=d.get("output_names"))
        except (KeyError, TypeError) as exc:
            raise InputError(f"{where}: not an innovations model written by idmpc ({type(exc).__name__}: "
                             f"{exc})", field=where) from None

    def __repr__(self) -> str:
        noise = "output error" if self.K is None else "innovations"
        return (f"InnovationsModel(n = {self.order}, {self.ny} × {self.nu}, {noise}, Ts = {self.Ts:g} s)")


def innovations_from_control(system, Ts: float | None = None, K=None) -> InnovationsModel:
    """An :class:`InnovationsModel` from a discrete python-control or scipy state-space
    system (any number of inputs and outputs).

    Parameters
    ----------
    system : control.StateSpace, control.TransferFunction or scipy.signal.StateSpace
        Discrete time (a continuous system is refused: sample it first).
    Ts : float, optional
        The period when the system's timebase is unspecified (dt True/None).
    K : array_like, optional
        An innovations gain to attach.

    Returns
    -------
    InnovationsModel
    """
    mod = type(system).__module__.split(".")[0]
    if mod == "control":
        import control  # optional dependency

        sys = control.ss(system)
        A, B, C, D, dt = sys.A, sys.B, sys.C, sys.D, sys.dt
    elif mod == "scipy" and hasattr(system, "to_ss"):
        sys = system.to_ss()
        A, B, C, D, dt = sys.A, sys.B, sys.C, sys.D, getattr(system, "dt", None)
    else:
        raise InputError(f"expected a python-control or scipy.signal system, got {type(system).__name__}",
                         field="system")
    if dt == 0 or (dt is None and mod == "scipy"):
        raise InputError("the system is continuous-time; sample it first (control.c2d or "
                         "scipy.signal.cont2discrete)", field="system")
    period = dt if isinstance(dt, float | int) and not isinstance(dt, bool) else None
    if period is None and Ts is None:
        raise InputError("the system's timebase is unspecified (dt = True/None): pass Ts=", field="Ts")
    if period is not None and Ts is not None and abs(period - Ts) > 1e-9 * Ts:
        raise InputError(f"the system says dt = {period:g} s but Ts = {Ts:g} s was given", field="Ts")
    return InnovationsModel(A, B, C, D, K=K, Ts=float(period if period is not None else Ts))


def frequency_sensitivities(structure, omega) -> tuple[np.ndarray, np.ndarray]:
    """∂G/∂θ and ∂H/∂θ at e^{iω} of a multivariable structure, exactly.

    With R = (zI − A)⁻¹: ∂G = ∂C R B + C R ∂A R B + C R ∂B + ∂D and
    ∂H = ∂C R K + C R ∂A R K + C R ∂K (H = I + C R K).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        Anything with ``matrices()`` and ``derivatives()``.
    omega : array_like, shape (n_omega,)
        Frequencies [rad/sample].

    Returns
    -------
    dG : ndarray, shape (n_omega, ny, nu, d)
    dH : ndarray, shape (n_omega, ny, ny, d)
        Zero for output-error structures.
    """
    m = structure.matrices()
    z = np.exp(1j * np.asarray(omega, dtype=float).reshape(-1))
    R = resolvent(m.A, z)
    K = m.K if m.K is not None else np.zeros((m.order, m.ny))
    RB, RK, CR = R @ m.B, R @ K, m.C @ R
    dG, dH = [], []
    for dA, dB, dC, dD, dK in structure.derivatives():
        dK = np.zeros_like(K) if dK is None else dK
        dG.append(dC @ RB + CR @ dA @ RB + CR @ dB + dD)
        dH.append(dC @ RK + CR @ dA @ RK + CR @ dK)
    return np.stack(dG, axis=-1), np.stack(dH, axis=-1)
