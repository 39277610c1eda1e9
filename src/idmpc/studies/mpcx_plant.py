"""An MPC-with-excitation scenario for a nonlinear plant, run (see
:mod:`idmpc.scenario.mpcx_plant` for its tables)."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from idmpc.application import central_difference_hessian
from idmpc.application.plant_ad import ad_hessian
from idmpc.application.plant_cost import PlantApplicationCost
from idmpc.control.excitation import requirement_for
from idmpc.control.excitation_plan import whitened
from idmpc.control.plant_excitation import window_information
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.problem import beyond_condensed, mpc_problem
from idmpc.parallel import parallel_map
from idmpc.scenario.base import ScenarioError
from idmpc.scenario.mpcx_plant import MPCXPlantScenario
from idmpc.signals import prbs
from idmpc.sim.plant_excitation_loop import run_plant_excitation_loop
from idmpc.status import Status
from idmpc.studies.common import MPCXResult, meets_alpha, phase, psd_part, verdict_runs
from idmpc.studies.mpc import build_controller as _controller


@dataclass(frozen=True, eq=False)
class _Setup:
    """What every run of the scenario shares (picklable for the Monte Carlo's workers)."""

    truth: object            # the Plant at θ₀
    initial: object          # the PlantModel at θ̂₀ (with the predictor's feedback)
    settings: object         # NMPCSettings of the plant's MPC
    cost: object             # the true V_app(θ)
    requirement: np.ndarray
    kw: dict

    def run(self, excitation: bool, seed):
        return run_plant_excitation_loop(self.truth, self.initial, self.settings,
                                         requirement=self.requirement, cost=self.cost,
                                         excitation=excitation, seed=seed, **self.kw)


def _app_cost(s, model, settings):
    app_model = dataclasses.replace(model, feedback=None, x0=None, _cache={})
    steps = max(1, round(s.task.duration / s.mpc.settings.Ts))
    return PlantApplicationCost(app_model, settings, np.asarray(s.task.x0, float), steps,
                                semantics=s.application.semantics, substeps=s.application.substeps,
                                engine=s.mpc.engine)


def _hessian(s, cost):
    a = s.application
    if a.hessian == "ad":
        H = ad_hessian(cost).matrix
    else:
        H = central_difference_hessian(cost, gamma=a.gamma).matrix
    H, _ = psd_part(H)
    if not np.any(H):
        raise ScenarioError("V''_app at the first model is zero: its MPC's closed loop does not change "
                            "with θ over the task; check the task (a start away from the target)",
                            field="task")
    return H


@dataclass(frozen=True, eq=False)
class _RequirementAt:
    """R at a re-identified model: V''_app of the plant's MPC built on it (picklable)."""

    scenario: object
    settings: object

    def __call__(self, model):
        a = self.scenario.application
        try:
            H = _hessian(self.scenario, _app_cost(self.scenario, model, self.settings))
        except (ScenarioError, ArithmeticError, ValueError):
            return None        # a model the application cannot be built on: keep R
        if np.linalg.eigvalsh(H)[0] <= 0 and a.dof == "full":
            return None
        return requirement_for(H, gamma=a.gamma, alpha=a.alpha, lambda0=1.0, kappa=a.kappa, dof=a.dof)


def _separate_experiment(s, truth, initial, settings, R) -> dict:
    """Stop operating for one window: the feedback holds the plant at x_op and the least-
    amplitude PRBS r whose information, in θ̂₀, meets R drives it (u = r − K (x − x_op));
    the MPC's stage cost over that window on the true plant."""
    W, m = s.excitation.window, truth.m
    w = np.column_stack([prbs(W, seed=1 + j).values for j in range(m)])
    K, xop = initial.feedback if initial.feedback is not None else (np.zeros((m, truth.n)), initial.x0)
    xop = np.asarray(xop, float)
    F = rk4_function(truth, s.mpc.settings.Ts, s.application.substeps)
    L = np.linalg.cholesky(R)

    def run(amp, plant_fun):
        x, X, U = xop.copy(), [], []
        for k in range(W):
            u = amp * w[k] - K @ (x - xop)
            X.append(x)
            U.append(u)
            x = np.asarray(plant_fun(x, u)).ravel()
            if not np.all(np.isfinite(x)):
                return None, None
        return np.array(X), np.array(U)

    Fm = rk4_function(initial.plant, s.mpc.settings.Ts, initial.substeps)
    amp, lam = 1e-3, None
    for _ in range(6):           # information ∝ amplitude² for small signals; a few corrections
        X, U = run(amp, Fm)
        if X is None:
            break
        lam = float(whitened(L, window_information(initial, X, U))[0][0])
        if lam <= 0:
            break
        if abs(lam - 1) < 1e-3:
            break
        amp *= 1 / math.sqrt(lam)
    problem = mpc_problem(truth, settings)
    X, U = run(amp, F)
    if X is None or lam is None:
        return {"amplitude": amp, "samples": W, "tracking_cost": float("nan"),
                "note": "no PRBS amplitude found: the stabilized plant diverged"}
    Ts = s.mpc.settings.Ts
    cost = [problem.stage_cost(truth, X[k], U[k], U[k - 1] if k else U[k], k * Ts) for k in range(W)]
    lo, hi = problem.u_lower, problem.u_upper
    return {"amplitude": amp, "lambda_min": lam, "samples": W,
            "clipped": bool(np.any((U < lo) | (U > hi))), "tracking_cost": float(np.mean(cost))}


def run_mpcx_plant(scenario: MPCXPlantScenario, *, runs: int | None = None, seed: int | None = None, jobs=1,
                   progress: bool = False) -> MPCXResult:
    """Run an MPC-with-excitation scenario of a nonlinear plant (see the module docstring).

    Parameters
    ----------
    scenario : MPCXPlantScenario
    runs : int, optional
        Monte Carlo runs (overrides validation.runs; 0: the single run only).
    seed : int, optional
        Root seed (overrides the scenario's).
    jobs : int
        Processes of the Monte Carlo (its numbers do not depend on it).
    progress : bool
        Phase lines on stderr.

    Returns
    -------
    MPCXResult
        result.json's numbers, and the runs with and without excitation.
    """
    t0 = time.perf_counter()
    s = scenario
    seed = s.seed if seed is None else seed
    runs = s.validation.runs if runs is None else runs
    a, ex, op = s.application, s.excitation, s.operation
    truth_model = s.build_model()
    _, ctrl = _controller(s.mpc_scenario(), "slmpc")
    settings = ctrl.settings
    _check_condensed(settings)
    initial = truth_model.with_theta(np.asarray(s.initial.theta, float))
    phase(progress, "V_app: the plant's MPC closed loop, compiled …")
    cost = _app_cost(s, truth_model, settings)
    v_init = float(cost(initial.theta))
    phase(progress, f"V''_app at the first model ({a.hessian}), the requirement …")
    H0 = _hessian(s, _app_cost(s, initial, settings))
    R = requirement_for(H0, gamma=a.gamma, alpha=a.alpha, lambda0=1.0, kappa=a.kappa, dof=a.dof)
    kw = dict(x0=s.start(), steps=op.steps, gamma=a.gamma, window=ex.window,
              reidentify_every=ex.reidentify_every, warmup=op.warmup, n_starts=ex.n_starts,
              truth_substeps=a.substeps, catch_up=ex.catch_up, margin=ex.margin, accept=ex.accept_rse or None,
              requirement_at=_RequirementAt(s, settings) if a.update_requirement else None)
    setup = _Setup(truth_model.plant, initial, settings, cost, R, kw)
    phase(progress, f"the loop with excitation over {op.steps} samples and, with the same noise, without …")
    on = setup.run(True, seed)
    off = setup.run(False, seed)
    phase(progress, "a separate PRBS experiment of the same information …")
    separate = _separate_experiment(s, truth_model.plant, initial, settings, R)
    met = [e["window_met"] for e in on.estimates if e.get("window_met") is not None]
    out = {
        "scenario": s.to_dict(), "kind": "mpcx",
        "initial_model": {"theta": initial.theta, "v_app": v_init},
        "requirement": {"matrix": R, "hessian_at_initial_model": H0, "gamma": a.gamma, "alpha": a.alpha,
                        "kappa": a.kappa, "window": ex.window, "units": "Σ ψᵀ diag(1/σ²) ψ"},
        "reidentification": {
            "application_ok": on.application_ok, "samples_to_requirement": on.samples_to_requirement,
            "model_v_app": on.model_v_app, "estimates": on.estimates,
            "without_excitation": {"application_ok": off.application_ok,
                                   "samples_to_requirement": off.samples_to_requirement,
                                   "model_v_app": off.model_v_app, "estimates": off.estimates}},
        "excitation": {"cost": on.tracking_cost - off.tracking_cost, "tracking_cost": on.tracking_cost,
                       "tracking_cost_without": off.tracking_cost,
                       "tracking_cost_first_window": on.first_window_cost,
                       "tracking_cost_first_window_without": off.first_window_cost,
                       "infeasible_samples": on.excitation_infeasible,
                       "windows_met": int(sum(met)), "windows_checked": len(met),
                       "input_rms": float(np.sqrt(np.mean(on.u[op.warmup:] ** 2))),
                       "max_state_error": on.max_state_error, "max_state_error_without": off.max_state_error,
                       "step_ms_median": 1e3 * on.step_seconds},
        "separate_experiment": separate,
        "status": Status.COMPLETED,
        "steps": op.steps,
    }
    if runs:
        phase(progress, f"Monte Carlo: {runs} noise realizations, with and without excitation …")
        out["validation"] = _monte_carlo(setup, runs, seed, jobs, ex.window, ex.reidentify_every,
                                         op.steps - op.warmup, a.alpha)
    out["seconds"] = time.perf_counter() - t0
    return MPCXResult(out, on, off)


@dataclass(frozen=True, eq=False)
class _MCRun:
    setup: _Setup

    def __call__(self, ss):
        on = self.setup.run(True, ss)
        off = self.setup.run(False, ss)
        met = [e["window_met"] for e in on.estimates if e.get("window_met") is not None]
        return {"first_on": on.samples_to_requirement, "first_off": off.samples_to_requirement,
                "end_on": on.application_ok, "end_off": off.application_ok, "met": int(sum(met)),
                "checked": len(met), "track_on": on.tracking_cost, "track_off": off.tracking_cost,
                "first_window_on": on.first_window_cost}


def _monte_carlo(setup, runs: int, seed, jobs, window: int, every: int, operating: int, alpha: float) -> dict:
    """Over ``runs`` noise realizations: the fraction whose first re-identified model (after one
    window) is good enough, at the end, and by each re-identification (``every`` samples over
    the ``operating`` samples after the warm-up), with and without excitation."""
    rows = parallel_map(_MCRun(setup), list(np.random.SeedSequence(seed).spawn(runs)), jobs=jobs)
    first = window

    def frac(xs):
        p = float(np.mean(xs))
        return p, float(math.sqrt(max(p * (1 - p), 0.0) / runs))

    ok_on, se_on = frac([r["first_on"] == first for r in rows])
    ok_off, se_off = frac([r["first_off"] == first for r in rows])
    end_on, se_end = frac([r["end_on"] for r in rows])
    out = {
        "runs": runs,
        "fraction_first_window_ok": ok_on, "stderr": se_on,
        "fraction_first_window_ok_without_excitation": ok_off, "stderr_without_excitation": se_off,
        "fraction_ok_at_end": end_on, "stderr_at_end": se_end,
        "fraction_ok_at_end_without_excitation": float(np.mean([r["end_off"] for r in rows])),
        "windows_met_fraction": float(np.sum([r["met"] for r in rows]) /
                                      max(np.sum([r["checked"] for r in rows]), 1)),
        "median_tracking_cost": float(np.median([r["track_on"] for r in rows])),
        "median_tracking_cost_without": float(np.median([r["track_off"] for r in rows])),
        "median_first_window_cost": float(np.median([r["first_window_on"] for r in rows]))}
    # the fraction of runs whose model has met the requirement by each re-identification:
    # the first window is planned in the first model's measure of information (V''_app and
    # ψ at a θ̂ 20 % off), the later ones in a re-identified model's
    times = list(range(window, operating + 1, every))
    by = {str(k): float(np.mean([r["first_on"] is not None and r["first_on"] <= k for r in rows]))
          for k in times}
    out["fraction_ok_by_sample"] = by
    out["samples_to_alpha"] = next((int(k) for k, p in by.items() if meets_alpha(p, alpha, runs)), None)
    out["samples_to_requirement"] = [r["first_on"] for r in rows]
    out["runs_for_a_verdict"] = verdict_runs(alpha)
    out["meets_alpha"] = meets_alpha(ok_on, alpha, runs)
    return out


def _check_condensed(settings) -> None:
    """The excitation MPC runs the condensed one-iteration MPC: refuse what it leaves out."""
    why = beyond_condensed(settings)
    if why:
        raise ScenarioError("mpc: the excitation MPC does not cover " + ", ".join(why) + " (it runs one "
                            "iteration along the trajectory, RK4, input bounds only); change those settings",
                            field="mpc")
