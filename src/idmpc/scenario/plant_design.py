"""Input design for a nonlinear plant whose application is its own MPC (``kind = "plant-design"``).

The scenario names a built-in plant, its MPC and task exactly as an MPC scenario does
([plant], [task], [mpc]), the free physical parameters and what is measured ([model]), the
experiment ([experiment]: N, α, γ, the operating point and the stabilizing feedback of a
closed-loop experiment), the segment dictionary ([design]) and the Monte Carlo ([validation]).
:func:`design_plant_experiment` runs

V''_app of the plant's MPC (central differences of the compiled closed loop) → the segment
design SDP (:mod:`idmpc.design.segments`) → the realized experiment, checked exactly →
the Monte Carlo (identify θ from each simulated experiment, V_app(θ̂) ≤ 1/γ in ≥ α of runs;
white noise of the same power alongside) → the least PRBS power that meets α by Monte Carlo,

and writes result.json with the keys of the linear designs.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc.errors import InputError
from idmpc.scenario.mpc import MPCScenario, MPCSpec, PlantSpec, TaskSpec
from idmpc.scenario.schema import ScenarioError, _check_fields, _fail, check_name

__all__ = ["PlantDesignResult", "PlantDesignScenario", "design_plant_experiment", "write_plant_outputs"]


@dataclass(frozen=True)
class PlantModelSpec:
    """[model]: θ and the measurements."""

    free: tuple[str, ...] = ()
    measured: tuple[str, ...] = ("output",)     # state names, or ["output"] for the plant's h(x)
    noise_std: tuple[float, ...] = ()          # σ of each measured quantity [its unit]
    substeps: int = 4                          # RK4 substeps per sample of the predictor

    def __post_init__(self):
        _check_fields(self, "model")
        if not self.free:
            _fail("model.free", "name the plant parameters to identify (e.g. [\"J\", \"Jr\", \"k\"])")
        if any(s <= 0 for s in self.noise_std):
            _fail("model.noise_std", f"must be positive standard deviations, got {list(self.noise_std)}")


@dataclass(frozen=True)
class PlantExperimentSpec:
    """[experiment]: the identification experiment."""

    N: int = 1500
    Ts: float = 0.02
    alpha: float = 0.95
    gamma: float = 100.0
    dof: str = "rank"
    x_op: tuple[float, ...] = ()               # operating point (an equilibrium at zero input)
    feedback: str = "none"                     # "none" or "lqr" (a stabilizing state feedback)
    feedback_state_weight: tuple[float, ...] = ()
    feedback_input_weight: tuple[float, ...] = ()

    def __post_init__(self):
        _check_fields(self, "experiment")
        if self.N < 2:
            _fail("experiment.N", f"must be ≥ 2, got {self.N}")
        if self.Ts <= 0:
            _fail("experiment.Ts", f"must be positive [s], got {self.Ts}")
        if not 0 < self.alpha < 1:
            _fail("experiment.alpha", f"must lie in (0, 1), got {self.alpha}")
        if self.gamma <= 0:
            _fail("experiment.gamma", f"must be positive, got {self.gamma}")
        if self.dof not in ("rank", "full"):
            _fail("experiment.dof", f"must be 'rank' or 'full', got {self.dof!r}")
        if self.feedback not in ("none", "lqr"):
            _fail("experiment.feedback", f"must be 'none' or 'lqr', got {self.feedback!r}")


@dataclass(frozen=True)
class PlantApplicationSpec:
    """[application]: how V_app compares the loops ([task] and [mpc] define the loop)."""

    semantics: str = "controller"
    substeps: int = 20                         # RK4 substeps of the true plant

    def __post_init__(self):
        _check_fields(self, "application")
        if self.semantics not in ("controller", "model"):
            _fail("application.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")


@dataclass(frozen=True)
class PlantHessianSpec:
    """[hessian]: V''_app by automatic differentiation through the closed loop ("ad"), or by
    central differences ("central", Richardson-extrapolated: "richardson"). With "ad" the
    central differences are computed too and compared in result.json."""

    method: str = "central"
    level: float = 1.0

    def __post_init__(self):
        _check_fields(self, "hessian")
        if self.method not in ("ad", "central", "richardson"):
            _fail("hessian.method", f"must be 'ad', 'central' or 'richardson' for a plant, got "
                  f"{self.method!r}")
        if self.level <= 0:
            _fail("hessian.level", f"must be positive, got {self.level}")


@dataclass(frozen=True)
class SegmentDesignSpec:
    """[design]: the segment dictionary and the objective."""

    length: int = 250
    tail: int | None = None
    levels: tuple[float, ...] = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0)
    kinds: tuple[str, ...] = ("prbs", "multisine", "chirp", "multilevel")
    holds: tuple[int, ...] = (1, 5, 25)
    bands: tuple[tuple[float, float], ...] = ((0.0, 0.05), (0.05, 0.2), (0.2, 1.0))
    amplitude: tuple[float, ...] | None = None
    objective: str = "input_power"
    power_budget: float | None = None

    def __post_init__(self):
        _check_fields(self, "design")
        if self.length < 8:
            _fail("design.length", f"must be ≥ 8 samples, got {self.length}")
        if not self.levels or any(not 0 < v <= 1 for v in self.levels):
            _fail("design.levels", f"must be fractions of the input bound in (0, 1], got {list(self.levels)}")
        if not self.kinds or any(k not in ("prbs", "multisine", "chirp", "multilevel") for k in self.kinds):
            _fail("design.kinds", "must name some of 'prbs', 'multisine', 'chirp', 'multilevel', got "
                  f"{list(self.kinds)}")
        if not self.holds or any(h < 1 for h in self.holds):
            _fail("design.holds", f"must be clock periods ≥ 1 [samples], got {list(self.holds)}")
        for b in self.bands:
            if len(b) != 2 or not 0 <= b[0] < b[1] <= 1:
                _fail("design.bands", f"each band is [lo, hi] with 0 ≤ lo < hi ≤ 1 (fractions of Nyquist), "
                      f"got {list(b)}")
        if self.objective not in ("input_power", "reference_power", "A", "E", "D"):
            _fail("design.objective", f"must be 'input_power', 'reference_power', 'A', 'E' or 'D', got "
                  f"{self.objective!r}")
        if self.objective in ("A", "E", "D") and self.power_budget is None:
            _fail("design.power_budget", f"objective {self.objective!r} maximizes information: give a power "
                  "budget")


@dataclass(frozen=True)
class PlantValidationSpec:
    """[validation]: the Monte Carlo."""

    runs: int = 200
    white: bool = True
    power_runs: int = 0          # runs per power of the least-PRBS-power search (0: skip it)

    def __post_init__(self):
        _check_fields(self, "validation")
        if self.runs < 0 or self.runs == 1:
            _fail("validation.runs", f"must be 0 (no validation) or ≥ 2, got {self.runs}")
        if self.power_runs < 0 or self.power_runs == 1:
            _fail("validation.power_runs", f"must be 0 (skip) or ≥ 2, got {self.power_runs}")


@dataclass(frozen=True)
class PlantDesignScenario:
    """A plant-design scenario (see the module docstring)."""

    name: str = "plant-design"
    description: str = ""
    kind: str = "plant-design"
    seed: int = 0
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCSpec = field(default_factory=MPCSpec)
    model: PlantModelSpec = field(default_factory=PlantModelSpec)
    experiment: PlantExperimentSpec = field(default_factory=PlantExperimentSpec)
    application: PlantApplicationSpec = field(default_factory=PlantApplicationSpec)
    hessian: PlantHessianSpec = field(default_factory=PlantHessianSpec)
    design: SegmentDesignSpec = field(default_factory=SegmentDesignSpec)
    validation: PlantValidationSpec = field(default_factory=PlantValidationSpec)

    def __post_init__(self):
        check_name(self.name)
        if self.kind != "plant-design":
            _fail("kind", f"must be 'plant-design', got {self.kind!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            _fail("seed", f"must be an integer ≥ 0, got {self.seed!r}")
        ex = self.experiment
        check_plant_model(self.build_plant(), self.model, ex, "experiment")
        if abs(self.mpc.Ts - ex.Ts) > 1e-12:
            _fail("experiment.Ts", f"must equal mpc.Ts = {self.mpc.Ts} (the MPC's sample time is the "
                  "identified model's), got {ex.Ts}")
        if ex.N <= len(self.model.free):
            _fail("experiment.N", f"must exceed the number of parameters ({len(self.model.free)})")
        if self.design.length > ex.N:
            _fail("design.length", f"must be ≤ experiment.N = {ex.N}, got {self.design.length}")

    def build_plant(self):
        return build_plant(self.plant)

    def mpc_scenario(self) -> MPCScenario:
        """The application's MPC as an MPC scenario (its controller is built the same way)."""
        return MPCScenario(name=self.name, plant=self.plant, task=self.task, mpc=self.mpc)

    def build_model(self):
        """The PlantModel at θ₀: measured quantities, their σ, the operating point and feedback."""
        ex = self.experiment
        return build_plant_model(self.build_plant(), self.model, ex.Ts, x_op=ex.x_op, feedback=ex.feedback,
                                 state_weight=ex.feedback_state_weight, input_weight=ex.feedback_input_weight,
                                 where="experiment")

    def to_dict(self, used_only: bool = False) -> dict:
        out = dataclasses.asdict(self)
        if used_only:
            out["task"] = {k: v for k, v in out["task"].items() if k not in self.task.unused_fields()}
        return out


def build_plant(spec: PlantSpec):
    """The built-in plant of a scenario's [plant] table (a ScenarioError names the field)."""
    from idmpc.plants import PLANTS, get_plant

    try:
        return get_plant(spec.name, **spec.parameters)
    except ValueError as exc:
        _fail("plant.name" if spec.name not in PLANTS else "plant.parameters", str(exc))


def check_plant_model(plant, mo: PlantModelSpec, table, where: str) -> None:
    """[model]'s free parameters against the plant, and the operating point and LQR weights of
    ``table`` (the scenario's [experiment] or [excitation], named ``where``) against its sizes."""
    n, m = plant.n, plant.m
    unknown = [p for p in mo.free if p not in plant.parameters]
    if unknown:
        _fail("model.free", f"plant {plant.name!r} has no parameter {unknown[0]!r} (its parameters: "
              f"{', '.join(plant.parameters)})")
    if table.x_op and len(table.x_op) != n:
        _fail(f"{where}.x_op", f"must have {n} entries (states {', '.join(plant.states)}), got "
              f"{len(table.x_op)}")
    if table.feedback == "lqr":
        if len(table.feedback_state_weight) != n:
            _fail(f"{where}.feedback_state_weight", f"must have {n} entries, got "
                  f"{len(table.feedback_state_weight)}")
        if len(table.feedback_input_weight) != m:
            _fail(f"{where}.feedback_input_weight", f"must have {m} entries, got "
                  f"{len(table.feedback_input_weight)}")


def build_plant_model(plant, mo: PlantModelSpec, Ts: float, *, x_op, feedback: str, state_weight,
                      input_weight, where: str):
    """A PlantModel at the plant's θ₀ from a scenario's [model] and the operating point and
    stabilizing feedback of its table ``where`` ("experiment" or "excitation"); a ScenarioError
    names the field."""
    from idmpc.identification.plant import PlantModel, lqr_feedback

    xop = np.asarray(x_op, float) if x_op else np.zeros(plant.n)
    fb = None
    try:
        if feedback == "lqr":
            fb = lqr_feedback(plant, Ts, xop, state_weight=state_weight, input_weight=input_weight)
        measured = "output" if tuple(mo.measured) == ("output",) else tuple(mo.measured)
        model = PlantModel(plant, tuple(mo.free), Ts, measured=measured,
                           noise_std=tuple(mo.noise_std) or None, x0=tuple(xop), substeps=mo.substeps,
                           feedback=fb)
        if mo.noise_std and len(mo.noise_std) != model.n_outputs:
            _fail("model.noise_std", f"must have {model.n_outputs} entries (one per measured quantity), "
                  f"got {len(mo.noise_std)}")
    except ScenarioError:
        raise
    except ValueError as exc:
        f = getattr(exc, "field", None)
        text = str(exc)
        if f and text.startswith(f"{f}:"):      # the field is named once, as the scenario's
            text = text[len(f) + 1:].lstrip()
        _fail(f"model.{f}" if f in ("free", "measured", "noise_std") else
              f"{where}.x_op" if f == "x_op" else f"{where}.feedback", text)
    return model


def load_plant_design_scenario(data: dict, overrides: dict | None = None) -> PlantDesignScenario:
    """A :class:`PlantDesignScenario` from parsed TOML (with dotted overrides)."""
    from idmpc.scenario.schema import build_with_overrides

    return build_with_overrides(PlantDesignScenario, data, overrides or {})


@dataclass(frozen=True, eq=False)
class PlantDesignResult:
    """Every stage's output of :func:`design_plant_experiment`."""

    scenario: PlantDesignScenario
    model: object
    cost: object
    hessian: object
    hessian_matrix: np.ndarray
    design: object            # SegmentDesign
    validation: object | None
    quantile: float
    dof_used: int
    timing: dict
    notes: list
    seed: int
    runs: int
    empirical_power: dict = field(default_factory=dict)
    empirical_units: dict = field(default_factory=dict)   # the empirical PRBS's powers in the design's units
    hessian_comparison: dict | None = None                # "ad": against central differences

    def to_dict(self) -> dict:
        from idmpc.design.realization import signal_digest

        s, d = self.scenario, self.design
        scen = s.to_dict(used_only=True)
        scen["seed"], scen["validation"]["runs"] = self.seed, self.runs
        u = d.excitation
        out = {
            "scenario": scen,
            "model": {"structure": self.model.structure, "names": list(self.model.names),
                      "theta0": self.model.theta, "measured": self.model.measured,
                      "feedback": None if self.model.feedback is None else
                      {"K": self.model.feedback[0], "x_op": self.model.feedback[1]}},
            "spec": {"N": s.experiment.N, "lambda0": 1.0, "noise_std": list(s.model.noise_std),
                     "alpha": s.experiment.alpha, "gamma": s.experiment.gamma, "dof": s.experiment.dof,
                     "chi2_quantile": self.quantile, "chi2_dof": self.dof_used,
                     "loop": "closed" if self.model.feedback is not None else "open"},
            "hessian": {"method": getattr(self.hessian, "method", s.hessian.method),
                        "matrix": self.hessian_matrix,
                        "eigenvalues": np.linalg.eigvalsh(self.hessian_matrix),
                        "evaluations": getattr(self.hessian, "evaluations", 0),
                        "seconds": getattr(self.hessian, "seconds", 0.0),
                        "comparison": self.hessian_comparison},
            "design": {**d.summary(), "signal_power": float(np.mean(np.sum(u**2, axis=1))),
                       "signal_kind": "segments"},
            "signal": {"role": "reference" if self.model.feedback is not None else "input",
                       "kind": "segments", "N": int(u.shape[0]), "inputs": list(self.model.plant.inputs),
                       "Ts": s.experiment.Ts, "peak": np.max(np.abs(u), axis=0),
                       "power": float(np.mean(np.sum(u**2, axis=1))),
                       # the samples' digest (row-major, little-endian float64): input.csv holds
                       # them to 17 digits, so a lab copy can be checked against the validated one
                       "sha256": signal_digest(u), "root_seed": self.seed},
            "timing": self.timing,
            "notes": self.notes,
        }
        if self.validation is not None:
            out["validation"] = self.validation.summary()
            for kind, res in self.empirical_power.items():
                out["validation"][f"{kind}_power_for_alpha"] = {**res.summary(), **self.empirical_units}
            emp = self.empirical_units.get(d.power_key)
            if emp is not None and d.power > 0:
                out["design"]["empirical_power_ratio"] = emp / d.power
        return out


def design_plant_experiment(scenario, *, runs: int | None = None, seed: int | None = None, jobs=1,
                            progress: bool = False, checkpoint_dir=None, resume: bool = False,
                            overrides: dict | None = None) -> PlantDesignResult:
    """Run a plant-design scenario end to end (see the module docstring).

    Parameters
    ----------
    scenario : PlantDesignScenario, str or path
        The scenario, a TOML file or a built-in name.
    runs : int, optional
        Monte Carlo runs (overrides validation.runs; 0 skips validation).
    seed : int, optional
        Root seed (overrides the scenario's).
    jobs : int or dask client
        Workers of the parallel map (results do not depend on it).
    progress : bool
        Phase lines and a progress bar on stderr.
    checkpoint_dir : path, optional
        Where the validation log ``validation.jsonl`` is kept (resumable).
    resume : bool
        Continue the validation recorded in ``checkpoint_dir``.
    overrides : dict, optional
        Dotted field overrides when ``scenario`` is a name or a path.

    Returns
    -------
    PlantDesignResult
    """
    from idmpc import _checks
    from idmpc.application import central_difference_hessian
    from idmpc.application.plant_cost import PlantApplicationCost
    from idmpc.design import ApplicationEllipsoid, Experiment, chi2_quantile
    from idmpc.design.segments import design_segments, segment_dictionary
    from idmpc.scenario.mpc import _controller
    from idmpc.scenario.pipeline import _checkpoint, _phase, _psd
    from idmpc.validation import validate_design

    t0 = time.perf_counter()
    if not isinstance(scenario, PlantDesignScenario):
        from idmpc.scenario.schema import load_scenario

        scenario = load_scenario(scenario, overrides=overrides)
        if not isinstance(scenario, PlantDesignScenario):
            raise InputError("not a plant-design scenario: run it with design_experiment", field="kind")
    s = scenario
    seed = s.seed if seed is None else _checks.seed(seed, "seed")
    runs = s.validation.runs if runs is None else runs
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0 or runs == 1:
        raise InputError(f"runs must be 0 (no validation) or an integer ≥ 2, got {runs!r}", field="runs")
    checkpoint = _checkpoint(checkpoint_dir, s, runs, seed, resume) if runs else None
    timing, notes = {}, []
    ex = s.experiment
    model = s.build_model()
    _, ctrl = _controller(s.mpc_scenario(), "slmpc")
    x0 = np.asarray(s.task.x0 if s.task.x0 else np.zeros(model.plant.n), float)
    steps = max(1, round(s.task.duration / s.mpc.Ts))
    # V_app compares closed loops of the plant's own MPC; its model measures nothing (the MPC
    # measures the state): the same parameters, no feedback, no operating point
    app_model = dataclasses.replace(model, feedback=None, x0=None, _cache={})
    t = time.perf_counter()
    _phase(progress, f"V_app: the MPC's closed loop over {steps} samples, compiled …")
    cost = PlantApplicationCost(app_model, ctrl.settings, x0, steps, semantics=s.application.semantics,
                                substeps=s.application.substeps, engine=s.mpc.engine)
    _phase(progress, f"V''_app: {'central' if s.hessian.method == 'ad' else s.hessian.method} differences "
           f"in {model.n_params} parameters …")
    hess = central_difference_hessian(cost, gamma=ex.gamma, level=s.hessian.level,
                                      richardson=s.hessian.method == "richardson", jobs=jobs)
    comparison = None
    if s.hessian.method == "ad":
        from idmpc.application.plant_ad import ad_hessian

        _phase(progress, "V''_app: automatic differentiation through the MPC's closed loop …")
        fd = hess
        hess = ad_hessian(cost)
        scale = np.sqrt(np.outer(np.abs(np.diag(hess.matrix)), np.abs(np.diag(hess.matrix))))
        scale[scale == 0] = 1.0
        comparison = {"central": fd.matrix, "max_relative_difference":
                      float(np.max(np.abs(hess.matrix - fd.matrix) / scale)), **hess.info}
    H, min_eig = _psd(hess.matrix)
    if min_eig < -1e-8 * max(np.max(np.abs(H)), 1e-300):
        notes.append(f"the estimated V''_app had a negative eigenvalue {min_eig:.3g}; projected onto the "
                     "PSD cone")
    if not np.any(H):
        raise InputError("V''_app is zero: the MPC's closed loop does not change with θ at the probed "
                         "steps; check the task (a start away from the target) or raise hessian.level",
                         field="hessian")
    timing["hessian_seconds"] = time.perf_counter() - t
    q, k = chi2_quantile(ex.alpha, ex.dof, H)
    t = time.perf_counter()
    _phase(progress, "segment dictionary: the information of each candidate by forward sensitivities …")
    d = s.design
    family = segment_dictionary(model, length=d.length, levels=d.levels, kinds=d.kinds, holds=d.holds,
                                bands=d.bands, amplitude=d.amplitude, tail=d.tail,
                                seed=np.random.SeedSequence([seed, 3]))
    _phase(progress, f"design SDP over {family.size} segments, realized and checked …")
    design = design_segments(model, Experiment(ex.N, 1.0), family,
                             [ApplicationEllipsoid(H, ex.gamma, ex.alpha, ex.dof)], objective=d.objective,
                             power_budget=d.power_budget,
                             progress=(lambda text: _phase(progress, text)) if progress else None)
    timing["design_seconds"] = time.perf_counter() - t
    notes.extend(design.notes)
    validation = None
    if runs:
        t = time.perf_counter()
        _phase(progress, f"validation: {runs} identification experiments …")
        bar = _bar(progress, runs)
        try:
            validation = validate_design(
                model, 1.0, design.excitation, hessian=H, information=design.information, gamma=ex.gamma,
                r2=q, runs=runs, cost=cost, white=s.validation.white,
                seed=np.random.SeedSequence(seed).spawn(2)[1], jobs=jobs,
                progress=None if bar is None else bar.update, checkpoint=checkpoint,
                white_power=_white_power(model, design))
        finally:
            if bar is not None:
                bar.close()
        timing["validation_seconds"] = time.perf_counter() - t
        _coverage_notes(validation, ex, notes)
    empirical, units = {}, {}
    if validation is not None and s.validation.power_runs:
        t = time.perf_counter()
        empirical, units = _empirical_prbs(s, model, cost, design, seed, jobs, progress, notes)
        timing["empirical_power_seconds"] = time.perf_counter() - t
    timing["total_seconds"] = time.perf_counter() - t0
    return PlantDesignResult(s, model, cost, hess, H, design, validation, q, k, timing, notes, seed, runs,
                             empirical, units, comparison)


def _white_power(model, design) -> float:
    """The white excitation's power per channel that compares with the design: of the same
    applied input power when that is the objective (found on a unit white sequence: in the
    small-signal regime the applied power is quadratic in the amplitude), else the same."""
    m = model.plant.m
    if design.power_key != "input_power":
        return design.excitation_power / m
    w = np.random.default_rng(0).standard_normal((design.N, m))
    _, _, ua = model.simulate(w * 1e-3, jacobian=True)
    unit = float(np.mean(np.sum(ua**2, axis=1))) / 1e-6      # applied power per unit excitation power
    return design.input_power / unit


def _bar(progress, runs):
    if not progress:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=-(-runs // 25), desc="validation (chunks of 25 runs)", unit="chunk",
                mininterval=0.5 if sys.stderr.isatty() else 30.0, ascii=not sys.stderr.isatty())


def _coverage_notes(v, ex, notes) -> None:
    for key, what in (("fraction_in_si_ellipsoid", "θ̂ lies in the identification ellipsoid E_SI"),
                      ("fraction_app_ok", "V_app(θ̂) ≤ 1/γ")):
        f, se = getattr(v, key), v.stderr.get(key)
        if f is not None and se is not None and f < ex.alpha - 3 * max(se, 1e-12):
            notes.append(f"{what} in {f:.3f} ± {se:.3f} of the runs, more than 3 standard errors below "
                         f"α = {ex.alpha}: the asymptotic theory is optimistic for this plant at N = {ex.N} "
                         "and this power")


def _empirical_prbs(s, model, cost, design, seed, jobs, progress, notes) -> dict:
    """The least PRBS power (the design's best clock period) that meets α by Monte Carlo."""
    from idmpc.scenario.pipeline import _phase
    from idmpc.validation.power import least_power_for_alpha

    ex = s.experiment
    hold = design.reference.get("prbs", {}).get("hold") or 1
    m = model.plant.m
    start = max(design.excitation_power / m, 1e-12)
    _phase(progress, f"least PRBS power meeting α: bisection, {s.validation.power_runs} runs per power …")
    res = least_power_for_alpha(model, 1.0, ex.N, alpha=ex.alpha, gamma=ex.gamma, cost=cost, kind="prbs",
                                runs=s.validation.power_runs, start=start,
                                seed=np.random.SeedSequence([seed, 4]), jobs=jobs, hold=hold,
                                progress=(lambda t: _phase(True, "  " + t)) if progress else None)
    info = {}
    if res.value is not None:
        # in the design's units: Σ over channels of the excitation power, and the applied input
        # power that excitation causes (the feedback's reaction included), on the first run's PRBS
        from idmpc.design.segments import reference_signal

        w = reference_signal("prbs", ex.N, m, hold=hold, seed=0)
        _, _, ua = model.simulate(np.sqrt(res.value) * w, jacobian=True)
        info = {"excitation_power": res.value * m, "input_power": float(np.mean(np.sum(ua**2, axis=1))),
                "hold": int(hold)}
        P = design.power
        emp = info[design.power_key]
        if emp <= P:
            notes.append(f"empirically the design is not cheaper than a PRBS: a PRBS (hold {hold}) of power "
                         f"{emp:.4g} already meets α in the Monte Carlo, against the designed {P:.4g}")
    return {"prbs": res}, info


def write_plant_outputs(result: PlantDesignResult, out, *, figures: bool = True,
                        provenance: dict | None = None) -> list[Path]:
    """Write result.json, input.csv (the designed excitation), the figures and report.html to ``out``.

    Parameters
    ----------
    result : PlantDesignResult
    out : path
        The folder.
    figures : bool
        Write experiment.png (the excitation and the plant's response) and ellipses.png.
    provenance : dict, optional
        Stored under that key of result.json.

    Returns
    -------
    list of Path
    """
    from idmpc.io import atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    u = result.design.excitation
    Ts = result.scenario.experiment.Ts
    names = ",".join(result.model.plant.inputs)
    rows = [f"t,{names}"] + [f"{i * Ts:.10g}," + ",".join(f"{v:.17g}" for v in row)
                             for i, row in enumerate(u)]
    paths = [atomic_write_text(out / "input.csv", "\n".join(rows) + "\n")]
    if figures:
        from idmpc import plotting
        from idmpc.errors import IdmpcError

        try:
            paths.append(plotting.plant_experiment_figure(out / "experiment.png", result))
            paths.append(plotting.ellipses_figure(out / "ellipses.png", result))
        except (IdmpcError, ValueError, RuntimeError) as exc:   # a figure must not lose the numbers
            result.notes.append(f"figure skipped: {exc}")
    from idmpc.scenario.pipeline import write_result

    return write_result(result, out, paths, provenance)
