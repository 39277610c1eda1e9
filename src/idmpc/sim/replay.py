"""The MPC replayed along a recorded run of the plant (shadow mode): what the controller
would have sent, sample by sample, had it run on the rig, before it is given the rig.

At each sample t of the record the estimator (or, without one, the record's states) gives
x̂(t) from the measurement y(t) and the input that was acting, the record's u(t − 1) (a rig's
loop measures before it sends: the convention of :func:`~idmpc.sim.nonlinear.simulate_mpc`;
with input delays the one sent D samples before);
the controller plans from x̂(t) and its first input u_mpc(t) is kept. The plant received the
record's u(t), not u_mpc(t): the controller's state then carries u(t) as the input applied,
so its rate bounds and warm start follow the rig, as they would with the MPC switched in at
any sample. Nothing is simulated: the record is the plant.

The comparison: per input, the RMS and largest difference between u_mpc and the recorded u,
the controller's statuses (fallbacks, softened hard bounds), its step times, and the
estimates.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from idmpc import _interrupt
from idmpc.errors import DimensionError, DivergenceError, InputError, Interrupted
from idmpc.identification.data import IOData
from idmpc.nmpc.delay import DelayedState, input_delays

__all__ = ["MPCReplay", "replay_channels", "replay_mpc"]


def replay_channels(plant, estimator) -> tuple[tuple, tuple]:
    """The columns a record replayed through ``estimator`` must have: (the plant's inputs,
    the measured quantities: the estimator's measured states or the plant's outputs, or every
    state without an estimator).

    Parameters
    ----------
    plant : Plant
    estimator : ExtendedKalmanFilter, UnscentedKalmanFilter or None

    Returns
    -------
    (tuple of str, tuple of str)
    """
    if estimator is None:
        return tuple(plant.inputs), tuple(plant.states)
    if estimator.ny and not np.asarray(estimator.measured).size:       # measured = "output"
        return tuple(plant.inputs), tuple(plant.outputs or (f"y{i}" for i in range(plant.ny)))
    return tuple(plant.inputs), tuple(plant.states[i] for i in estimator.measured)


@dataclass(frozen=True, eq=False)
class MPCReplay:
    """A replay: the MPC's inputs along the record beside the recorded ones.

    Attributes
    ----------
    t : ndarray, shape (N,)
        The samples' times [s].
    u_recorded, u : ndarray, shape (N, m)
        The inputs the plant received, and the MPC's.
    x_hat : ndarray, shape (N, n)
        The states the MPC planned from (the estimates, or the record's states).
    step_seconds : ndarray, shape (N,)
        Each step's wall time [s].
    fallbacks, softened : int
        Steps that kept the shifted plan (a failed QP) and steps that softened hard bounds.
    steps_done : int
        Samples replayed (N unless ``error``).
    error : Exception or None
        Why the replay stopped early (the estimator diverged, an interrupt).
    input_names : tuple of str
    """

    t: np.ndarray
    u_recorded: np.ndarray
    u: np.ndarray
    x_hat: np.ndarray
    step_seconds: np.ndarray
    fallbacks: int
    softened: int
    steps_done: int
    error: Exception | None
    input_names: tuple

    def to_dict(self) -> dict:
        """The comparison for result.json: per input the RMS and largest |u_mpc − u|, the
        statuses and the step times (median, p95, max) [s].

        Returns
        -------
        dict
        """
        k = self.steps_done
        d = self.u[:k] - self.u_recorded[:k]
        inputs = [{"name": name, "rms_difference": float(np.sqrt(np.mean(d[:, j] ** 2))) if k else None,
                   "max_difference": float(np.max(np.abs(d[:, j]))) if k else None,
                   "recorded_rms": float(np.sqrt(np.mean(self.u_recorded[:k, j] ** 2))) if k else None}
                  for j, name in enumerate(self.input_names)]
        st = self.step_seconds[:k]
        return {"samples": int(self.t.size), "steps_done": k, "inputs": inputs,
                "fallbacks": self.fallbacks, "softened": self.softened,
                "step_seconds": ({"median": float(np.median(st)), "p95": float(np.percentile(st, 95)),
                                  "max": float(np.max(st))} if k else None),
                "error": None if self.error is None else str(self.error)}


def _applied(state, u):
    """The controller's state with the input the plant received (the record's)."""
    if isinstance(state, DelayedState):
        decided = (*state.decided[:-1], u.copy()) if state.decided else ()
        return dataclasses.replace(state, inner=_applied(state.inner, u), decided=decided)
    return dataclasses.replace(state, u_prev=u.copy())


def _checked(plant, controller, estimator, data: IOData):
    """(U (N, m), Y (N, ny)) of the record, its channels and sampling checked against the loop."""
    if not isinstance(data, IOData):
        raise InputError(f"data must be an IOData record (idmpc.load_data(...)), got {type(data).__name__}",
                         field="data")
    Ts = controller.settings.Ts
    if abs(data.Ts - Ts) > 1e-9 * Ts:
        raise InputError(f"the record is sampled at Ts = {data.Ts:g} s, the MPC at {Ts:g} s", field="data")
    inputs, measured = replay_channels(plant, estimator)
    if data.nu != len(inputs) or data.ny != len(measured):
        raise DimensionError(f"the record has {data.nu} inputs and {data.ny} outputs; the replay needs the "
                             f"inputs ({', '.join(inputs)}) and the measured ({', '.join(measured)})",
                             field="data")
    return data.U, data.Y


def replay_mpc(plant, controller, data: IOData, *, estimator=None, x0_estimate=None,
               progress=None) -> MPCReplay:
    """Run ``controller`` along a recorded run of the plant (see the module docstring).

    Parameters
    ----------
    plant : Plant
        The controller's model.
    controller : SLMPC, KernelMPC, CMPC, IpoptMPC or DelayCompensatedMPC
    data : IOData
        The record: the plant's inputs (the ones it received) and the measured quantities
        (:func:`replay_channels`: every state without an estimator), sampled at the MPC's Ts.
    estimator : ExtendedKalmanFilter or UnscentedKalmanFilter, optional
        The output feedback; without one the record holds the states.
    x0_estimate : array_like, shape (n,), optional
        The estimator's prior (default zeros).
    progress : callable, optional
        Called with the samples done since the last call.

    Returns
    -------
    MPCReplay
        Also when the estimator diverged or the run was interrupted (``error`` says so).
    """
    U, Y = _checked(plant, controller, estimator, data)
    N, n, m = U.shape[0], plant.n, plant.m
    delays = np.asarray(input_delays(controller.settings, m), int)
    u_mpc, x_hat, secs = np.full((N, m), np.nan), np.full((N, n), np.nan), np.full(N, np.nan)
    est = None if estimator is None else estimator.initial_state(
        np.zeros(n) if x0_estimate is None else x0_estimate)
    state, fallbacks, softened, error, k = None, 0, 0, None, 0
    for k in range(N):
        if _interrupt.requested():
            error = Interrupted(f"interrupted by {_interrupt.requested()} after {k} of {N} samples")
            break
        # the input acting at the measurement: input j's sent 1 + d_j samples before (its
        # delay d_j); before the record, its first input, held
        acting = U[np.maximum(k - 1 - delays, 0), np.arange(m)]
        if est is not None:
            try:
                est = estimator.update(est, acting, Y[k])
            except DivergenceError as exc:
                error = exc
                break
            xk, d_hat = estimator.split(est)
        else:
            xk, d_hat = Y[k], None
        # offset-free: the plan is in v = u + d̂ (as simulate_mpc's), its input u = v − d̂
        shift = np.zeros(m) if d_hat is None else d_hat
        if state is None:
            state = controller.initial_state(xk, acting + shift)
        t0 = time.perf_counter()
        v, state, rec = controller.step(state, xk)
        secs[k] = time.perf_counter() - t0
        fallbacks += int(rec.fallback)
        softened += int(rec.softened)
        u_mpc[k] = v if d_hat is None else np.clip(v - d_hat, *plant.u_bounds)
        x_hat[k] = xk
        state = _applied(state, np.asarray(U[k], float) + shift)
        if progress is not None:
            progress(1)
    else:
        k = N
    return MPCReplay(t=data.time, u_recorded=U, u=u_mpc, x_hat=x_hat, step_seconds=secs,
                     fallbacks=fallbacks, softened=softened, steps_done=k, error=error,
                     input_names=tuple(plant.inputs))
