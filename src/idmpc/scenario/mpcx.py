"""MPC-with-excitation scenarios (``kind = "mpcx"``), run by ``idmpc mpc``.

A scenario names the true output-error system ([model]), the MPC's first, wrong model
([initial]), the application whose accuracy the re-identified model must reach
([application]: a linear MPC tracking a reference, γ, α, the margin κ), the excitation MPC
([mpc]: horizon, window, bounds, re-identification period) and the operation ([operation]:
the set point, the samples, the warm-up). :func:`run_mpcx` runs

* the loop with excitation and, with the same noise, without it (the excitation's cost);
* a separate experiment instead: the plant taken off its set point for one window and
  driven by the least-amplitude PRBS (around the operating input) whose information meets
  the same requirement — the tracking cost of stopping to identify;
* a Monte Carlo over ``validation.runs`` noise realizations: the fraction of runs whose first
  re-identified model meets V_app(θ̂) ≤ 1/γ, with and without excitation,

and returns result.json's content.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idmpc.scenario.schema import ScenarioError, _check_fields, _fail, check_name

__all__ = ["MPCXScenario", "run_mpcx"]


@dataclass(frozen=True)
class OEModelSpec:
    """[model] / [initial]: an output-error model b, f (and the noise variance for the truth)."""

    b: tuple[float, ...] = (0.5,)
    f: tuple[float, ...] = (-0.8,)
    nk: int = 1
    lambda0: float = 0.01

    def __post_init__(self):
        _check_fields(self, "model")
        if not self.b:
            _fail("model.b", "needs at least one coefficient")
        if self.nk < 1:
            _fail("model.nk", f"must be ≥ 1 (u(t) cannot act on y(t)), got {self.nk}")
        if self.lambda0 <= 0:
            _fail("model.lambda0", f"must be positive, got {self.lambda0}")

    def build(self, where: str = "model"):
        from idmpc.models import output_error

        try:
            return output_error(list(self.b), list(self.f), nk=self.nk)
        except ValueError as exc:
            _fail(where, str(exc))


@dataclass(frozen=True)
class MPCXApplicationSpec:
    """[application]: the MPC whose accuracy matters, and how much."""

    horizon: int = 10
    input_weight: float = 0.01
    reference_amplitude: float = 1.0
    reference_period: int = 100
    reference_length: int = 200
    gamma: float = 3000.0
    alpha: float = 0.95
    kappa: float = 1.2
    update_requirement: bool = False    # re-evaluate V''_app (and λ̂) at each re-identified model

    def __post_init__(self):
        _check_fields(self, "application")
        if not 0 < self.alpha < 1:
            _fail("application.alpha", f"must lie in (0, 1), got {self.alpha}")
        for name in ("gamma", "kappa"):
            if getattr(self, name) <= 0:
                _fail(f"application.{name}", f"must be positive, got {getattr(self, name)}")
        if self.kappa < 1:
            _fail("application.kappa", f"must be ≥ 1 (a margin on the requirement), got {self.kappa}")
        if self.reference_period < 2 or self.reference_length < self.reference_period:
            _fail("application.reference_period", "must be ≥ 2 and ≤ reference_length")


@dataclass(frozen=True)
class MPCXControllerSpec:
    """[mpc]: the excitation MPC."""

    horizon: int = 10
    input_weight: float = 0.01
    u_bounds: tuple[float, float] = (-3.0, 3.0)
    window: int = 200
    reidentify_every: int = 50

    def __post_init__(self):
        _check_fields(self, "mpc", inf_ok=("u_bounds",))
        if self.horizon < 1:
            _fail("mpc.horizon", f"must be ≥ 1, got {self.horizon}")
        if self.window < self.horizon:
            _fail("mpc.window", f"must be ≥ mpc.horizon = {self.horizon}, got {self.window}")
        if self.reidentify_every < 1:
            _fail("mpc.reidentify_every", f"must be ≥ 1, got {self.reidentify_every}")
        lo, hi = self.u_bounds
        if not lo < 0 < hi:
            _fail("mpc.u_bounds", f"must contain 0 strictly, got {list(self.u_bounds)}")


@dataclass(frozen=True)
class OperationSpec:
    """[operation]: the set point and how long the plant runs."""

    reference: float = 1.0
    steps: int = 600
    warmup: int = 150

    def __post_init__(self):
        _check_fields(self, "operation")
        if self.warmup < 0:
            _fail("operation.warmup", f"must be ≥ 0, got {self.warmup}")


@dataclass(frozen=True)
class MPCXValidationSpec:
    """[validation]: the Monte Carlo."""

    runs: int = 40

    def __post_init__(self):
        _check_fields(self, "validation")
        if self.runs < 0 or self.runs == 1:
            _fail("validation.runs", f"must be 0 or ≥ 2, got {self.runs}")


@dataclass(frozen=True)
class MPCXScenario:
    """An MPC-with-excitation scenario (see the module docstring)."""

    name: str = "mpcx"
    description: str = ""
    kind: str = "mpcx"
    seed: int = 0
    model: OEModelSpec = field(default_factory=OEModelSpec)
    initial: OEModelSpec = field(default_factory=lambda: OEModelSpec(b=(0.35,), f=(-0.6,)))
    application: MPCXApplicationSpec = field(default_factory=MPCXApplicationSpec)
    mpc: MPCXControllerSpec = field(default_factory=MPCXControllerSpec)
    operation: OperationSpec = field(default_factory=OperationSpec)
    validation: MPCXValidationSpec = field(default_factory=MPCXValidationSpec)

    def __post_init__(self):
        check_name(self.name)
        if self.kind != "mpcx":
            _fail("kind", f"must be 'mpcx', got {self.kind!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            _fail("seed", f"must be an integer ≥ 0, got {self.seed!r}")
        t, i = self.model, self.initial
        if (len(t.b), len(t.f), t.nk) != (len(i.b), len(i.f), i.nk):
            _fail("initial", f"must have the true model's orders (nb = {len(t.b)}, nf = {len(t.f)}, "
                  f"nk = {t.nk}): the MPC re-identifies that structure")
        o, m = self.operation, self.mpc
        if o.steps < o.warmup + m.window:
            _fail("operation.steps", f"must be ≥ warmup + mpc.window = {o.warmup + m.window} (one window "
                  f"of operating data before the first re-identification), got {o.steps}")

    def to_dict(self, used_only: bool = False) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


def load_mpcx_scenario(data: dict, overrides: dict | None = None) -> MPCXScenario:
    """An :class:`MPCXScenario` from parsed TOML (with dotted overrides)."""
    from idmpc.scenario.schema import build_with_overrides

    return build_with_overrides(MPCXScenario, data, overrides or {})


def _application(s: MPCXScenario):
    from idmpc.application import ApplicationCost, central_difference_hessian
    from idmpc.control import MPCSettings
    from idmpc.control.excitation import requirement_for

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
        from idmpc.application import ApplicationCost, central_difference_hessian
        from idmpc.control.excitation import requirement_for

        cost = ApplicationCost(model, self.spec, self.reference)
        H = central_difference_hessian(cost, gamma=self.gamma).matrix
        w = np.linalg.eigvalsh(0.5 * (H + H.T))
        if not np.all(np.isfinite(H)) or w[0] <= 0:
            return None        # an estimate the application cannot even be built on: keep R
        return requirement_for(H, gamma=self.gamma, alpha=self.alpha, lambda0=lambda_hat, kappa=self.kappa)


def _separate_experiment(s, truth, initial, R) -> dict:
    """Stop tracking for one window and run the least-amplitude PRBS (around the operating
    input) whose information, in the MPC's model, meets R: the tracking cost of that window."""
    from idmpc.control.excitation import sensitivity_system
    from idmpc.control.prediction import as_statespace
    from idmpc.design.problem import _gen_eig_max
    from idmpc.signals import prbs

    W = s.mpc.window
    w = prbs(W, seed=1).values
    A, B, C = sensitivity_system(initial)
    x, psi = np.zeros(A.shape[0]), []
    for ut in w:
        psi.append(C @ x)
        x = A @ x + B[:, 0] * ut
    P = np.array(psi)
    amp = math.sqrt(_gen_eig_max(R, P.T @ P))             # information ∝ amplitude²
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
             progress: bool = False) -> dict:
    """Run an MPC-with-excitation scenario (see the module docstring).

    Parameters
    ----------
    scenario : MPCXScenario or MPCXPlantScenario
        A linear OE plant, or a nonlinear plant under its own MPC (run by
        :func:`~idmpc.scenario.mpcx_plant.run_mpcx_plant`).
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
        result.json's content, with the runs under ``_runs`` (with and without excitation) for
        the figures.
    """
    import time

    from idmpc.parallel import parallel_map
    from idmpc.scenario.mpcx_plant import MPCXPlantScenario, run_mpcx_plant
    from idmpc.scenario.pipeline import _phase
    from idmpc.sim.excitation_loop import run_excitation_loop

    if isinstance(scenario, MPCXPlantScenario):
        return run_mpcx_plant(scenario, runs=runs, seed=seed, jobs=jobs, progress=progress)
    t0 = time.perf_counter()
    s = scenario
    seed = s.seed if seed is None else seed
    runs = s.validation.runs if runs is None else runs
    _phase(progress, "V''_app of the application at the first model, the requirement …")
    truth, initial, cost, H0, R, update = _application(s)
    a, m, o = s.application, s.mpc, s.operation
    kw = dict(reference=o.reference, steps=o.steps, warmup=o.warmup, lambda0=s.model.lambda0, cost=cost,
              gamma=a.gamma, requirement=R, horizon=m.horizon, window=m.window,
              reidentify_every=m.reidentify_every, input_weight=m.input_weight, u_bounds=tuple(m.u_bounds),
              requirement_at=update)
    _phase(progress, "the loop with excitation and, with the same noise, without …")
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
        "status": "completed",
        "steps": o.steps,
    }
    if runs:
        _phase(progress, f"Monte Carlo: {runs} noise realizations, with and without excitation …")
        seeds = np.random.SeedSequence(seed).spawn(runs)
        task = _MCRun(truth, initial, kw)
        rows = parallel_map(task, list(seeds), jobs=jobs)
        first = m.window
        ok_on = np.array([r[0] == first for r in rows], float)
        ok_off = np.array([r[1] == first for r in rows], float)
        track = np.array([r[2] for r in rows])
        track_off = np.array([r[3] for r in rows])

        def se(p):
            return float(math.sqrt(max(p * (1 - p), 0.0) / runs))

        out["validation"] = {
            "runs": runs,
            "fraction_first_window_ok": float(ok_on.mean()), "stderr": se(float(ok_on.mean())),
            "fraction_first_window_ok_without_excitation": float(ok_off.mean()),
            "stderr_without_excitation": se(float(ok_off.mean())),
            "median_tracking_cost": float(np.median(track)),
            "median_tracking_cost_without": float(np.median(track_off))}
        out["validation"]["meets_alpha"] = meets_alpha(float(ok_on.mean()), a.alpha, runs)
    out["seconds"] = time.perf_counter() - t0
    out["_runs"] = (on, off)
    return out


def meets_alpha(fraction: float, alpha: float, runs: int) -> bool:
    """A Monte Carlo fraction is consistent with a probability ≥ α: at least α minus three
    binomial standard errors at α (the observed fraction's own error would excuse a low one)."""
    return bool(fraction >= alpha - 3 * math.sqrt(alpha * (1 - alpha) / runs))


@dataclass(frozen=True, eq=False)
class _MCRun:
    truth: object
    initial: object
    kw: dict

    def __call__(self, ss):
        from idmpc.sim.excitation_loop import run_excitation_loop

        on = run_excitation_loop(self.truth, self.initial, excitation=True, seed=ss, **self.kw)
        off = run_excitation_loop(self.truth, self.initial, excitation=False, seed=ss, **self.kw)
        return on.samples_to_requirement, off.samples_to_requirement, on.tracking_cost, off.tracking_cost


def load(source, overrides=None):
    """An mpcx scenario from a TOML file or a built-in name: an :class:`MPCXScenario` (a
    linear OE plant), or with a [plant] table an
    :class:`~idmpc.scenario.mpcx_plant.MPCXPlantScenario`."""
    import tomllib
    from pathlib import Path

    from idmpc.scenario.builtin import builtin_path, builtin_scenarios

    path = Path(source)
    if not path.is_file() and not path.suffix:
        if source not in builtin_scenarios():
            raise ScenarioError(f"scenario {source!r} is neither a file nor a built-in")
        path = builtin_path(source)
    data = tomllib.loads(path.read_text())
    if "plant" in data:        # a nonlinear plant under its own MPC
        from idmpc.scenario.mpcx_plant import load_mpcx_plant_scenario

        return load_mpcx_plant_scenario(data, overrides)
    return load_mpcx_scenario(data, overrides)
