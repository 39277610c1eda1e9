"""An MPC-with-excitation scenario for a linear output-error plant, run: the loops with and
without excitation, the separate experiment, the Monte Carlo (see :mod:`idmpc.scenario.mpcx`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from idmpc.application import ApplicationCost, central_difference_hessian
from idmpc.control import MPCSettings
from idmpc.control.excitation import requirement_for, sensitivity_system
from idmpc.control.prediction import as_statespace
from idmpc.design.problem import generalized_eig_max
from idmpc.parallel import parallel_map
from idmpc.scenario.mpcx import MPCXScenario
from idmpc.scenario.mpcx_plant import MPCXPlantScenario
from idmpc.signals import prbs
from idmpc.sim.excitation_loop import run_excitation_loop
from idmpc.status import Status
from idmpc.studies.common import MPCXResult, meets_alpha, phase, verdict_runs
from idmpc.studies.mpcx_plant import run_mpcx_plant


def _application(s: MPCXScenario):
    a = s.application
    spec = MPCSettings(horizon=a.horizon, input_weight=a.input_weight)
    P, L = a.reference_period, a.reference_length
    ref = a.reference_amplitude * np.where((np.arange(L) % P) < P // 2, 1.0, -1.0)
    truth, initial = s.model.build(), s.initial.build("initial")
    cost = ApplicationCost(truth, spec, ref)              # the true V_app: the simulation's oracle
    H0 = central_difference_hessian(ApplicationCost(initial, spec, ref), gamma=a.gamma).matrix
    R = requirement_for(H0, gamma=a.gamma, alpha=a.alpha, lambda0=s.model.lambda0, kappa=a.kappa)
    update = _RequirementAt(spec, ref, a.gamma, a.alpha, a.kappa) if a.update_requirement else None
    return truth, initial, cost, H0, R, update


@dataclass(frozen=True, eq=False)
class _RequirementAt:
    """R at a re-identified model: V''_app of the application built on it, and λ̂ (picklable)."""

    spec: object
    reference: np.ndarray
    gamma: float
    alpha: float
    kappa: float

    def __call__(self, model, lambda_hat):
        cost = ApplicationCost(model, self.spec, self.reference)
        H = central_difference_hessian(cost, gamma=self.gamma).matrix
        w = np.linalg.eigvalsh(0.5 * (H + H.T))
        if not np.all(np.isfinite(H)) or w[0] <= 0:
            return None        # an estimate the application cannot even be built on: keep R
        return requirement_for(H, gamma=self.gamma, alpha=self.alpha, lambda0=lambda_hat, kappa=self.kappa)


def _separate_experiment(s, truth, initial, R) -> dict:
    """Stop tracking for one window and run the least-amplitude PRBS (around the operating
    input) whose information, in the MPC's model, meets R: the tracking cost of that window."""
    W = s.mpc.window
    w = prbs(W, seed=1).values
    A, B, C = sensitivity_system(initial)
    x, psi = np.zeros(A.shape[0]), []
    for ut in w:
        psi.append(C @ x)
        x = A @ x + B[:, 0] * ut
    P = np.array(psi)
    amp = math.sqrt(generalized_eig_max(R, P.T @ P))             # information ∝ amplitude²
    lo, hi = s.mpc.u_bounds
    (num, den), _ = truth.transfer_functions()
    u_op = s.operation.reference * float(np.sum(den) / np.sum(num))   # the set point's input
    u = np.clip(u_op + amp * w, lo, hi)
    A0, B0, C0, _ = as_statespace(truth)
    # the plant at its operating point, then the experiment (noise-free: the cost of the
    # excitation itself, the noise's share is the same for every option)
    xg = np.linalg.solve(np.eye(A0.shape[0]) - A0, B0[:, 0] * u_op)
    err = []
    for ut in u:
        err.append(float((C0 @ xg)[0]) - s.operation.reference)
        xg = A0 @ xg + B0[:, 0] * ut
    return {"amplitude": amp, "clipped": bool(np.any((u_op + amp * w < lo) | (u_op + amp * w > hi))),
            "samples": W, "tracking_cost": float(np.mean(np.square(err)) + s.model.lambda0)}


def run_mpcx(scenario, *, runs: int | None = None, seed: int | None = None, jobs=1,
             progress: bool = False) -> MPCXResult:
    """Run an MPC-with-excitation scenario (see the module docstring).

    Parameters
    ----------
    scenario : MPCXScenario or MPCXPlantScenario
        A linear OE plant, or a nonlinear plant under its own MPC (run by
        :func:`~idmpc.studies.mpcx_plant.run_mpcx_plant`).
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
        result.json's numbers, and the runs with and without excitation (for the figures).
    """
    if isinstance(scenario, MPCXPlantScenario):
        return run_mpcx_plant(scenario, runs=runs, seed=seed, jobs=jobs, progress=progress)
    t0 = time.perf_counter()
    s = scenario
    seed = s.seed if seed is None else seed
    runs = s.validation.runs if runs is None else runs
    phase(progress, "V''_app of the application at the first model, the requirement …")
    truth, initial, cost, H0, R, update = _application(s)
    a, m, o = s.application, s.mpc, s.operation
    kw = dict(reference=o.reference, steps=o.steps, warmup=o.warmup, lambda0=s.model.lambda0, cost=cost,
              gamma=a.gamma, requirement=R, horizon=m.horizon, window=m.window,
              reidentify_every=m.reidentify_every, input_weight=m.input_weight, u_bounds=tuple(m.u_bounds),
              requirement_at=update)
    phase(progress, "the loop with excitation and, with the same noise, without …")
    on = run_excitation_loop(truth, initial, excitation=True, seed=seed, **kw)
    off = run_excitation_loop(truth, initial, excitation=False, seed=seed, **kw)
    separate = _separate_experiment(s, truth, initial, R)

    def first_window(run):
        sl = slice(o.warmup, o.warmup + m.window)
        return float(np.mean((run.y[sl] - run.r[sl]) ** 2))

    out = {
        "scenario": s.to_dict(), "kind": "mpcx",
        "requirement": {"matrix": R, "hessian_at_initial_model": H0, "gamma": a.gamma, "alpha": a.alpha,
                        "kappa": a.kappa, "window": m.window},
        "reidentification": {
            "application_ok": on.application_ok, "samples_to_requirement": on.samples_to_requirement,
            "estimates": on.estimates,
            "without_excitation": {"application_ok": off.application_ok,
                                   "samples_to_requirement": off.samples_to_requirement,
                                   "estimates": off.estimates}},
        "excitation": {"cost": on.tracking_cost - off.tracking_cost, "tracking_cost": on.tracking_cost,
                       "tracking_cost_without": off.tracking_cost,
                       # the window whose data the first re-identification uses: what the
                       # excitation costs to deliver one window's information (compare with
                       # the separate experiment's tracking_cost)
                       "tracking_cost_first_window": first_window(on),
                       "tracking_cost_first_window_without": first_window(off),
                       "infeasible_samples": on.excitation_infeasible},
        "separate_experiment": separate,
        "status": Status.COMPLETED,
        "steps": o.steps,
    }
    if runs:
        phase(progress, f"Monte Carlo: {runs} noise realizations, with and without excitation …")
        out["validation"] = _monte_carlo(truth, initial, kw, runs, seed, jobs, m.window, a.alpha)
    out["seconds"] = time.perf_counter() - t0
    return MPCXResult(out, on, off)


@dataclass(frozen=True, eq=False)
class _MCRun:
    truth: object
    initial: object
    kw: dict

    def __call__(self, ss):
        on = run_excitation_loop(self.truth, self.initial, excitation=True, seed=ss, **self.kw)
        off = run_excitation_loop(self.truth, self.initial, excitation=False, seed=ss, **self.kw)
        return on.samples_to_requirement, off.samples_to_requirement, on.tracking_cost, off.tracking_cost


def _monte_carlo(truth, initial, kw, runs: int, seed, jobs, window: int, alpha: float) -> dict:
    """The fraction of ``runs`` noise realizations whose first re-identified model (after one
    window) is good enough, with and without excitation, with binomial standard errors."""
    seeds = np.random.SeedSequence(seed).spawn(runs)
    task = _MCRun(truth, initial, kw)
    rows = parallel_map(task, list(seeds), jobs=jobs)
    first = window
    ok_on = np.array([r[0] == first for r in rows], float)
    ok_off = np.array([r[1] == first for r in rows], float)
    track = np.array([r[2] for r in rows])
    track_off = np.array([r[3] for r in rows])

    def se(p):
        return float(math.sqrt(max(p * (1 - p), 0.0) / runs))

    out = {
        "runs": runs,
        "fraction_first_window_ok": float(ok_on.mean()), "stderr": se(float(ok_on.mean())),
        "fraction_first_window_ok_without_excitation": float(ok_off.mean()),
        "stderr_without_excitation": se(float(ok_off.mean())),
        "median_tracking_cost": float(np.median(track)),
        "median_tracking_cost_without": float(np.median(track_off))}
    out["runs_for_a_verdict"] = verdict_runs(alpha)
    out["meets_alpha"] = meets_alpha(float(ok_on.mean()), alpha, runs)
    return out
