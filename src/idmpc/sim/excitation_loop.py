"""The loop of an MPC with excitation: operate, re-identify from the operating data, update.

:func:`run_excitation_loop` runs a true output-error system under an
:class:`~idmpc.control.excitation.ExcitationMPC` that starts from a wrong model: at every
sample the MPC tracks the reference while keeping its window's information above the
application's requirement; every ``reidentify_every`` samples the model is re-identified
by prediction-error minimization from the last ``window`` samples of operating data and
handed to the MPC (no rebuild beyond its prediction matrices). The run records the true
V_app(θ̂) of each re-identified model (the application cost evaluated at the truth: an
oracle a simulation has and a plant does not), the first sample at which V_app(θ̂) ≤ 1/γ,
and the tracking cost, so the same run with ``excitation=False`` (the same noise) gives
the excitation's price.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.control.excitation import ExcitationMPC
from idmpc.control.prediction import as_statespace
from idmpc.errors import InputError
from idmpc.identification.fit import identify

__all__ = ["ExcitationRun", "run_excitation_loop"]


@dataclass(frozen=True, eq=False)
class ExcitationRun:
    """One closed-loop run of an MPC with (or without) excitation.

    Attributes
    ----------
    y, u, r : ndarray, shape (N,)
        Output, input and reference.
    estimates : list of dict
        At each re-identification: the sample ``k``, ``theta``, the true ``v_app`` and
        whether the window's requirement was met (``window_met``).
    samples_to_requirement : int or None
        The first sample after which the identified model met V_app(θ̂) ≤ 1/γ (None: never).
    application_ok : bool
        The last model meets V_app(θ̂) ≤ 1/γ.
    tracking_cost : float
        Σ (y − r)² per sample, after the warm-up.
    excitation_infeasible : int
        Samples whose input bounds left no input meeting the requirement.
    """

    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    estimates: list = field(default_factory=list)
    samples_to_requirement: int | None = None
    application_ok: bool = False
    tracking_cost: float = float("nan")
    excitation_infeasible: int = 0


def _reference(reference, N: int, T: int) -> np.ndarray:
    """The reference over the N samples and the last horizon (N + T values): a constant, or a
    signal of at least N samples (held at its last value beyond its end, as the MPC's
    prediction holds it; values beyond N + T are not needed)."""
    if np.ndim(reference) == 0:
        return np.full(N + T, float(_checks.vector([reference], "reference")[0]))
    r = _checks.vector(reference, "reference", min_length=1)
    if r.size < N:
        raise InputError(f"reference has {r.size} samples, fewer than steps = {N}: give one per sample (it "
                         "is held at its last value over the last horizon)", field="reference")
    return np.concatenate([r[: N + T], np.full(max(N + T - r.size, 0), r[-1])])


class _TrueOE:
    """The true OE system in state space, its output noise drawn once (N samples)."""

    def __init__(self, truth, lambda0: float, N: int, seed):
        self.A, self.B, self.C, _ = (np.asarray(m, float) for m in as_statespace(truth))
        self.x = np.zeros(self.A.shape[0])
        self.e = np.sqrt(_checks.positive(lambda0, "lambda0")) * _checks.rng(seed).standard_normal(N)

    def measure(self, k: int) -> float:
        return float((self.C @ self.x)[0]) + self.e[k]

    def apply(self, u: float) -> None:
        self.x = self.A @ self.x + self.B[:, 0] * u


def _next_controller(ctrl, model, est, make, requirement_at, u_past, entry):
    """The MPC after a re-identification and its state re-run in the new model over the
    inputs applied so far: the same MPC with the new model, or (with ``requirement_at``) a
    new one holding the requirement re-evaluated at that model, noted in ``entry``."""
    if requirement_at is not None:
        try:
            new_R = requirement_at(model, float(est.lambda_hat))
        except (ValueError, RuntimeError):
            new_R = None      # keep the requirement the MPC has
        if new_R is not None:
            ctrl = make(model, requirement=new_R)
            entry["requirement"] = new_R
            return ctrl, ctrl.initial_state(u_past)
    ctrl.set_model(model)
    return ctrl, ctrl.initial_state(u_past)


def run_excitation_loop(truth, initial, *, reference, steps: int, lambda0: float, cost, gamma: float,
                        requirement, horizon: int = 10, window: int = 200, reidentify_every: int = 50,
                        excitation: bool = True, input_weight: float = 0.01,
                        u_bounds=(-np.inf, np.inf), warmup: int = 0, requirement_at=None,
                        seed=None) -> ExcitationRun:
    """Run the loop (see the module docstring).

    Parameters
    ----------
    truth : PolynomialModel
        The true OE system θ₀.
    initial : PolynomialModel
        The MPC's first model (the same structure, wrong θ).
    reference : array_like, shape (≥ steps,) or float
        The operating reference (held at its last value beyond its end).
    steps : int
        Samples N.
    lambda0 : float
        Output noise variance.
    cost : callable
        The true V_app(θ) (e.g. an :class:`~idmpc.application.ApplicationCost` at θ₀).
    gamma : float
        The application's accuracy: a model is good enough when V_app(θ̂) ≤ 1/γ.
    requirement : ndarray, shape (d, d)
        R of :class:`~idmpc.control.excitation.ExcitationMPC` (see
        :func:`~idmpc.control.excitation.requirement_for`).
    horizon, window : int
        The MPC's horizon and information window [samples].
    reidentify_every : int
        Samples between re-identifications (the first once a window of data exists).
    excitation : bool
        False: the same MPC without the requirement (the reference run).
    input_weight : float
        ρ on u².
    u_bounds : (float, float)
        Input bounds.
    requirement_at : callable, optional
        ``requirement_at(model, lambda_hat) -> R``: the requirement re-evaluated at each
        re-identified model (V''_app there, the estimated noise variance); default: R fixed.
    warmup : int
        Samples of plain tracking first (no excitation, no identification: the start's
        transient informs no estimate); in ``steps``, ``samples_to_requirement`` from its end.
    seed : seed
        Of the output noise.

    Returns
    -------
    ExcitationRun
    """
    N, T = _checks.integer(steps, "steps", minimum=1), _checks.integer(horizon, "horizon", minimum=1)
    W = _checks.integer(window, "window", minimum=T)
    every = _checks.integer(reidentify_every, "reidentify_every", minimum=1)
    r = _reference(reference, N, T)
    plant = _TrueOE(truth, lambda0, N, seed)
    warm = _checks.integer(warmup, "warmup", minimum=0)
    make = functools.partial(ExcitationMPC, horizon=T, window=W, input_weight=input_weight, u_bounds=u_bounds)
    ctrl, model, records = make(initial, requirement=None), initial, [None] * N
    state, y, u, estimates, first = ctrl.initial_state(), np.zeros(N), np.zeros(N), [], None
    for k in range(N):
        if k == warm and excitation:      # the operation proper: the requirement from now on
            ctrl = make(model, requirement=requirement)
            state = ctrl.initial_state(u[:k])
        y[k] = plant.measure(k)
        u[k], state, records[k] = ctrl.step(state, y[k], r[k + 1:k + 1 + T])
        plant.apply(u[k])
        if k + 1 - warm >= W and (k + 1 - warm - W) % every == 0:
            try:
                est = identify(model, y[k + 1 - W:k + 1], u[k + 1 - W:k + 1], allow_singular=True)
            except (ValueError, RuntimeError):
                continue
            model = model.with_theta(est.theta)
            v, met = float(cost(est.theta)), (bool(records[k].get("feasible")) if excitation else None)
            estimates.append({"k": k + 1 - warm, "theta": est.theta, "v_app": v, "window_met": met})
            first = k + 1 - warm if first is None and v <= 1.0 / gamma else first
            ctrl, state = _next_controller(ctrl, model, est, make, requirement_at if excitation else None,
                                           u[:k + 1], estimates[-1])
    infeasible = sum(1 for rec in records if rec and rec.get("excitation") and not rec.get("feasible"))
    return ExcitationRun(y, u, np.asarray(r[:N]), estimates, first,
                         bool(estimates and estimates[-1]["v_app"] <= 1.0 / gamma),
                         float(np.mean((y[warm:] - r[warm:N]) ** 2)), infeasible)
