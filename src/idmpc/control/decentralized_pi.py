"""Decentralized PI control of a multivariable plant, tuned from the identified model.

Each input j drives one output pairing[j] through its own PI loop; the loops do not talk to
each other. The gains come from the model's channel G_ij (i = pairing[j]) by the SIMC rule
for a first-order channel with delay (Skogestad 2003):

    K_c = τ / (k (τ_c + θ)),   τ_I = min(τ, 4 (τ_c + θ))

with k = G_ij(1) the channel's steady-state gain, θ = one sample (the zero-order hold's
delay) and τ from the channel's mean residence time T_ar = Σ t g(t) / Σ g(t) of its step
response increments g (so T_ar = τ + θ for a first-order channel with delay). τ_c, the
desired closed-loop time constant, is the tuning knob (default τ). A wrong model gives
wrong gains: that is the model dependence V_app measures for this application.

The controller is the velocity form u(t) = u(t−1) + K_c [(e(t) − e(t−1)) + Ts/τ_I e(t)],
e = r − y: offset-free by integral action and bumpless from rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.models.innovations import InnovationsModel

__all__ = ["DecentralizedPI", "PIRule", "PIState", "simc_gains"]

# samples of the step response used for the residence time (long against the slowest pole)
_RESPONSE = 4000


@dataclass(frozen=True)
class PIState:
    """The loops' memory: the last input and the last error.

    Attributes
    ----------
    u : ndarray, shape (nu,)
    e : ndarray, shape (nu,)
        The error of each loop's paired output at the previous sample.
    """

    u: np.ndarray
    e: np.ndarray


def simc_gains(model: InnovationsModel, pairing, closed_loop_time=None):
    """SIMC PI gains of each loop from the model (see the module docstring).

    Parameters
    ----------
    model : InnovationsModel
        The (identified) model, stable.
    pairing : sequence of int, shape (nu,)
        pairing[j]: the output input j controls (a permutation when nu = ny).
    closed_loop_time : array_like, shape (nu,), optional
        τ_c per loop [samples] (default: each channel's own τ).

    Returns
    -------
    kc, ti : ndarray, shape (nu,)
        Proportional gains and integral times [samples].

    Raises
    ------
    InputError
        An unstable model, a paired channel without steady-state gain or with an inverse
        response too strong for a PI loop (T_ar ≤ θ).
    """
    if np.max(np.abs(model.poles())) >= 1.0:
        raise InputError("decentralized PI tuning needs a stable model (its steady-state gains)",
                         field="model")
    nu = model.nu
    pairing = _pairing(pairing, nu, model.ny)
    n = model.order
    G1 = model.C @ np.linalg.solve(np.eye(n) - model.A, model.B) + model.D
    # step responses of every channel at once: x(t+1) = A x(t) + B, y = C x + D
    x = np.zeros((n, nu))
    steps = np.empty((_RESPONSE, model.ny, nu))
    for t in range(_RESPONSE):
        steps[t] = model.C @ x + model.D
        x = model.A @ x + model.B
    tau_c = None if closed_loop_time is None else _checks.vector(closed_loop_time, "closed_loop_time",
                                                                 length=nu)
    kc, ti = np.empty(nu), np.empty(nu)
    for j, i in enumerate(pairing):
        k = G1[i, j]
        if not abs(k) > 1e-12 * max(np.abs(G1).max(), 1e-300):
            raise InputError(f"input {j} → output {i} has no steady-state gain: pair it otherwise",
                             field="pairing")
        g = np.diff(steps[:, i, j], prepend=0.0)
        t_ar = float(np.sum(np.arange(_RESPONSE) * g) / np.sum(g))
        theta = 1.0
        tau = t_ar - theta
        if not tau > 0:
            raise InputError(f"input {j} → output {i} responds in the wrong direction first for a PI "
                             f"loop (mean residence time {t_ar:.3g} samples): pair it otherwise",
                             field="pairing")
        tc = tau if tau_c is None else tau_c[j]
        kc[j] = tau / (k * (tc + theta))
        ti[j] = min(tau, 4.0 * (tc + theta))
    return kc, ti


def _pairing(pairing, nu: int, ny: int) -> tuple:
    p = tuple(int(v) for v in pairing)
    if len(p) != nu or len(set(p)) != nu or not all(0 <= v < ny for v in p):
        raise DimensionError(f"pairing must give each of the {nu} inputs its own output in 0…{ny - 1}, "
                             f"got {list(pairing)}", field="pairing")
    return p


class DecentralizedPI:
    """Decentralized PI loops with SIMC gains from a model (see the module docstring).

    Parameters
    ----------
    model : InnovationsModel
        The model the gains are tuned from.
    pairing : sequence of int, optional
        pairing[j]: the output input j controls (default: input j → output j).
    closed_loop_time : array_like, shape (nu,), optional
        τ_c per loop [samples].
    """

    horizon = 1          # the loop passes r(t + 1 …): the PI reads the next set point only

    def __init__(self, model: InnovationsModel, pairing=None, closed_loop_time=None):
        if not isinstance(model, InnovationsModel):
            raise DimensionError(f"DecentralizedPI takes an InnovationsModel, got {type(model).__name__}",
                                 field="model")
        self.model = model
        self.pairing = _pairing(range(model.nu) if pairing is None else pairing, model.nu, model.ny)
        self.kc, self.ti = simc_gains(model, self.pairing, closed_loop_time)

    def initial_state(self, u0=None) -> PIState:
        """At rest with the last input ``u0`` (zero by default) and no error.

        Parameters
        ----------
        u0 : array_like, shape (nu,), optional
            The input applied before the first sample.

        Returns
        -------
        PIState
            The last input ``u0`` and zero errors.
        """
        u = np.zeros(self.model.nu) if u0 is None else np.asarray(u0, dtype=float).reshape(-1)
        return PIState(u, np.zeros(self.model.nu))

    def step(self, state: PIState, y, reference):
        """One sample: the input to apply and the next memory.

        Parameters
        ----------
        state : PIState
        y : array_like, shape (ny,)
        reference : array_like, shape (1, ny) or (ny,)
            The set point.

        Returns
        -------
        u : ndarray, shape (nu,)
        state : PIState
        record : None
        """
        r = np.asarray(reference, dtype=float).reshape(-1, self.model.ny)[0]
        e = (r - np.asarray(y, dtype=float).reshape(-1))[list(self.pairing)]
        u = state.u + self.kc * ((e - state.e) + e / self.ti)
        return u, PIState(u, e), None


@dataclass(frozen=True)
class PIRule:
    """How the application builds its decentralized PI loops from a model (picklable).

    Attributes
    ----------
    pairing : tuple of int, optional
        pairing[j]: the output input j controls (default diagonal).
    closed_loop_time : tuple of float, optional
        τ_c per loop [samples].
    horizon : int
        Set points the loop passes to the controller each sample (the PI reads the next one).
    """

    pairing: tuple | None = None
    closed_loop_time: tuple | None = None
    horizon = 1      # (not a setting: the loop passes the PI the next set point only)

    def __post_init__(self):
        if self.pairing is not None:
            p = self.pairing
            ints = isinstance(p, list | tuple) and all(type(j) is int for j in p)
            if not ints or sorted(p) != list(range(len(p))):
                raise InputError(f"pairing must give each input its own output (a permutation of 0…n−1), got "
                                 f"{p!r}", field="pairing")
            object.__setattr__(self, "pairing", tuple(int(j) for j in p))
        if self.closed_loop_time is not None:
            t = np.asarray(self.closed_loop_time, dtype=float) if isinstance(
                self.closed_loop_time, list | tuple) else None
            if t is None or t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t <= 0):
                raise InputError("closed_loop_time must be one time τ_c > 0 per loop [samples], got "
                                 f"{self.closed_loop_time!r}", field="closed_loop_time")
            object.__setattr__(self, "closed_loop_time", tuple(t.tolist()))

    @property
    def weight(self):
        """The degradation's output weight: every output alike."""
        return 1.0

    def build(self, model: InnovationsModel) -> DecentralizedPI:
        """The PI loops tuned from ``model``.

        Parameters
        ----------
        model : InnovationsModel
            The model the loops are tuned on (its steady-state gains).

        Returns
        -------
        DecentralizedPI
            One PI loop per paired input and output.
        """
        return DecentralizedPI(model, self.pairing, self.closed_loop_time)
