"""MPC with excitation for a nonlinear plant (``kind = "mpcx"`` with a [plant] table).

The scenario names a built-in plant (its parameters are the truth θ₀), its MPC and the task
whose closed loop defines the application exactly as a plant-design scenario does ([plant],
[task], [mpc], [model]: the free parameters, what is measured and its noise), the MPC's first,
wrong θ̂ ([initial]), the accuracy the application needs ([application]: γ, α, the margin κ,
how V''_app is computed), the excitation ([excitation]: the information window, the
re-identification period, the stabilizing feedback of the predictor that re-identifies the
plant in operation), the operation ([operation]: the start, the samples, the warm-up) and the
Monte Carlo ([validation]). :func:`run_mpcx_plant` runs

* V''_app of the plant's MPC at the first model θ̂₀ (by automatic differentiation through its
  closed loop) and the requirement R = κ γ χ²_α/2 · V''_app in units of the measurements'
  inverse noise variances;
* the loop with excitation and, with the same noise, without it;
* a separate experiment instead: the plant held at its operating point by the feedback and
  driven by the least-amplitude PRBS whose information, in θ̂₀, meets R over one window;
  its tracking cost is that of stopping to identify;
* a Monte Carlo over ``validation.runs`` noise realizations: the fraction of runs whose first
  re-identified model (after one window of operation) meets V_app(θ̂) ≤ 1/γ, and whose
  model meets it at the end, with and without excitation,

and returns result.json's content (the keys of the linear mpcx scenarios).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from idmpc.scenario.mpc import MPCScenario, MPCSpec, PlantSpec, TaskSpec
from idmpc.scenario.mpcx import MPCXValidationSpec
from idmpc.scenario.plant_design import PlantModelSpec, build_plant, build_plant_model, check_plant_model
from idmpc.scenario.schema import ScenarioError, _check_fields, _fail, check_name

__all__ = ["MPCXPlantScenario", "run_mpcx_plant"]


@dataclass(frozen=True)
class InitialThetaSpec:
    """[initial]: the MPC's first model."""

    theta: tuple[float, ...] = ()      # θ̂₀ in the order of model.free

    def __post_init__(self):
        _check_fields(self, "initial")


@dataclass(frozen=True)
class PlantMPCXApplicationSpec:
    """[application]: how accurate the re-identified model must be for the plant's MPC."""

    gamma: float = 1e4
    alpha: float = 0.95
    kappa: float = 1.2
    dof: str = "rank"
    hessian: str = "ad"                 # "ad" (through the closed loop) or "central"
    semantics: str = "controller"
    substeps: int = 20                  # RK4 substeps of the true plant
    update_requirement: bool = False    # V''_app re-evaluated at each re-identified model

    def __post_init__(self):
        _check_fields(self, "application")
        if not 0 < self.alpha < 1:
            _fail("application.alpha", f"must lie in (0, 1), got {self.alpha}")
        for name in ("gamma", "kappa"):
            if getattr(self, name) <= 0:
                _fail(f"application.{name}", f"must be positive, got {getattr(self, name)}")
        if self.kappa < 1:
            _fail("application.kappa", f"must be ≥ 1 (a margin on the requirement), got {self.kappa}")
        if self.dof not in ("rank", "full"):
            _fail("application.dof", f"must be 'rank' or 'full', got {self.dof!r}")
        if self.hessian not in ("ad", "central"):
            _fail("application.hessian", f"must be 'ad' or 'central', got {self.hessian!r}")
        if self.semantics not in ("controller", "model"):
            _fail("application.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")
        if self.substeps < 1:
            _fail("application.substeps", f"must be ≥ 1, got {self.substeps}")


@dataclass(frozen=True)
class PlantExcitationSpec:
    """[excitation]: the excitation MPC's window and the re-identification."""

    window: int = 500
    reidentify_every: int = 100
    n_starts: int = 2                  # random starts of each re-identification besides θ̂
    catch_up: float = 5.0
    margin: float = 0.05
    accept_rse: float = 0.1            # take θ̂ when every relative std error is ≤ this (0: always)
    x_op: tuple[float, ...] = ()       # the operating point of the predictor's feedback
    feedback: str = "lqr"              # "lqr" (plants unstable at x_op) or "none"
    feedback_state_weight: tuple[float, ...] = ()
    feedback_input_weight: tuple[float, ...] = ()

    def __post_init__(self):
        _check_fields(self, "excitation")
        if self.reidentify_every < 1:
            _fail("excitation.reidentify_every", f"must be ≥ 1, got {self.reidentify_every}")
        if self.n_starts < 0:
            _fail("excitation.n_starts", f"must be ≥ 0, got {self.n_starts}")
        if self.catch_up <= 0:
            _fail("excitation.catch_up", f"must be positive, got {self.catch_up}")
        if self.margin < 0:
            _fail("excitation.margin", f"must be ≥ 0, got {self.margin}")
        if self.accept_rse < 0:
            _fail("excitation.accept_rse", f"must be ≥ 0 (0: take every estimate), got {self.accept_rse}")
        if self.feedback not in ("none", "lqr"):
            _fail("excitation.feedback", f"must be 'none' or 'lqr', got {self.feedback!r}")


@dataclass(frozen=True)
class PlantOperationSpec:
    """[operation]: where the plant starts and how long it runs."""

    x0: tuple[float, ...] = ()         # default: the task's target
    steps: int = 1100
    warmup: int = 100

    def __post_init__(self):
        _check_fields(self, "operation")
        if self.warmup < 0:
            _fail("operation.warmup", f"must be ≥ 0, got {self.warmup}")


@dataclass(frozen=True)
class MPCXPlantScenario:
    """An MPC-with-excitation scenario of a nonlinear plant (see the module docstring)."""

    name: str = "mpcx-plant"
    description: str = ""
    kind: str = "mpcx"
    seed: int = 0
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCSpec = field(default_factory=MPCSpec)
    model: PlantModelSpec = field(default_factory=PlantModelSpec)
    initial: InitialThetaSpec = field(default_factory=InitialThetaSpec)
    application: PlantMPCXApplicationSpec = field(default_factory=PlantMPCXApplicationSpec)
    excitation: PlantExcitationSpec = field(default_factory=PlantExcitationSpec)
    operation: PlantOperationSpec = field(default_factory=PlantOperationSpec)
    validation: MPCXValidationSpec = field(default_factory=lambda: MPCXValidationSpec(runs=20))

    def __post_init__(self):
        check_name(self.name)
        if self.kind != "mpcx":
            _fail("kind", f"must be 'mpcx', got {self.kind!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            _fail("seed", f"must be an integer ≥ 0, got {self.seed!r}")
        plant = self.build_plant()
        mo, ex, op = self.model, self.excitation, self.operation
        check_plant_model(plant, mo, ex, "excitation")
        if not mo.noise_std:
            _fail("model.noise_std", "is required: the measurements' noise standard deviations [their units] "
                  "set the information's scale and the simulated noise")
        th = self.initial.theta
        if len(th) != len(mo.free):
            _fail("initial.theta", f"must have {len(mo.free)} entries (θ̂₀ of {', '.join(mo.free)}), got "
                  f"{len(th)}")
        for name, v in zip(mo.free, th, strict=True):
            if float(plant.parameters[name]) > 0 and not v > 0:
                _fail("initial.theta", f"{name} is a positive parameter: θ̂₀ must be > 0, got {v}")
        if op.x0 and len(op.x0) != plant.n:
            _fail("operation.x0", f"must have {plant.n} entries (states {', '.join(plant.states)}), got "
                  f"{len(op.x0)}")
        if ex.window <= self.mpc.horizon:
            _fail("excitation.window", f"must exceed mpc.horizon = {self.mpc.horizon} (the window holds the "
                  f"plan and a past), got {ex.window}")
        if op.steps < op.warmup + ex.window:
            _fail("operation.steps", f"must be ≥ warmup + excitation.window = {op.warmup + ex.window} (one "
                  f"window of operating data before the first re-identification), got {op.steps}")

    def build_plant(self):
        return build_plant(self.plant)

    def mpc_scenario(self) -> MPCScenario:
        """The plant's MPC as an MPC scenario (its controller is built the same way)."""
        return MPCScenario(name=self.name, plant=self.plant, task=self.task, mpc=self.mpc)

    def build_model(self):
        """The PlantModel at the truth θ₀, with the predictor's feedback."""
        ex = self.excitation
        return build_plant_model(self.build_plant(), self.model, self.mpc.Ts, x_op=ex.x_op or self._target(),
                                 feedback=ex.feedback, state_weight=ex.feedback_state_weight,
                                 input_weight=ex.feedback_input_weight, where="excitation")

    def _target(self) -> tuple:
        return tuple(self.task.target or self.task.x0)

    def start(self) -> np.ndarray:
        return np.asarray(self.operation.x0 or self.excitation.x_op or self._target(), float)

    def to_dict(self, used_only: bool = False) -> dict:
        out = dataclasses.asdict(self)
        if used_only:
            out["task"] = {k: v for k, v in out["task"].items() if k not in self.task.unused_fields()}
        return out


def load_mpcx_plant_scenario(data: dict, overrides: dict | None = None) -> MPCXPlantScenario:
    """An :class:`MPCXPlantScenario` from parsed TOML (with dotted overrides)."""
    from idmpc.scenario.schema import build_with_overrides

    return build_with_overrides(MPCXPlantScenario, data, overrides or {})


# ------------------------------------------------------------------------------ the run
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
        from idmpc.sim.plant_excitation_loop import run_plant_excitation_loop

        return run_plant_excitation_loop(self.truth, self.initial, self.settings,
                                         requirement=self.requirement, cost=self.cost,
                                         excitation=excitation, seed=seed, **self.kw)


def _app_cost(s, model, settings):
    from idmpc.application.plant_cost import PlantApplicationCost

    app_model = dataclasses.replace(model, feedback=None, x0=None, _cache={})
    steps = max(1, round(s.task.duration / s.mpc.Ts))
    return PlantApplicationCost(app_model, settings, np.asarray(s.task.x0, float), steps,
                                semantics=s.application.semantics, substeps=s.application.substeps,
                                engine=s.mpc.engine)


def _hessian(s, cost):
    from idmpc.scenario.pipeline import _psd

    a = s.application
    if a.hessian == "ad":
        from idmpc.application.plant_ad import ad_hessian

        H = ad_hessian(cost).matrix
    else:
        from idmpc.application import central_difference_hessian

        H = central_difference_hessian(cost, gamma=a.gamma).matrix
    H, _ = _psd(H)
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
        from idmpc.control.excitation import requirement_for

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
    from idmpc.control.excitation import whitened
    from idmpc.control.plant_excitation import window_information
    from idmpc.nmpc.discretize import rk4_function
    from idmpc.nmpc.problem import mpc_problem
    from idmpc.signals import prbs

    W, m = s.excitation.window, truth.m
    w = np.column_stack([prbs(W, seed=1 + j).values for j in range(m)])
    K, xop = initial.feedback if initial.feedback is not None else (np.zeros((m, truth.n)), initial.x0)
    xop = np.asarray(xop, float)
    F = rk4_function(truth, s.mpc.Ts, s.application.substeps)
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

    Fm = rk4_function(initial.plant, s.mpc.Ts, initial.substeps)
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
    cost = [problem.stage_cost(truth, X[k], U[k], U[k - 1] if k else U[k], k * s.mpc.Ts) for k in range(W)]
    lo, hi = problem.u_lower, problem.u_upper
    return {"amplitude": amp, "lambda_min": lam, "samples": W,
            "clipped": bool(np.any((U < lo) | (U > hi))), "tracking_cost": float(np.mean(cost))}


def run_mpcx_plant(scenario: MPCXPlantScenario, *, runs: int | None = None, seed: int | None = None, jobs=1,
                   progress: bool = False) -> dict:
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
    dict
        result.json's content, with the runs under ``_runs`` (with and without excitation).
    """
    import time

    from idmpc.control.excitation import requirement_for
    from idmpc.nmpc.problem import beyond_condensed
    from idmpc.parallel import parallel_map
    from idmpc.scenario.mpc import _controller
    from idmpc.scenario.pipeline import _phase

    t0 = time.perf_counter()
    s = scenario
    seed = s.seed if seed is None else seed
    runs = s.validation.runs if runs is None else runs
    a, ex, op = s.application, s.excitation, s.operation
    truth_model = s.build_model()
    _, ctrl = _controller(s.mpc_scenario(), "slmpc")
    settings = ctrl.settings
    why = beyond_condensed(settings)
    if why:
        raise ScenarioError("mpc: the excitation MPC does not cover " + ", ".join(why) + " (it runs one "
                            "iteration along the trajectory, RK4, input bounds only); change those settings",
                            field="mpc")
    initial = truth_model.with_theta(np.asarray(s.initial.theta, float))
    _phase(progress, "V_app: the plant's MPC closed loop, compiled …")
    cost = _app_cost(s, truth_model, settings)
    v_init = float(cost(initial.theta))
    _phase(progress, f"V''_app at the first model ({a.hessian}), the requirement …")
    H0 = _hessian(s, _app_cost(s, initial, settings))
    R = requirement_for(H0, gamma=a.gamma, alpha=a.alpha, lambda0=1.0, kappa=a.kappa, dof=a.dof)
    kw = dict(x0=s.start(), steps=op.steps, gamma=a.gamma, window=ex.window,
              reidentify_every=ex.reidentify_every, warmup=op.warmup, n_starts=ex.n_starts,
              truth_substeps=a.substeps, catch_up=ex.catch_up, margin=ex.margin, accept=ex.accept_rse or None,
              requirement_at=_RequirementAt(s, settings) if a.update_requirement else None)
    setup = _Setup(truth_model.plant, initial, settings, cost, R, kw)
    _phase(progress, f"the loop with excitation over {op.steps} samples and, with the same noise, without …")
    on = setup.run(True, seed)
    off = setup.run(False, seed)
    _phase(progress, "a separate PRBS experiment of the same information …")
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
        "status": "completed",
        "steps": op.steps,
    }
    if runs:
        _phase(progress, f"Monte Carlo: {runs} noise realizations, with and without excitation …")
        rows = parallel_map(_MCRun(setup), list(np.random.SeedSequence(seed).spawn(runs)), jobs=jobs)
        first = ex.window

        def frac(xs):
            p = float(np.mean(xs))
            return p, float(math.sqrt(max(p * (1 - p), 0.0) / runs))

        ok_on, se_on = frac([r["first_on"] == first for r in rows])
        ok_off, se_off = frac([r["first_off"] == first for r in rows])
        end_on, se_end = frac([r["end_on"] for r in rows])
        out["validation"] = {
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
        times = list(range(ex.window, op.steps - op.warmup + 1, ex.reidentify_every))
        by = {str(k): float(np.mean([r["first_on"] is not None and r["first_on"] <= k for r in rows]))
              for k in times}
        out["validation"]["fraction_ok_by_sample"] = by
        from idmpc.scenario.mpcx import meets_alpha

        out["validation"]["samples_to_alpha"] = next((int(k) for k, p in by.items()
                                                      if meets_alpha(p, a.alpha, runs)), None)
        out["validation"]["samples_to_requirement"] = [r["first_on"] for r in rows]
        out["validation"]["meets_alpha"] = meets_alpha(ok_on, a.alpha, runs)
    out["seconds"] = time.perf_counter() - t0
    out["_runs"] = (on, off)
    return out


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
