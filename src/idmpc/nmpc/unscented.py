"""A second estimator where linearization fails: the square-root unscented (cubature) Kalman
filter, behind the EKF's interface (``initial_state``, ``update``, ``measure``, ``split``).

The EKF propagates the mean through f and the covariance through its Jacobian at the mean;
on an exothermic reactor measured through one state, an Arrhenius rate exp(−E/RT) seen only
through the concentration is far from linear over the covariance's spread. The unscented
filter propagates 2n sigma points x̂ ± √n · S e_i (S Sᵀ = P; the cubature rule: equal
weights 1/(2n), exact for the mean and covariance of any quadratic f, never a negative weight)
through the model itself:

    X_i⁻ = F(x̂ + √n S e_i, u),   x̂⁻ = mean X_i⁻,   S⁻ = tria([X⁻ − x̂⁻] / √(2n), √W)
    Y_i = h(x̂⁻ + √n S⁻ e_i),   Syy = tria([Y − ŷ] / √(2n), √V),   Pxy = Σ w (X − x̂⁻)(Y − ŷ)ᵀ
    K = Pxy (Syy Syyᵀ)⁻¹,   x̂ = x̂⁻ + K (y − ŷ),   S = tria([X − x̂⁻ − K (Y − ŷ)] / √(2n), K √V)

where tria(A) is the lower-triangular factor of A Aᵀ from a QR decomposition: the covariance
is carried as its square root, so it stays symmetric positive semidefinite in floating point
whatever the conditioning (the square-root form). On a linear plant it is the Kalman filter.

The prediction F integrates the plant over one sample with RK4 (``substeps``) or, for a
stiff plant, with CVODES' adaptive BDF steps (``integrator="cvodes"``): as accurately as
the plant needs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idmpc import _checks
from idmpc._jit import numba_available
from idmpc.errors import DivergenceError, InputError, NotFiniteError, UnsupportedError
from idmpc.nmpc.discretize import INTEGRATORS, cvodes_function, rk4_function
from idmpc.nmpc.estimate import EstimateState, ExtendedKalmanFilter
from idmpc.nmpc.filter_checks import plausible, update_inputs
from idmpc.nmpc.kernel_cache import compile_progress, compiled_module, load_kernel
from idmpc.nmpc.records import PLAN_BOUND

__all__ = ["UnscentedKalmanFilter"]

# the cubature points' predictions (the EKF's exact ZOH of the linearization at the estimate is
# not written for each point)
PREDICTIONS = tuple(i for i in INTEGRATORS if i != "zoh")



def tria(A: np.ndarray) -> np.ndarray:
    """Lower-triangular L with L Lᵀ = A Aᵀ (QR of Aᵀ), diagonal made nonnegative."""
    r = np.linalg.qr(A.T, mode="r")
    L = r.T[: A.shape[0], : A.shape[0]]
    return L * np.where(np.diag(L) < 0, -1.0, 1.0)[None, :]


class UnscentedKalmanFilter:
    """Square-root unscented (cubature) Kalman filter for a plant measuring some states or
    its output map (see the module docstring).

    Parameters
    ----------
    plant, Ts, measured, measurement_noise, process_noise, disturbance, disturbance_noise
        As :class:`~idmpc.nmpc.estimate.ExtendedKalmanFilter` (the same model, noise and
        offset-free settings).
    substeps : int
        RK4 substeps of the prediction (``integrator="rk4"``).
    integrator : {"rk4", "cvodes"}
        The prediction's integration: fixed RK4 steps, or CVODES' adaptive implicit steps
        (stiff plants; relative tolerance 1e-8).
    compiled : "auto", True or False
        Run the update compiled (``ukf_update`` in the plant's generated module: the same
        formulas, a Householder QR of its own; RK4 and measured states only). "auto": when
        numba is available and the settings allow it.
    """

    def __init__(self, plant, Ts: float, measured, measurement_noise, *, process_noise=None,
                 substeps: int = 2, integrator: str = "rk4", disturbance: str = "none",
                 disturbance_noise=None, compiled="auto"):
        if integrator not in PREDICTIONS:
            raise InputError(f"integrator must be one of {', '.join(PREDICTIONS)} for the unscented "
                             f"filter, got {integrator!r}"
                             + (" (the exact ZOH is the EKF's)" if integrator == "zoh" else ""),
                             field="integrator")
        # the measurement model, the noise and the disturbance augmentation are the EKF's
        self._model = ExtendedKalmanFilter(plant, Ts, measured, measurement_noise, integrator=integrator,
                                           process_noise=process_noise, substeps=substeps, compiled=False,
                                           disturbance=disturbance,
                                           disturbance_noise=disturbance_noise)
        m = self._model
        self.plant, self.model_plant, self.n_states = m.plant, m.model_plant, m.n_states
        self.disturbance, self.Ts, self.ny, self.H = m.disturbance, m.Ts, m.ny, m.H
        self.measured = m.measured            # the measured states' indices (none: the outputs)
        self.sigma_v, self.sigma_w, self.V, self.W = m.sigma_v, m.sigma_w, m.V, m.W
        self.integrator = integrator
        n = self.plant.n
        self._F = self._prediction(_checks.integer(substeps, "substeps", minimum=1)).map(2 * n)
        self._sqrtW, self._sqrtV = np.diag(self.sigma_w), np.diag(self.sigma_v)
        # the cubature points' directions ±√n e_i
        self._xi = np.sqrt(n) * np.hstack([np.eye(n), -np.eye(n)])
        self._substeps = int(substeps)
        self.compiled = self._compiled_mode(compiled)
        self._mod = None
        if self.compiled:
            self._setup_compiled()

    def _compiled_mode(self, compiled) -> bool:
        """Whether the update runs compiled ("auto": when it can)."""
        if compiled not in ("auto", True, False):
            raise InputError(f"compiled must be 'auto', True or False, got {compiled!r}", field="compiled")
        why = ("numba is not available" if not numba_available() else
               "integrator = 'cvodes' runs in Python" if self.integrator != "rk4" else
               "measured = 'output' runs in Python" if self._model.output_map else "")
        if compiled is True and why:
            raise InputError(f"compiled: {why} (compiled = 'auto' or False)", field="compiled")
        return compiled is not False and not why

    def _setup_compiled(self) -> None:
        """The plant's generated module (its ``rhs`` and ``ukf_update``) and the update's buffer."""
        p, n, ny = self.plant, self.plant.n, self.ny
        self._mod = mod = load_kernel(p, self._substeps, n)
        self._compile_pending = not compiled_module(mod, "ukf_update")
        par = np.array([float(p.parameters[name]) for name in mod.PARAMETERS])
        # ukf_update's layout: x, S, sw, sv, par, xo, So, K, then its scratch
        sizes = [n, n * n, n, ny, par.size, n, n * n, n * ny,
                 2 * n * n, 2 * n * n, 2 * n * ny, 3 * n * n, 3 * n * n, ny * ny, n, n, n, n, n, n]
        self._fb = np.zeros(sum(sizes))
        off = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self._fb[off[2]:off[3]] = self.sigma_w
        self._fb[off[3]:off[4]] = self.sigma_v
        self._fb[off[4]:off[5]] = par
        self._slots = {"x": slice(off[0], off[1]), "S": slice(off[1], off[2]), "xo": slice(off[5], off[6]),
                       "So": slice(off[6], off[7]), "K": slice(off[7], off[8])}
        self._npar = par.size
        self._idx = np.asarray(self._model.measured, dtype=np.int64)

    def compiled_arguments(self) -> dict:
        """The compiled update's data, as another target stores it (copies): as
        :meth:`ExtendedKalmanFilter.compiled_arguments`, with ``offsets`` of x, S, xo, So
        (the covariance carried as its lower-triangular square root), ``substeps`` and
        ``entry`` = "ukf_update".

        Returns
        -------
        dict

        Raises
        ------
        UnsupportedError
            The filter does not run compiled.
        """
        if self._mod is None:
            raise UnsupportedError("this unscented filter runs in Python (numba missing, integrator = "
                                   "'cvodes' or an output map): it has no compiled update to export",
                                   field="estimator")
        fb, sl = self._fb.copy(), self._slots
        fb[sl["x"]], fb[sl["S"]] = 0.0, 0.0
        return {"fb": fb, "offsets": {"x": sl["x"].start, "P": sl["S"].start, "xo": sl["xo"].start,
                                      "Po": sl["So"].start},
                "idx": self._idx.copy(), "Ts": float(self.Ts), "npar": int(self._npar),
                "substeps": self._substeps, "module": Path(self._mod.__file__), "entry": "ukf_update"}

    def _compiled_update(self, est: EstimateState, u, y) -> EstimateState | None:
        n, ny = self.plant.n, self.ny
        fb, sl = self._fb, self._slots
        fb[sl["x"]] = est.x
        fb[sl["S"]] = (est.S if est.S is not None else _sqrt(est.P)).ravel()
        with compile_progress(f"the unscented filter for plant {self.plant.name!r}", self._compile_pending):
            code = self._mod.ukf_update(fb, self._idx, u, y, est.k > 0, self.Ts, self._npar, self._substeps)
        self._compile_pending = False
        if code == 1:
            raise NotFiniteError(f"y must be finite numbers, got {y}", field="y")
        S = fb[sl["So"]].reshape(n, n).copy()
        return EstimateState(fb[sl["xo"]].copy(), S @ S.T, est.k + 1, fb[sl["K"]].reshape(n, ny).copy(), S)

    def _prediction(self, substeps: int):
        """CasADi Function F(x, u): the state one sample later."""
        if self.integrator == "rk4":
            return rk4_function(self.plant, self.Ts, substeps)
        return cvodes_function(self.plant, self.Ts)

    def initial_state(self, x0, P0=None) -> EstimateState:
        """As the EKF's, with the prior's square root.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The prior mean.
        P0 : array_like, shape (n, n), optional
            The prior covariance.

        Returns
        -------
        EstimateState
        """
        est = self._model.initial_state(x0, P0)
        return EstimateState(est.x, est.P, 0, None, _sqrt(est.P))

    def _points(self, x, S) -> np.ndarray:
        return x[:, None] + S @ self._xi

    def predict(self, est: EstimateState, u) -> EstimateState:
        """x̂_{k|k−1} and its square root from x̂_{k−1|k−1} and the input applied in between.

        Parameters
        ----------
        est : EstimateState
            x̂_{k−1|k−1} and its square root.
        u : array_like, shape (m,)
            The input applied between the samples.

        Returns
        -------
        EstimateState
        """
        n = self.plant.n
        S = est.S if est.S is not None else _sqrt(est.P)
        X = np.asarray(self._F(self._points(est.x, S), np.tile(np.reshape(u, (-1, 1)), (1, 2 * n))))
        x = X.mean(axis=1)
        Sp = tria(np.hstack([(X - x[:, None]) / np.sqrt(2 * n), self._sqrtW]))
        return EstimateState(x, Sp @ Sp.T, est.k, est.gain, Sp)

    def _measure_points(self, X, u) -> np.ndarray:
        """h at the columns of X (ny × 2n), under the acting input u."""
        if self._model._h is None:
            return self.H @ X
        u = self._model.acting_input(u)
        return np.asarray(self._model._h.map(X.shape[1])(X, np.tile(u[:, None], (1, X.shape[1])))[0])

    def correct(self, est: EstimateState, y, u=None) -> EstimateState:
        """x̂_{k|k} and its square root from the prediction and the measurement y (ny,).

        Parameters
        ----------
        est : EstimateState
            The prediction.
        y : array_like, shape (ny,)
            The measurement.
        u : array_like, shape (m,), optional
            The input acting when y was taken (required by outputs y = h(x, u)).

        Returns
        -------
        EstimateState
        """
        y = np.asarray(y, dtype=float).reshape(-1)
        n = self.plant.n
        S = est.S if est.S is not None else _sqrt(est.P)
        X = self._points(est.x, S)
        Y = self._measure_points(X, u)
        y_hat = Y.mean(axis=1)
        Xc, Yc = (X - est.x[:, None]) / np.sqrt(2 * n), (Y - y_hat[:, None]) / np.sqrt(2 * n)
        Syy = tria(np.hstack([Yc, self._sqrtV]))
        # K = Pxy (Syy Syyᵀ)⁻¹ by two triangular solves
        K = np.linalg.solve(Syy.T, np.linalg.solve(Syy, (Xc @ Yc.T).T)).T
        x = est.x + K @ (y - y_hat)
        Sn = tria(np.hstack([Xc - K @ Yc, K @ self._sqrtV]))
        return EstimateState(x, Sn @ Sn.T, est.k + 1, K, Sn)

    def update(self, est: EstimateState, u_prev, y) -> EstimateState:
        """One sample, as :meth:`ExtendedKalmanFilter.update` (predict unless first, correct).

        Parameters
        ----------
        est : EstimateState
            The last estimate.
        u_prev : array_like, shape (m,)
            The input applied since the last update.
        y : array_like, shape (ny,)
            The measurement.

        Returns
        -------
        EstimateState
        """
        u, y = update_inputs(self, u_prev, y)
        try:
            with np.errstate(all="ignore"):
                if self._mod is not None:
                    new = self._compiled_update(est, u, y)
                else:
                    new = self.correct(self.predict(est, u) if est.k > 0 else est, y, u)
        except np.linalg.LinAlgError:
            new = None
        if new is None or not (np.all(np.isfinite(new.S)) and plausible(new.x, self.plant.x_scale)):
            raise DivergenceError(f"the unscented filter diverged at update {est.k + 1}: its estimate or "
                                  f"covariance is not finite, or the estimate beyond {PLAN_BOUND:g} × the "
                                  "states' scale; check the model, the noise levels and the measured states "
                                  "(a stiff plant: integrator = 'cvodes')")
        return new

    def measure(self, x, rng, u=None) -> np.ndarray:
        """A noisy measurement of the true plant state x (for simulation).

        Parameters
        ----------
        x : array_like, shape (n,)
            The true state.
        rng : numpy.random.Generator
            The noise's draw.
        u : array_like, shape (m,), optional
            The input acting at the measurement (required by outputs that read it).

        Returns
        -------
        ndarray, shape (ny,)
        """
        return self._model.measure(x, rng, u)

    def split(self, est: EstimateState):
        """(x̂, d̂) of an estimate (d̂ None without the input disturbance).

        Parameters
        ----------
        est : EstimateState
            An estimate.

        Returns
        -------
        x : ndarray, shape (n,)
        d : ndarray, shape (m,), or None
        """
        return self._model.split(est)


def _sqrt(P) -> np.ndarray:
    """A lower-triangular square root of a symmetric positive semidefinite P (Cholesky, or
    from its eigendecomposition when P is singular)."""
    P = 0.5 * (P + P.T)
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        return tria(V * np.sqrt(np.maximum(w, 0.0))[None, :])
