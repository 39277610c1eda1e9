"""The loop of a nonlinear plant's MPC with excitation: operate, re-identify, update.

:func:`run_plant_excitation_loop` runs the true plant (RK4 with fine substeps) under a
:class:`~idmpc.control.plant_excitation.PlantExcitationMPC` whose model θ̂ starts wrong. The
MPC acts on the plant's state; the identification sees the measured quantities of the
model (encoders, say) with their noise. After a warm-up of plain MPC (the start's transient
informs no estimate), the requirement is imposed; once a window of operating data exists,
and then every ``reidentify_every`` samples, θ̂ is re-identified by output-error least
squares of the stabilized predictor over the last ``window`` samples
(:func:`~idmpc.identification.identify_plant`, started at the current θ̂) and handed to the
MPC: its problem (terminal weight at θ̂) is rebuilt, its compiled functions are not.

Each re-identification records the true V_app(θ̂) (an oracle a simulation has and a plant
does not), and the realized window's information in the model the MPC used, whitened by
the requirement (``window_lambda_min`` ≥ 1: met). The same call with ``excitation=False``
and the same seed (the same measurement noise) is the plain MPC's run.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.control.excitation_plan import whitened
from idmpc.control.plant_excitation import PlantExcitationMPC, predictor_input, window_information
from idmpc.control.plant_excitation_functions import refuse_outputs_of_the_input
from idmpc.errors import DivergenceError, IdentifiabilityError, InputError, SolverError
from idmpc.identification.plant_fit import identify_plant
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.settings import wrap_angle

__all__ = ["PlantExcitationRun", "run_plant_excitation_loop"]


@dataclass(frozen=True, eq=False)
class PlantExcitationRun:
    """One closed-loop run of a plant's MPC with (or without) excitation.

    Attributes
    ----------
    x : ndarray, shape (N + 1, n)
        The plant's state.
    u : ndarray, shape (N, m)
        The applied input.
    y : ndarray, shape (N, ny)
        The measured quantities (with noise).
    estimates : list of dict
        At each re-identification: the sample ``k`` (from the warm-up's end), ``theta``, the
        true ``v_app``, ``window_lambda_min`` and ``window_met`` (None without excitation),
        ``accepted`` (with ``accept``), or ``error`` where the data did not identify θ.
    samples_to_requirement : int or None
        The first sample (from the warm-up's end) after which θ̂ met V_app(θ̂) ≤ 1/γ.
    application_ok : bool
        The last estimate meets V_app(θ̂) ≤ 1/γ.
    model_v_app : float
        The true V_app of the model the MPC used at the end (the first model if it took none).
    max_state_error : ndarray, shape (n,)
        The largest |x − target| per state after the warm-up (wrapped angles wrapped): how far
        the excitation (or a model the MPC took) moved the plant from its operating point.
    tracking_cost : float
        The MPC's stage cost per sample after the warm-up (on the true state).
    first_window_cost : float
        The same over the first window after the warm-up (the data of the first estimate).
    excitation_infeasible : int
        Samples whose input bounds left no plan meeting the requirement.
    step_seconds : float
        Median wall time of one MPC step.
    records : list of dict
        The controller's per-sample records.
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    estimates: list = field(default_factory=list)
    samples_to_requirement: int | None = None
    application_ok: bool = False
    tracking_cost: float = float("nan")
    first_window_cost: float = float("nan")
    excitation_infeasible: int = 0
    step_seconds: float = float("nan")
    model_v_app: float = float("nan")
    max_state_error: np.ndarray | None = None
    records: list = field(default_factory=list, repr=False)


def measurement_function(model):
    """CasADi Function x ↦ the model's measured quantities (ny,) at its θ."""
    import casadi as ca

    x, u, _ = model._symbols()
    refuse_outputs_of_the_input(model)
    y = model._output_expr(x, u, model._pdict(model.theta))
    return ca.Function("measure", [x], [y])


def run_plant_excitation_loop(truth, model, settings, *, x0, steps: int, requirement, cost, gamma: float,
                              window: int, reidentify_every: int, excitation: bool = True, warmup: int = 0,
                              noise_std=None, n_starts: int = 2, truth_substeps: int = 20,
                              catch_up: float = 5.0, margin: float = 0.05, accept: float | None = None,
                              requirement_at=None, seed=None) -> PlantExcitationRun:
    """Run the loop (see the module docstring).

    Parameters
    ----------
    truth : Plant
        The true plant (θ₀).
    model : PlantModel
        The MPC's first model θ̂ (``free`` parameters of ``truth``'s structure, what is
        measured, the predictor's stabilizing ``feedback``).
    settings : NMPCSettings
        The plant's MPC (see :class:`~idmpc.control.plant_excitation.PlantExcitationMPC`).
    x0, steps : array_like (n,), int
        The plant's initial state; samples N (the warm-up included).
    requirement : ndarray, shape (d, d)
        R in units of Σ ψᵀWψ, W the inverse noise variances (``requirement_for``, λ₀ = 1).
    cost : callable
        The true V_app(θ) (a ``PlantApplicationCost`` at θ₀).
    gamma : float
        A model is good enough when V_app(θ̂) ≤ 1/γ.
    window, reidentify_every : int
        The information window and the samples between re-identifications.
    excitation, warmup : bool, int
        False: the same MPC without the requirement; samples of plain MPC first (in ``steps``).
    noise_std : array_like, shape (ny,), optional
        Standard deviations of the measurement noise (default: the model's ``noise_std``).
    n_starts : int
        Random starts of each re-identification besides the current θ̂.
    truth_substeps : int
        RK4 substeps of the true plant per sample.
    catch_up, margin : float
        Of :class:`~idmpc.control.plant_excitation.PlantExcitationMPC`.
    accept : float, optional
        The MPC takes a re-identified θ̂ only when every parameter's standard error is at most
        ``accept`` times its value (rows record ``relative_std_error``, ``accepted``); None: all.
    requirement_at : callable, optional
        ``requirement_at(model) -> R or None``: R re-evaluated at each re-identified model.
    seed : seed
        Of the measurement noise and the identification's random starts.

    Returns
    -------
    PlantExcitationRun

    Raises
    ------
    DivergenceError
        The plant's state became non-finite (the closed loop diverged).
    """
    N, W = _checks.integer(steps, "steps", minimum=1), _checks.integer(window, "window", minimum=1)
    every = _checks.integer(reidentify_every, "reidentify_every", minimum=1)
    warm, g = _checks.integer(warmup, "warmup", minimum=0), _checks.positive(gamma, "gamma")
    e, start_seq = _draws(model, noise_std, seed, N)
    rig = _Rig(rk4_function(truth, settings.Ts, truth_substeps),
               measurement_function(dataclasses.replace(model, plant=truth, _cache={})), e)
    R = None if requirement is None else np.asarray(requirement, float)
    ctl = PlantExcitationMPC(model, settings, W, None)
    state = ctl.initial_state()      # (a new θ̂ below: the plan starts afresh, the data kept)
    X, U, Y = np.zeros((N + 1, truth.n)), np.zeros((N, truth.m)), np.zeros((N, model.n_outputs))
    X[0], problem = _checks.vector(x0, "x0", length=truth.n), ctl.problem    # (the first model's)
    estimates, first, seconds, records = [], None, [], []
    for k in range(N):
        if k == warm and excitation and R is not None:
            ctl = PlantExcitationMPC(ctl.model, settings, W, R, catch_up=catch_up, margin=margin)
            state = ctl.initial_state()           # (the operation proper: its window starts here)
        state = rig.sample(ctl, state, X, U, Y, k, records, seconds)
        done = k + 1 - warm
        if done >= W and (done - W) % every == 0:
            row = _reidentify(ctl, done, X[k + 1 - W:k + 1], U[k + 1 - W:k + 1], Y[k + 1 - W:k + 1], cost,
                              excitation and R is not None, n_starts, start_seq, accept,
                              requirement_at if excitation else None)
            estimates.append(row)
            state = ctl.initial_state(state.x_data, state.u_data) if row.get("accepted") else state
            if first is None and row.get("v_app", np.inf) <= 1.0 / g:
                first = done
    return _run(truth, X, U, Y, estimates, first, g, warm, W, records, seconds, cost, ctl, problem, settings)


@dataclass(frozen=True)
class _Rig:
    """The true plant: its sample map F, its measurement and the noise drawn for the run."""

    F: object
    measure: object
    e: np.ndarray

    def sample(self, ctl, state, X, U, Y, k: int, records: list, seconds: list):
        """Sample k: measure X[k] (into Y), the MPC's input (into U, its record and seconds
        appended), X[k + 1]; returns the controller's next state."""
        Y[k] = np.asarray(self.measure(X[k])).ravel() + self.e[k]
        t = time.perf_counter()
        U[k], state, rec = ctl.step(state, X[k])
        seconds.append(time.perf_counter() - t)
        records.append(rec)
        X[k + 1] = np.asarray(self.F(X[k], U[k])).ravel()
        if not np.all(np.isfinite(X[k + 1])):
            raise DivergenceError(f"the closed loop diverged at sample {k + 1}: the plant's state is not "
                                  "finite")
        return state


def _draws(model, noise_std, seed, N: int):
    """(the measurement noise (N, ny), the seed sequence of the identification's starts)."""
    ny = model.n_outputs
    sd = model.noise_std if noise_std is None else noise_std
    sd = np.ones(ny) if sd is None else _checks.vector(sd, "noise_std", length=ny)
    ss = seed if isinstance(seed, np.random.SeedSequence) else \
        np.random.SeedSequence(_checks.seed(seed, "seed") if seed is not None else None)
    noise_seq, start_seq = ss.spawn(2)
    return np.random.default_rng(noise_seq).standard_normal((N, ny)) * sd, start_seq


def _reidentify(ctl, done: int, X, U, Y, cost, judge_window: bool, n_starts: int, start_seq, accept,
                requirement_at) -> dict:
    """The row of one re-identification after ``done`` samples, over a window (its states X
    (W, n), inputs U and measurements Y): the window's information against the requirement,
    θ̂ from the MPC's model, V_app(θ̂), and whether the MPC takes it (then its model, and with
    ``requirement_at`` its requirement, are updated)."""
    used = ctl.model
    row = {"k": done}
    if judge_window:
        lam = float(whitened(np.linalg.cholesky(ctl.requirement), window_information(used, X, U))[0][0])
        row["window_lambda_min"] = lam
        row["window_met"] = bool(lam >= 1 - 1e-3)
    else:
        row["window_met"] = None
    try:
        est = identify_plant(dataclasses.replace(used, x0=tuple(X[0])), predictor_input(used, X, U), Y,
                             n_starts=n_starts, seed=start_seq.spawn(1)[0], criterion="output-error")
    except (IdentifiabilityError, SolverError, InputError) as exc:
        row["error"] = str(exc)
        return row
    theta = np.asarray(est.theta, float)
    row.update(theta=theta, v_app=float(cost(theta)))
    # the MPC takes a model only when its data vouch for it: a window at rest identifies next to
    # nothing, and a model from it can destabilize the loop
    rse = float(np.max(np.sqrt(np.maximum(np.diag(est.covariance), 0.0)) / np.abs(theta)))
    row["relative_std_error"] = rse
    row["accepted"] = bool(accept is None or rse <= accept)
    if row["accepted"]:
        new = used.with_theta(theta)
        ctl.set_model(new)        # (the caller's state: its data re-evaluated in θ̂)
        if requirement_at is not None and ctl.requirement is not None:
            R_new = requirement_at(new)
            if R_new is not None:
                ctl.set_requirement(R_new)
                row["requirement"] = np.asarray(R_new)
    return row


def _run(truth, X, U, Y, estimates, first, g, warm, W, records, seconds, cost, ctl, problem,
         settings) -> PlantExcitationRun:
    """The run's summary: tracking costs, the last model's verdict, the excitation's record."""
    N = U.shape[0]
    stage = np.array([problem.stage_cost(truth, X[k], U[k], U[k - 1] if k else U[k], k * settings.Ts)
                      for k in range(N)])
    err = X[warm:] - problem.target
    for i in problem.wrap:
        err[:, i] = wrap_angle(err[:, i])
    last = next((r for r in reversed(estimates) if "v_app" in r), None)
    return PlantExcitationRun(
        x=X, u=U, y=Y, estimates=estimates, samples_to_requirement=first,
        application_ok=bool(last is not None and last["v_app"] <= 1.0 / g and last is estimates[-1]),
        tracking_cost=float(np.mean(stage[warm:])) if N > warm else float("nan"),
        first_window_cost=float(np.mean(stage[warm:warm + W])) if N > warm else float("nan"),
        excitation_infeasible=sum(1 for r in records if r.get("excitation") and not r.get("feasible")),
        step_seconds=float(np.median(seconds)), model_v_app=float(cost(ctl.model.theta)),
        max_state_error=np.max(np.abs(err), axis=0), records=records)
