"""An MPC for a plant whose inputs act late: input delays compensated by prediction.

A plant with input delays d_j (``NMPCSettings.delay``, whole samples) applies at time t the
input that channel j was sent at t − d_j. The engines' problems have no delay; this wrapper
makes one of them control such a plant exactly (on its model):

* every channel is given the same delay D = max d_j: channel j's input is held back D − d_j
  samples before it is sent, so that every input the controller decides at t acts at t + D;
* the inputs decided at t − D … t − 1 are known: the model is rolled out from the measured
  x(t) under them to x̂(t + D), and the engine plans from there (a predictor in the sense of
  Smith's, exact when the model is).

With D = 0 the wrapper is the engine. The closed loop of a delayed plant under the wrapper
is that of the undelayed plant under the engine, D samples later (tests/test_delay.py
checks this to rounding).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.settings import check_sizes

__all__ = ["DelayCompensatedMPC", "DelayedState", "input_delays"]


def input_delays(settings, m: int) -> tuple[int, ...]:
    """The delay of each of the ``m`` inputs (one number in the settings: every input).

    Parameters
    ----------
    settings : NMPCSettings
        Their ``delay``.
    m : int
        The plant's inputs.

    Returns
    -------
    tuple of int
    """
    d = tuple(settings.delay)
    return d * m if len(d) == 1 else d


@dataclass(frozen=True)
class DelayedState:
    """The wrapper's state: the engine's, and the inputs decided but not yet acting.

    Attributes
    ----------
    inner : object
        The engine's controller state.
    decided : tuple of ndarray
        The inputs decided at t − D … t − 1 (oldest first), each (m,): they act at t … t + D − 1.
    """

    inner: object
    decided: tuple


class DelayCompensatedMPC:
    """An MPC engine's controller for a plant with input delays (see the module docstring).

    Parameters
    ----------
    build : callable
        ``build(settings)`` → the engine's controller for settings without delay.
    plant : Plant
        The controller's model.
    settings : NMPCSettings
        With ``delay`` (samples per input).

    Attributes
    ----------
    delay : tuple of int
        Each input's delay d_j.
    horizon_delay : int
        D = max d_j, the delay every decided input sees.
    """

    def __init__(self, build, plant, settings):
        self.plant, self.settings = plant, settings
        check_sizes(plant, settings)           # (the delay's length among them)
        self.delay = input_delays(settings, plant.m)
        self.horizon_delay = max(self.delay)
        self.inner = build(dataclasses.replace(settings, delay=0))
        self.problem = self.inner.problem
        self.engine = getattr(self.inner, "engine", "ipopt")
        said = (f"input delays {list(self.delay)} samples compensated by prediction" if self.horizon_delay
                else "")
        own = getattr(self.inner, "engine_note", "") or ""
        self.engine_note = "; ".join(t for t in (own, said) if t)
        self.load_seconds = getattr(self.inner, "load_seconds", None)
        self.stats = self.inner.stats
        # the prediction through the delay: the controller's own model and discretization
        self._F = rk4_function(plant, settings.Ts, settings.substeps)

    def initial_state(self, x0, u_prev=None) -> DelayedState:
        """Start: the inputs in flight are ``u_prev`` (default zero), as the plant held them.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The initial state.
        u_prev : array_like, shape (m,), optional
            The input before the start.

        Returns
        -------
        DelayedState
        """
        m = self.plant.m
        u0 = np.zeros(m) if u_prev is None else _checks.vector(u_prev, "u_prev", length=m)
        x_ahead = self._predict(_checks.vector(x0, "x0", length=self.plant.n), [u0] * self.horizon_delay)
        return DelayedState(self.inner.initial_state(x_ahead, u0), (u0.copy(),) * self.horizon_delay)

    def acting(self, state: DelayedState) -> np.ndarray:
        """The input acting on the plant now (decided D samples ago): what an estimator's
        update must be given in a loop of one's own (``simulate_mpc`` does it).

        Parameters
        ----------
        state : DelayedState
            The state after the last step.

        Returns
        -------
        ndarray, shape (m,)
        """
        if state.decided:
            return state.decided[0].copy()
        return np.asarray(state.inner.u_prev, float).copy()     # (no delay: the last decided)

    def _predict(self, x, inputs) -> np.ndarray:
        for u in inputs:
            x = np.asarray(self._F(x, u)).ravel()
        return x

    def step(self, state: DelayedState, x):
        """One sample: plan from x̂(t + D), send each channel's input at its own delay.

        Parameters
        ----------
        state : DelayedState
        x : array_like, shape (n,)
            The measured (or estimated) state x(t).

        Returns
        -------
        u : ndarray, shape (m,)
            What is sent now: channel j gets the input decided D − d_j samples ago.
        state : DelayedState
        record : StepRecord
            The engine's record of the plan from x̂(t + D).
        """
        try:
            xv = np.asarray(x, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            xv = None
        # a measurement the engine would refuse goes to it as it is: its own error, its own status
        ok = xv is not None and xv.size == self.plant.n and np.all(np.isfinite(xv))
        x_ahead = self._predict(xv, state.decided) if ok else x
        v, inner, record = self.inner.step(state.inner, x_ahead)
        history = (*state.decided, np.asarray(v, dtype=float).copy())     # t − D … t
        # channel j sends v_j(t − (D − d_j)) = history[d_j]: it acts at t + d_j, D after its decision
        u = np.array([history[d][j] for j, d in enumerate(self.delay)])
        return u, DelayedState(inner, history[1:]), record
