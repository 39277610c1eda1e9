"""A plant-design scenario end to end: V''_app of the plant's MPC → the segment design →
the realized experiment → the Monte Carlo proof → the least PRBS power (see
:mod:`idmpc.scenario.plant_design` for the scenario's tables)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc import plotting
from idmpc.application import central_difference_hessian
from idmpc.application.plant_ad import ad_hessian
from idmpc.application.plant_cost import PlantApplicationCost
from idmpc.design import ApplicationEllipsoid, Experiment, chi2_quantile
from idmpc.design.realization import signal_digest
from idmpc.design.segment_dictionary import segment_dictionary
from idmpc.design.segment_reference import reference_signal
from idmpc.design.segments import design_segments
from idmpc.errors import IdmpcError, InputError
from idmpc.io import atomic_write_text
from idmpc.scenario.kinds import load_scenario
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.studies.common import (
    checkpoint_log,
    phase,
    psd_part,
    search_log,
    search_note,
    search_runs,
    seed_and_runs,
    validation_bar,
    write_result,
)
from idmpc.studies.mpc import build_controller as _controller
from idmpc.validation import validate_design
from idmpc.validation.power import least_power_for_alpha


@dataclass(frozen=True, eq=False)
class PlantDesignResult:
    """Every stage's output of :func:`design_plant_experiment`.

    Attributes
    ----------
    scenario : PlantDesignScenario
        The scenario that ran.
    model : PlantModel
        The true plant as a model of its free parameters.
    cost : PlantApplicationCost
        The application cost.
    hessian : HessianEstimate
        How V''_app was estimated.
    hessian_matrix : ndarray, shape (d, d)
        V''_app.
    design : SegmentDesign
        The solved design.
    validation : DesignValidation or None
        The Monte Carlo proof.
    quantile : float
        χ²_α of the degrees of freedom used.
    dof_used : int
        Those degrees of freedom.
    timing : dict
        Seconds per stage.
    notes : list of str
        What the user should know about this run.
    seed : int
        The root seed that ran.
    runs : int
        The Monte Carlo size that ran.
    empirical_power : dict
        Kind → the least power meeting α by Monte Carlo.
    empirical_units : dict
        Kind → that power in the design's units.
    hessian_comparison : dict, optional
        The AD Hessian against central differences.
    """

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
    empirical_units: dict = field(default_factory=dict)   # kind → its least power in the design's units
    hessian_comparison: dict | None = None                # "ad": against central differences

    def to_dict(self) -> dict:
        """result.json's content.

        Returns
        -------
        dict
            JSON-ready.
        """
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
                out["validation"][f"{kind}_power_for_alpha"] = {**res.summary(),
                                                                 **self.empirical_units.get(kind, {})}
            emp = self.empirical_units.get("prbs", {}).get(d.power_key)
            if emp is not None and d.power > 0:
                out["design"]["empirical_power_ratio"] = emp / d.power
            cal = self.empirical_units.get("design", {}).get(d.power_key)
            if cal is not None:
                # in the design's units; shape against shape at equal evidence, as the linear
                # designs: white / calibrated (> 1: the design's shape is cheaper), and PRBS's
                out["design"]["calibrated_power"] = cal
                for k, key in (("white", "calibrated_power_ratio"), ("prbs", "calibrated_prbs_ratio")):
                    ref = self.empirical_units.get(k, {}).get(d.power_key)
                    if ref is not None and cal > 0:
                        out["design"][key] = ref / cal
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
    t0 = time.perf_counter()
    if not isinstance(scenario, PlantDesignScenario):
        scenario = load_scenario(scenario, overrides=overrides)
        if not isinstance(scenario, PlantDesignScenario):
            raise InputError("not a plant-design scenario: run it with design_experiment", field="kind")
    s = scenario
    seed, runs = seed_and_runs(s, seed, runs)
    checkpoint = checkpoint_log(checkpoint_dir, s, runs, seed, resume) if runs else None
    timing, notes = {}, []
    per_power = search_runs(s, runs, notes) if runs else 0
    ex = s.experiment
    model = s.build_model()
    t = time.perf_counter()
    steps = round(s.task.duration / s.mpc.settings.Ts)
    phase(progress, f"V_app: the MPC's closed loop over {steps} samples, "
          "compiled …")
    cost = plant_application_cost(s, model)
    hess, H, comparison = plant_hessian(s, model, cost, jobs, progress, notes)
    timing["hessian_seconds"] = time.perf_counter() - t
    q, k = chi2_quantile(ex.alpha, ex.dof, H)
    t = time.perf_counter()
    phase(progress, "segment dictionary: the information of each candidate by forward sensitivities …")
    d = s.design
    family = segment_dictionary(model, length=d.length, levels=d.levels, kinds=d.kinds, holds=d.holds,
                                bands=d.bands, amplitude=d.amplitude, tail=d.tail,
                                seed=np.random.SeedSequence([seed, 3]))
    phase(progress, f"design SDP over {family.size} segments, realized and checked …")
    design = design_segments(model, Experiment(ex.N, 1.0), family,
                             [ApplicationEllipsoid(H, ex.gamma, ex.alpha, ex.dof)], objective=d.objective,
                             power_budget=d.power_budget,
                             progress=(lambda text: phase(progress, text)) if progress else None)
    timing["design_seconds"] = time.perf_counter() - t
    notes.extend(design.notes)
    validation = _validate(s, model, design, cost, H, q, runs, seed, jobs, progress, checkpoint, timing,
                           notes) if runs else None
    empirical, units = {}, {}
    if validation is not None and per_power:
        t = time.perf_counter()
        empirical, units = _empirical_powers(s, model, cost, design, seed, jobs, progress, notes, per_power,
                                             search_log(checkpoint_dir, s, runs, seed, resume))
        timing["empirical_power_seconds"] = time.perf_counter() - t
    timing["total_seconds"] = time.perf_counter() - t0
    search_note(empirical, timing.get("empirical_power_seconds", 0.0), timing["total_seconds"], notes)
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


def _coverage_notes(v, ex, notes) -> None:
    for key, what in (("fraction_in_si_ellipsoid", "θ̂ lies in the identification ellipsoid E_SI"),
                      ("fraction_app_ok", "V_app(θ̂) ≤ 1/γ")):
        f, se = getattr(v, key), v.stderr.get(key)
        if f is not None and se is not None and f < ex.alpha - 3 * max(se, 1e-12):
            notes.append(f"{what} in {f:.3f} ± {se:.3f} of the runs, more than 3 standard errors below "
                         f"α = {ex.alpha}: the asymptotic theory is optimistic for this plant at N = {ex.N} "
                         "and this power")


# (kind, what, the seed's second word): the PRBS keeps the seed it had before the other two
# searches existed, so its answer is the one documented since
_SEARCHES = (("white", "least white power", 5), ("prbs", "least PRBS power", 4),
             ("design", "calibrated design (its shape scaled)", 6))


def _empirical_powers(s, model, cost, design, seed, jobs, progress, notes, runs, log) -> tuple[dict, dict]:
    """The least white, PRBS (the design's best clock period) and design-shaped excitation
    powers that meet α by Monte Carlo (``runs`` per power), and each in the design's units.

    Returns (kind → EmpiricalPower, kind → units): the units are the excitation power summed
    over channels, and the applied input power it causes (the feedback's reaction included),
    measured on the first run's signal.
    """
    ex = s.experiment
    hold = design.reference.get("prbs", {}).get("hold") or 1
    m = model.plant.m
    start = max(design.excitation_power / m, 1e-12)
    power = float(np.mean(np.sum(design.excitation**2, axis=1)))
    unit = {"white": reference_signal("white", ex.N, m, seed=0), "prbs": reference_signal("prbs", ex.N, m,
                                                                                          hold=hold, seed=0),
            "design": design.excitation / np.sqrt(power) if power > 0 else None}
    empirical, units = {}, {}
    for kind, what, word in _SEARCHES:
        if unit[kind] is None:
            continue
        phase(progress, f"{what} meeting α: bisection, {runs} runs per power …")
        res = least_power_for_alpha(
            model, 1.0, ex.N, alpha=ex.alpha, gamma=ex.gamma, cost=cost, kind=kind,
            runs=runs, start=start * (m if kind == "design" else 1.0),
            seed=np.random.SeedSequence([seed, word]), jobs=jobs, hold=hold if kind == "prbs" else 1,
            signal=design.excitation if kind == "design" else None,
            progress=(lambda t: phase(True, "  " + t)) if progress else None, checkpoint=log)
        empirical[kind] = res
        if res.value is not None:
            units[kind] = {**_in_units(model, unit[kind], res.value),
                           # the interval in the same units, each end simulated
                           "interval": [_in_units(model, unit[kind], P) for P in (res.lower, res.upper)]}
            if kind == "prbs":
                units[kind]["hold"] = int(hold)
    _plant_shape_notes(design, units, notes)
    return empirical, units


def _in_units(model, unit_signal, P: float) -> dict:
    """A search's power P in the design's units: the excitation's power summed over channels
    (a white or PRBS run has unit power per channel, the design's shape unit power in all) and
    the applied input's power it causes, the feedback's reaction included."""
    w = np.sqrt(max(P, 0.0)) * unit_signal
    _, _, ua = model.simulate(w, jacobian=True)
    return {"excitation_power": float(np.mean(np.sum(w**2, axis=1))),
            "input_power": float(np.mean(np.sum(ua**2, axis=1)))}


def _plant_shape_notes(design, units, notes) -> None:
    """What the searches say: the design against a PRBS, and shape against shape."""
    key, P = design.power_key, design.power
    prbs, cal, white = (units.get(k, {}).get(key) for k in ("prbs", "design", "white"))
    if prbs is not None and prbs <= P:
        notes.append(f"empirically the design is not cheaper than a PRBS: a PRBS (hold "
                     f"{units['prbs']['hold']}) of {key.replace('_', ' ')} {prbs:.4g} already meets α in the "
                     f"Monte Carlo, against the designed {P:.4g}")
    if cal is not None:
        refs = ", ".join(f"{name} {v:.4g} (ratio {v / cal:.3g})"
                         for name, v in (("white", white), ("PRBS", prbs)) if v is not None)
        notes.append(f"at equal evidence (the least power meeting α in the Monte Carlo), the design's shape "
                     f"needs {key.replace('_', ' ')} {cal:.4g}" + (f"; {refs}" if refs else "") +
                     f"; the guaranteed design's {P:.4g} is {P / cal:.3g}× what its shape needs")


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
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    u = result.design.excitation
    Ts = result.scenario.experiment.Ts
    names = ",".join(result.model.plant.inputs)
    rows = [f"t,{names}"] + [f"{i * Ts:.10g}," + ",".join(f"{v:.17g}" for v in row)
                             for i, row in enumerate(u)]
    paths = [atomic_write_text(out / "input.csv", "\n".join(rows) + "\n")]
    if figures:
        try:
            paths.append(plotting.plant_experiment_figure(out / "experiment.png", result))
            paths.append(plotting.ellipses_figure(out / "ellipses.png", result))
        except (IdmpcError, ValueError, RuntimeError) as exc:   # a figure must not lose the numbers
            result.notes.append(f"figure skipped: {exc}")
    return write_result(result, out, paths, provenance)


def plant_application_cost(s: PlantDesignScenario, model) -> PlantApplicationCost:
    """V_app of a plant-design scenario's application around ``model``'s θ: closed loops of
    the plant's own MPC (the scenario's [mpc] and [task]).

    Parameters
    ----------
    s : PlantDesignScenario
    model : PlantModel
        The structure at the θ V_app is centred on (θ₀ for a design, θ̂ for a check).

    Returns
    -------
    PlantApplicationCost
    """
    _, ctrl = _controller(s.mpc_scenario(), "slmpc")
    x0 = np.asarray(s.task.x0 if s.task.x0 else np.zeros(model.plant.n), float)
    steps = max(1, round(s.task.duration / s.mpc.settings.Ts))
    # V_app compares closed loops of the plant's own MPC; its model measures nothing (the MPC
    # measures the state): the same parameters, no feedback, no operating point
    app_model = dataclasses.replace(model, feedback=None, x0=None, _cache={})
    return PlantApplicationCost(app_model, ctrl.settings, x0, steps, semantics=s.application.semantics,
                                substeps=s.application.substeps, engine=s.mpc.engine)


def plant_hessian(s, model, cost, jobs, progress, notes):
    """V''_app of the plant's MPC by the scenario's method (central differences, Richardson,
    or AD checked against central differences), its PSD part, and the comparison (AD only).

    Parameters
    ----------
    s : PlantDesignScenario
    model : PlantModel
    cost : PlantApplicationCost
    jobs : int or dask client
    progress : bool
        Phase lines on stderr.
    notes : list of str
        Appended to.

    Returns
    -------
    (HessianEstimate, ndarray (d, d), dict or None)
        The estimate, its PSD part, and the AD-against-central comparison.
    """
    ex = s.experiment
    phase(progress, f"V''_app: {'central' if s.hessian.method == 'ad' else s.hessian.method} differences "
           f"in {model.n_params} parameters …")
    hess = central_difference_hessian(cost, gamma=ex.gamma, level=s.hessian.level,
                                      richardson=s.hessian.method == "richardson", jobs=jobs)
    comparison = None
    if s.hessian.method == "ad":
        phase(progress, "V''_app: automatic differentiation through the MPC's closed loop …")
        fd = hess
        hess = ad_hessian(cost)
        scale = np.sqrt(np.outer(np.abs(np.diag(hess.matrix)), np.abs(np.diag(hess.matrix))))
        scale[scale == 0] = 1.0
        comparison = {"central": fd.matrix, "max_relative_difference":
                      float(np.max(np.abs(hess.matrix - fd.matrix) / scale)), **hess.info}
    H, min_eig = psd_part(hess.matrix)
    if min_eig < -1e-8 * max(np.max(np.abs(H)), 1e-300):
        notes.append(f"the estimated V''_app had a negative eigenvalue {min_eig:.3g}; projected onto the "
                     "PSD cone")
    if not np.any(H):
        raise InputError("V''_app is zero: the MPC's closed loop does not change with θ at the probed "
                         "steps; check the task (a start away from the target) or raise hessian.level",
                         field="hessian")
    return hess, H, comparison


def _validate(s, model, design, cost, H, q, runs, seed, jobs, progress, checkpoint, timing, notes):
    """The Monte Carlo proof of the realized experiment (white noise of the same power beside)."""
    ex = s.experiment
    t = time.perf_counter()
    phase(progress, f"validation: {runs} identification experiments …")
    bar = validation_bar(progress, runs)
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
    return validation
