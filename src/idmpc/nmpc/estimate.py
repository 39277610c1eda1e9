"""State estimation for output-feedback MPC: an extended Kalman filter on the plant's model.

A rig measures some states (the reaction-wheel pendulum its two encoder angles, the arm
its two joint angles), with noise; the MPC needs the whole state. The estimator keeps an
explicit estimate (no hidden state, as the controllers' :class:`SLMPCState`) and is
called once a sample:

    est = ekf.initial_state(x0_guess)
    for each sample k:
        est = ekf.update(est, u_prev, y_k)      # u_prev: the input applied since k − 1
        u, mpc_state, rec = mpc.step(mpc_state, est.x)

The prediction uses the same discrete model and exact Jacobians as the MPC
(:class:`~idmpc.nmpc.discretize.Linearizer`, RK4 with the controller's substeps): one
call gives the predicted mean f(x̂, u) and A = ∂f/∂x. The measurement is the selected
states, y = H x + v, so its update is linear:

    x̂⁻ = f(x̂, u),  P⁻ = A P Aᵀ + W,
    K = P⁻ Hᵀ (H P⁻ Hᵀ + V)⁻¹,  x̂ = x̂⁻ + K (y − H x̂⁻),  P = (I − K H) P⁻ (I − K H)ᵀ + K V Kᵀ

(the Joseph form keeps P symmetric positive definite in floating point). On a linear
plant the gain converges to the steady-state Kalman gain of the DARE (tested to 1e-10).

Offset-free control (``disturbance="input"``): the filter runs on the plant augmented
with one constant disturbance per input, ẋ = f(x, u + d), ḋ = 0 (a random walk of
standard deviation ``disturbance_noise`` per sample), so d̂ absorbs a constant load and,
at steady state, the model error. The controller then plans with the nominal model in
the shifted input v = u + d̂ and applies u = v − d̂: with d̂ = d the plant sees exactly the
input its model was planned with, and at a steady state the measured states equal the
target whatever the model error (the estimate's innovation is zero there).
The update runs compiled beside the plant's MPC kernel (its generated RK4 linearization,
``ekf_update`` in the generated module) when numba is available, else in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idmpc import _checks
from idmpc._jit import numba_available, numba_reason
from idmpc.errors import DimensionError, DivergenceError, InputError, NotFiniteError, UnsupportedError
from idmpc.nmpc.filter_checks import measured_indices, plausible, update_inputs
from idmpc.nmpc.filter_model import input_disturbance_plant, linearized_prediction
from idmpc.nmpc.kernel_cache import compile_progress, compiled_module, load_kernel
from idmpc.nmpc.records import PLAN_BOUND

__all__ = ["EstimateState", "ExtendedKalmanFilter", "input_disturbance_plant", "measured_indices",
           "plausible"]


@dataclass(frozen=True, eq=False)
class EstimateState:
    """The estimator's state between samples.

    Attributes
    ----------
    x : (n,)
        The estimate x̂_{k|k} (after the last update).
    P : (n, n)
        Its error covariance.
    k : int
        Updates done.
    gain : (n, ny) or None
        The last Kalman gain (for inspection).
    S : (n, n) or None
        A square root of P (P = S Sᵀ, lower triangular) where the filter keeps one (the
        unscented filter's square-root form); None otherwise.
    """

    x: np.ndarray
    P: np.ndarray
    k: int = 0
    gain: np.ndarray | None = None
    S: np.ndarray | None = None


def _std(value, size: int, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be standard deviations (numbers), got {value!r}", field=name) from None
    if np.ndim(value) == 0:      # one number for all; a list must have one entry per quantity
        v = np.full(size, float(v[0]))
    if v.size != size:
        raise DimensionError(f"{name} must have {size} entries (or one number for all), got {v.size}",
                             field=name)
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{name} must be finite standard deviations ≥ 0, got {v}", field=name)
    return v


class ExtendedKalmanFilter:
    """An EKF for a :class:`~idmpc.plants.Plant` measuring some of its states.

    Parameters
    ----------
    plant : Plant
        The model (its parameters are the estimator's).
    Ts : float
        Sample time [s].
    measured : sequence of str or int, or "output"
        The measured states (names from ``plant.states`` or indices), or "output": the
        plant's output map y = h(x) or h(x, u) (``Plant.output``, e.g. the arm's tip position,
        a motor's current), whose Jacobian ∂h/∂x linearizes the correction at each
        prediction (Python update); h reads the input acting when y was taken, the
        update's ``u_prev``.
    measurement_noise : float or array_like (ny,), or None
        Standard deviations of the measurement noise v (the filter's V = diag(σ²)); None
        with ``measured = "output"``: the plant's ``output_noise``.
    process_noise : float or array_like (n,), optional
        Standard deviations of the process noise per sample (W = diag(σ²)); default
        1e-3 · ``plant.x_scale`` (a model that is good but not perfect).
    substeps : int
        RK4 substeps of the prediction model (as the MPC's).
    integrator : {"rk4", "zoh", "cvodes"}
        The prediction: RK4 with ``substeps``; the exact ZOH of the plant linearized at the
        estimate, x̂⁺ = x̂ + Ts φ₁(Ts ∂f/∂x) f(x̂, u) with A = exp(Ts ∂f/∂x) (the exponential
        Euler step: exact for a linear plant, stable however stiff; a stiff plant) — both
        compiled when numba is available; or CVODES' adaptive implicit steps with their
        forward sensitivities for ∂f/∂x (Python update).
    compiled : {"auto", True, False}
        Run the update in compiled code, beside the plant's MPC kernel (its generated
        linearization; microseconds), or in Python with CasADi's linearization. "auto":
        compiled whenever numba is available.
    disturbance : {"none", "input"}
        "input": estimate a constant disturbance on each input as well (offset-free MPC;
        see the module docstring). The estimate then has n + m entries, x̂ then d̂.
    disturbance_noise : float or array_like (m,), optional
        Random-walk standard deviation of d per sample (how fast d̂ follows a changing
        load); default 1e-3 of each input's half range.
    """

    def __init__(self, plant, Ts: float, measured, measurement_noise, *, process_noise=None,
                 substeps: int = 2, compiled="auto", disturbance: str = "none", disturbance_noise=None,
                 integrator: str = "rk4"):
        if disturbance not in ("none", "input"):
            raise InputError(f"disturbance must be 'none' or 'input', got {disturbance!r}",
                             field="disturbance")
        self.disturbance = disturbance
        self.model_plant = plant                      # the controller's plant (n states)
        self.n_states = plant.n
        self.output_map = isinstance(measured, str) and measured == "output"
        if self.output_map:
            if plant.output is None:
                raise InputError(f"measured = 'output' needs a plant with an output map; plant "
                                 f"{plant.name!r} has none: name the measured states instead",
                                 field="measured")
            if compiled is True:
                raise InputError("compiled: the compiled update measures states; with measured = 'output' "
                                 "the update runs in Python (compiled = 'auto' or False)", field="compiled")
            compiled = False
            measured = np.zeros(0, dtype=int)
        else:
            measured = measured_indices(plant, measured)  # names and indices of the plant's own states
        if disturbance == "input":
            aug = input_disturbance_plant(plant)
            wd = _std(1e-3 * np.asarray(aug.x_scale[plant.n:], float) if disturbance_noise is None
                      else disturbance_noise, plant.m, "disturbance_noise")
            pn = None if process_noise is None else _std(process_noise, plant.n, "process_noise")
            wx = 1e-3 * np.asarray(plant.x_scale, float) if pn is None else pn
            process_noise = np.concatenate([wx, wd])
            plant = aug
        elif disturbance_noise is not None:
            raise InputError("disturbance_noise applies to disturbance = 'input'", field="disturbance_noise")
        self.plant = plant
        self.Ts = _checks.positive(Ts, "Ts")
        self.measured = measured
        self._h = None
        if self.output_map:
            import casadi as ca

            xs, us, _ = plant.symbolic()
            hx = plant.h(xs, us)
            self._h = ca.Function("h", [xs, us], [hx, ca.jacobian(hx, xs)])
            hm, hu, _ = self.model_plant.symbolic()
            self._h_plant = ca.Function("h_plant", [hm, hu], [self.model_plant.h(hm, hu)])  # the sensor
            ny = int(hx.shape[0])
        else:
            ny = self.measured.size
        n = plant.n
        if measurement_noise is None and self.output_map and plant.output_noise is not None:
            measurement_noise = plant.output_noise        # the sensors' σ the plant declares
        if measurement_noise is None:
            raise InputError("measurement_noise is required (σ per measured quantity; a plant's outputs "
                             "take Plant.output_noise when it declares it)", field="measurement_noise")
        self.sigma_v = _std(measurement_noise, ny, "measurement_noise")
        if np.any(self.sigma_v == 0):
            raise InputError("measurement_noise must be > 0 (a noise-free measurement is a state the "
                             "controller measures: leave the estimator out for it)",
                             field="measurement_noise")
        scale = np.asarray(plant.x_scale, float)
        self.sigma_w = _std(1e-3 * scale if process_noise is None else process_noise, n, "process_noise")
        self.V = np.diag(self.sigma_v**2)
        self.W = np.diag(self.sigma_w**2)
        self.H = np.zeros((ny, n))
        if not self.output_map:
            self.H[np.arange(ny), self.measured] = 1.0
        self.ny = ny
        self.integrator = integrator
        self._lin, compiled = linearized_prediction(plant, self.Ts, substeps, integrator, compiled)
        if compiled not in ("auto", True, False):
            raise InputError(f"compiled must be 'auto', True or False, got {compiled!r}", field="compiled")
        self.compiled = numba_available() if compiled == "auto" else bool(compiled)
        if self.compiled and not numba_available():
            raise InputError(f"compiled: numba is not available ({numba_reason()})", field="compiled")
        self._mod = None
        if self.compiled:
            self._setup_compiled(substeps)

    def _setup_compiled(self, substeps: int) -> None:
        """The plant's generated module (its RK4 linearization is the MPC kernel's) and the
        update's preallocated arrays; the first update compiles ``ekf_update`` once."""
        p, n, m, ny = self.plant, self.plant.n, self.plant.m, self.measured.size
        self._mod = mod = load_kernel(p, substeps, n)
        self._compile_pending = not compiled_module(mod, "ekf_update")
        par = np.array([float(p.parameters[name]) for name in mod.PARAMETERS])
        # one float buffer (ekf_update's layout): x, P, sv2, W, par, scratch, xo, Po, K, scratch,
        # the prediction's kind and the exact ZOH's scratch
        N = n + m + 1
        sizes = [n, n * n, ny, n * n, par.size, n, m, n * n, n * m, n, n, n * n, n * ny, ny * ny, ny, n * n,
                 1, n, n * n, n * m, N * N, N * N, 6 * N * N]
        self._fb = np.zeros(sum(sizes))
        off = np.concatenate([[0], np.cumsum(sizes)])
        self._fb[off[16]] = 1.0 if self.integrator == "zoh" else 0.0
        self._in = (slice(off[0], off[1]), slice(off[1], off[2]))         # x, P
        self._fb[off[2]:off[3]] = self.sigma_v**2
        self._fb[off[3]:off[4]] = self.W.ravel()
        self._fb[off[4]:off[5]] = par
        self._out = (slice(off[10], off[11]), slice(off[11], off[12]), slice(off[12], off[13]))
        self._npar = par.size
        self._idx = self.measured.astype(np.int64)

    def compiled_arguments(self) -> dict:
        """The compiled update's data, as another target stores it (copies).

        Returns
        -------
        dict
            ``fb``: the update's float buffer (noise variances, process noise, parameters;
            x and P zero); ``offsets``: the first entry of x, P, par, xo, Po in it; ``idx``:
            the measured states; ``Ts``, ``npar``; ``module``: the generated module's path.

        Raises
        ------
        UnsupportedError
            The filter does not run compiled (numba missing, CVODES, an output map).
        """
        if self._mod is None:
            raise UnsupportedError("this EKF runs in Python (numba missing, integrator = 'cvodes' or an "
                                   "output map): it has no compiled update to export", field="estimator")
        fb = self._fb.copy()
        fb[self._in[0]] = 0.0
        fb[self._in[1]] = 0.0
        n = self.plant.n
        par = self._in[1].stop + self.ny + n * n
        return {"fb": fb, "offsets": {"x": self._in[0].start, "P": self._in[1].start, "par": par,
                                      "xo": self._out[0].start, "Po": self._out[1].start},
                "idx": self._idx.copy(), "Ts": float(self.Ts), "npar": int(self._npar),
                "module": Path(self._mod.__file__), "entry": "ekf_update"}

    def initial_state(self, x0, P0=None) -> EstimateState:
        """The prior x̂_{0|−1} = x0 with covariance P0.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The prior mean (the plant's states; the disturbance starts at zero).
        P0 : array_like, shape (n, n), optional
            The prior covariance (default: diag(x_scale²), an uninformed start).

        Returns
        -------
        EstimateState
        """
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if self.disturbance == "input" and x0.size == self.n_states:
            x0 = np.concatenate([x0, np.zeros(self.plant.n - self.n_states)])   # d̂₀ = 0
        if x0.size != self.plant.n or not np.all(np.isfinite(x0)):
            raise NotFiniteError(f"x0 must be {self.plant.n} finite numbers, got {x0}", field="x0")
        P = np.diag(np.asarray(self.plant.x_scale, float) ** 2) if P0 is None else np.asarray(P0, float)
        if P.shape != (self.plant.n, self.plant.n):
            raise DimensionError(f"P0 must be ({self.plant.n}, {self.plant.n}), got {P.shape}", field="P0")
        return EstimateState(x0.copy(), 0.5 * (P + P.T), 0)

    def predict(self, est: EstimateState, u) -> EstimateState:
        """x̂_{k|k−1}, P⁻ from x̂_{k−1|k−1} and the input u_{k−1} applied in between.

        Parameters
        ----------
        est : EstimateState
            x̂_{k−1|k−1} and its covariance.
        u : array_like, shape (m,)
            The input applied between the samples.

        Returns
        -------
        EstimateState
        """
        u = np.asarray(u, dtype=float).reshape(1, -1)
        A, B, c = self._lin(est.x[None, :], u)
        A = A[0]
        x = A @ est.x + B[0] @ u[0] + c[0]          # = f(x̂, u): exact at the point
        P = A @ est.P @ A.T + self.W
        return EstimateState(x, 0.5 * (P + P.T), est.k, est.gain)

    def correct(self, est: EstimateState, y, u=None) -> EstimateState:
        """x̂_{k|k}, P from the prediction and the measurement y_k (ny,).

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
        if y.size != self.H.shape[0] or not np.all(np.isfinite(y)):
            raise NotFiniteError(f"the measurement must be {self.H.shape[0]} finite numbers, got {y}",
                                 field="y")
        P = est.P
        if self._h is None:
            H = self.H
            innovation = y - H @ est.x
        else:                                         # y = h(x, u): linearized at the prediction
            hv, Hv = self._h(est.x, self.acting_input(u))
            H = np.asarray(Hv)
            innovation = y - np.asarray(hv).ravel()
        S = H @ P @ H.T + self.V
        K = np.linalg.solve(S, H @ P).T              # P Hᵀ S⁻¹ (S and P symmetric)
        x = est.x + K @ innovation
        IK = np.eye(P.shape[0]) - K @ H
        P = IK @ P @ IK.T + K @ self.V @ K.T         # Joseph form
        return EstimateState(x, 0.5 * (P + P.T), est.k + 1, K)

    def update(self, est: EstimateState, u_prev, y) -> EstimateState:
        """One sample: predict with the input applied since the last update (skipped on
        the first update, whose prior is the initial state), then correct with y.

        Raises DimensionError / NotFiniteError for a wrong-size or non-finite y or u_prev,
        and DivergenceError when the estimate or its covariance stops being finite (or the
        innovation covariance positive definite): a filter that has lost the plant.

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
        n, ny = self.plant.n, self.ny
        if self._mod is None:
            try:
                new = self.correct(self.predict(est, u) if est.k > 0 else est, y, u)
            except np.linalg.LinAlgError:
                new = None
        else:
            fb = self._fb
            fb[self._in[0]] = est.x
            fb[self._in[1]] = est.P.ravel()
            with compile_progress(f"the EKF for plant {self.plant.name!r}", self._compile_pending):
                code = self._mod.ekf_update(fb, self._idx, u, y, est.k > 0, self.Ts, self._npar)
            self._compile_pending = False
            if code == 1:
                raise NotFiniteError(f"the measurement must be {ny} finite numbers, got {y}", field="y")
            xs, ps, ks = self._out
            # copies: the buffer is the next update's scratch (an estimate must not change later)
            new = None if code else EstimateState(fb[xs].copy(), fb[ps].reshape(n, n).copy(), est.k + 1,
                                                  fb[ks].reshape(n, ny).copy())
        if new is None or not (np.all(np.isfinite(new.P)) and plausible(new.x, self.plant.x_scale)):
            raise DivergenceError(f"the EKF diverged at update {est.k + 1}: its estimate or covariance is "
                                  f"not finite, the estimate beyond {PLAN_BOUND:g} × the states' scale, or "
                                  "the innovation covariance not positive definite; check the model, the "
                                  "noise levels and the measured states (a stiff plant: integrator = "
                                  "'cvodes')")
        return new

    def acting_input(self, u) -> np.ndarray:
        """The input an output map reads: ``u``, required (m,) where the plant's outputs read
        the input (y = h(x, u)); elsewhere unused, so None stands for zeros.

        Parameters
        ----------
        u : array_like, shape (m,), or None

        Returns
        -------
        ndarray, shape (m,)
        """
        m = self.model_plant.m
        if u is None:
            if self.model_plant.output_reads_input:
                raise InputError(f"plant {self.model_plant.name!r}'s outputs read the input: give the input "
                                 "acting when y was taken", field="u")
            return np.zeros(m)
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size != m or not np.all(np.isfinite(u)):
            raise NotFiniteError(f"u must be {m} finite numbers, got {u}", field="u")
        return u

    def measure(self, x, rng, u=None) -> np.ndarray:
        """A noisy measurement of the true plant state (for simulation): H x + v, or
        h(x, u) + v.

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
        x = np.asarray(x, float)
        if self._h is not None:
            clean = np.asarray(self._h_plant(x, self.acting_input(u))).ravel()
        else:
            clean = self.H[:, : x.size] @ x
        return clean + self.sigma_v * rng.standard_normal(self.sigma_v.size)

    def split(self, est: EstimateState) -> tuple[np.ndarray, np.ndarray | None]:
        """(x̂, d̂) of an estimate: the plant's states and the input disturbance (None without).

        Parameters
        ----------
        est : EstimateState
            An estimate.

        Returns
        -------
        x : ndarray, shape (n,)
        d : ndarray, shape (m,), or None
        """
        if self.disturbance == "input":
            return est.x[: self.n_states], est.x[self.n_states:]
        return est.x, None
