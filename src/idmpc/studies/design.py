"""Optimal input design end to end (theory §6–§7):

application → V''_app → design → signal → identification → Monte Carlo proof.

:func:`design_experiment` runs every stage of a :class:`~idmpc.scenario.Scenario`
and returns an :class:`ExperimentDesign` with each stage's output;
:func:`write_outputs` writes result.json, input.csv and the figures.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from idmpc import plotting
from idmpc.application import ApplicationCost
from idmpc.application.boundary import application_boundary
from idmpc.application.checkpoint import CheckpointedCost
from idmpc.control import LinearFeedback
from idmpc.design import (
    ApplicationEllipsoid,
    ApplicationScenarios,
    Experiment,
    FrequencyVariance,
    chi2_quantile,
    design_input,
)
from idmpc.design.realization import validated_signal
from idmpc.errors import IdmpcError, InputError, NumericalError
from idmpc.io import write_signal
from idmpc.scenario.kinds import load_scenario
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.scenario.schema import Scenario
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
from idmpc.studies.design_result import ExperimentDesign
from idmpc.studies.plant_design import PlantDesignResult, design_plant_experiment, write_plant_outputs
from idmpc.validation import validate_design
from idmpc.validation.power import least_power_for_alpha

__all__ = ["design_experiment", "write_outputs"]


def design_experiment(scenario, *, runs: int | None = None, seed: int | None = None,
                      jobs=1, progress: bool = False, checkpoint_dir=None,
                      resume: bool = False) -> ExperimentDesign:
    """Run the whole pipeline for ``scenario`` (a Scenario, a TOML path or a built-in name).

    A ``kind = "plant-design"`` scenario (a nonlinear plant under its own MPC) runs
    :func:`~idmpc.studies.plant_design.design_plant_experiment` and returns its result.

    Parameters
    ----------
    runs : int, optional
        Monte Carlo runs (overrides the scenario's validation.runs; 0 skips validation).
    seed : int, optional
        Root seed (overrides the scenario's seed). Every random draw derives from it.
    jobs : int
        Processes for V_app evaluations and validation (results do not depend on it).
    progress : bool
        Show a progress bar for the validation (on a terminal; otherwise periodic lines).
    checkpoint_dir : path, optional
        Append each finished chunk of validation runs to ``validation.jsonl`` there.
    resume : bool
        Continue the validation recorded in ``checkpoint_dir`` (refused if the scenario,
        runs or seed differ).

    Returns
    -------
    ExperimentDesign or PlantDesignResult
        Every stage's output (V''_app, the design, the signal, the validation, the empirical
        powers, notes and timing).
    """
    t0 = time.perf_counter()
    if not isinstance(scenario, Scenario | PlantDesignScenario):
        scenario = load_scenario(scenario)
    if isinstance(scenario, PlantDesignScenario):   # a nonlinear plant under its own MPC
        return design_plant_experiment(scenario, runs=runs, seed=seed, jobs=jobs, progress=progress,
                                       checkpoint_dir=checkpoint_dir, resume=resume)
    seed, runs = seed_and_runs(scenario, seed, runs)
    s, timing, notes = scenario, {}, []
    per_power = search_runs(s, runs, notes) if runs and s.application.controller != "none" else 0
    # the validation log is checked before any work: a refused --resume must not cost a design
    checkpoint = checkpoint_log(checkpoint_dir, s, runs, seed, resume) if runs else None
    model = s.model.build()
    lam = s.model.lambda0
    app = s.application
    t = time.perf_counter()
    cost, hess, H = _application_hessian(s, model, runs, seed, jobs, progress, checkpoint_dir, resume,
                                         notes)
    timing["hessian_seconds"] = time.perf_counter() - t
    ex = s.experiment
    controller = LinearFeedback(ex.controller_num, ex.controller_den) if ex.loop == "closed" else None
    experiment = Experiment(ex.N, lam, controller)
    family = s.design.build_family(ex.N)
    # without an application the quantile is that of E_SI itself (all d directions)
    q, k = chi2_quantile(ex.alpha, ex.dof if app.controller != "none" else "full", H)
    app_cons, boundary = _application_set(s, cost, H, k, seed, jobs, progress, timing, notes)
    extra = list(s.design.constraints)
    t = time.perf_counter()
    phase(progress, f"design SDP: {s.design.family} family …")
    design = design_input(model, experiment, family, [*app_cons, *extra], objective=s.design.objective,
                          power_budget=s.design.power_budget)
    timing["design_seconds"] = time.perf_counter() - t
    signal = validated_signal(design.family, design.parameters, ex.N, frequencies=design.frequencies,
                              period=design.period, method=s.design.realization, root_seed=seed)
    _signal_notes(design, signal, ex.N, notes)
    validation, sweep = _validate(s, model, design, signal, H, q, cost, controller, runs, seed, jobs,
                                  progress, checkpoint, timing, notes)
    checks = _check_variance_bounds(model, extra, validation, notes) if validation is not None else {}
    empirical = {}
    if validation is not None and per_power:
        t = time.perf_counter()
        empirical = _empirical_powers(s, model, lam, cost, H, design, signal, controller, seed, jobs,
                                      progress, notes, validation, per_power,
                                      search_log(checkpoint_dir, s, runs, seed, resume))
        timing["empirical_power_seconds"] = time.perf_counter() - t
    timing["total_seconds"] = time.perf_counter() - t0
    search_note(empirical, timing.get("empirical_power_seconds", 0.0), timing["total_seconds"], notes)
    return ExperimentDesign(s, model, cost, hess, H, design,
                            signal, validation, q, k, timing, notes, seed=seed, runs=runs,
                            constraint_checks=checks, empirical_power=empirical, coverage_sweep=sweep,
                            boundary_points=None if boundary is None else boundary.deltas)


def _coverage_sweep(s, model, lam, design, H, q, controller, seed, jobs) -> dict:
    """E_SI coverage of the same design (the same spectrum, a longer realization) at 2N, 4N and
    8N: the first length within 3 standard errors of α, or None. V_app is not evaluated (the
    question is the asymptotic covariance's), so each point costs identifications only."""
    ex = s.experiment
    points, found = [], None
    for factor in (2, 4, 8):
        N2 = ex.N * factor
        sig = validated_signal(design.family, design.parameters, N2, frequencies=design.frequencies,
                               period=design.period, method=s.design.realization, root_seed=seed)
        v = validate_design(model, lam, sig.values, hessian=H, information=design.information,
                            gamma=ex.gamma, r2=q, runs=s.validation.sweep_runs, cost=None, white=False,
                            seed=np.random.SeedSequence([seed, 5, factor]), jobs=jobs, controller=controller)
        f, se = v.fraction_in_si_ellipsoid, v.stderr["fraction_in_si_ellipsoid"]
        points.append({"N": N2, "fraction_in_si_ellipsoid": f, "stderr": se, "runs": v.runs})
        if f >= ex.alpha - 3 * max(se, 1e-12):
            found = N2
            break
    return {"restoring_N": found, "points": points}


def _empirical_powers(s, model, lam, cost, H, design, signal, controller, seed, jobs, progress, notes,
                      validation, runs, log) -> dict:
    """The least white and PRBS powers meeting α by Monte Carlo (``runs`` per power), the
    calibrated design (the realized design's own shape scaled to the least power meeting α),
    and what they say."""
    ex = s.experiment
    start = design.designed_power if design.designed_power > 0 else 1.0
    out = {}
    for i, kind in enumerate(("white", "prbs", "design")):
        what = "calibrated design (its shape scaled)" if kind == "design" else f"least {kind} power"
        phase(progress, f"{what} meeting α: bisection, {runs} runs per power …")
        res = least_power_for_alpha(model, lam, ex.N, alpha=ex.alpha, gamma=ex.gamma, cost=cost,
                                    hessian=H if cost is None else None, kind=kind, runs=runs, start=start,
                                    controller=controller, seed=np.random.SeedSequence([seed, 2 + i]),
                                    jobs=jobs, signal=signal.values if kind == "design" else None,
                                    progress=(lambda t: phase(True, "  " + t)) if progress else None,
                                    checkpoint=log)
        out[kind] = res
    _compare_shapes(out, design.designed_power, design.power_ratio, notes)
    fr = validation.fraction_app_ok
    if fr is not None and fr < ex.alpha - 3 * validation.stderr["fraction_app_ok"]:
        notes.append(f"the Monte Carlo fraction with V_app(θ̂) ≤ 1/γ is {fr:.3f} ± "
                     f"{validation.stderr['fraction_app_ok']:.3f}, more than 3 standard errors below "
                     f"α = {ex.alpha}: the asymptotic theory is optimistic at N = {ex.N} and this power")
    return out


def _signal_notes(design, signal, N: int, notes) -> None:
    """What the realized signal is not exactly: part of a period, or of another power."""
    if design.period is not None and design.period > N:
        notes.append(f"the multisine's grid has period {design.period} > N = {N}: the experiment plays "
                     "part of one period, so its sample spectrum is the designed one only approximately "
                     "(the validation measures the signal as realized)")
    if design.family != "multisine" and abs(signal.sample_power / design.designed_power - 1) > 0.05:
        notes.append(f"the realized signal's sample power {signal.sample_power:.4g} differs from the "
                     f"design's {design.designed_power:.4g} by more than 5 % (a short N)")


def _compare_shapes(out, P, guaranteed_ratio, notes) -> None:
    """Notes on what the Monte Carlo says of the design against white noise: shape against
    shape at equal evidence (the calibrated design's least power against white noise's),
    and the guaranteed design's power against both."""
    white, cal = out["white"], out.get("design")
    if white.value is None or cal is None or cal.value is None:
        return
    ratio = white.value / cal.value
    line = (f"at equal evidence (the least power meeting α in the Monte Carlo), the design's shape needs "
            f"{cal.value:.4g} [{cal.lower:.4g}, {cal.upper:.4g}] and white noise {white.value:.4g} "
            f"[{white.lower:.4g}, {white.upper:.4g}]: ")
    if cal.upper < white.lower:
        line += f"the design's shape is cheaper (ratio {ratio:.3g})"
    elif white.upper < cal.lower:
        line += f"white noise is cheaper here (ratio {ratio:.3g}): the design's shape does not pay off"
    else:
        line += f"no difference the runs can resolve (ratio {ratio:.3g}, intervals overlap)"
    notes.append(line)
    if P > 0:
        notes.append(f"the guaranteed design's power {P:.4g} is {P / cal.value:.3g}× what its shape needs "
                     f"in the Monte Carlo: the guarantee (ratio {guaranteed_ratio:.3g} against white noise "
                     "under the same sufficient condition) is conservative by that factor")


def _check_variance_bounds(model, constraints, validation, notes) -> dict:
    """Monte Carlo check of frequency-wise variance bounds: the sample variance of Ĝ(e^{iω})
    over the validation's estimates against the bound (the design's promise is asymptotic)."""
    out = {}
    est = getattr(validation, "estimates", None)
    for con in constraints:
        if not isinstance(con, FrequencyVariance) or est is None:
            continue
        good = est[np.all(np.isfinite(est), axis=1)]
        if good.shape[0] < 2:
            continue
        G = np.array([model.with_theta(th).freqresp(con.frequencies)[0] for th in good])  # (M, n_ω)
        var = np.mean(np.abs(G - G.mean(axis=0)) ** 2, axis=0) * good.shape[0] / (good.shape[0] - 1)
        ratio = var * con.weight / con.bound
        j = int(np.argmax(ratio))
        # the sample variance of M draws has relative standard error ≈ √(2/(M − 1)) (Gaussian)
        se = float(ratio[j] * np.sqrt(2.0 / (good.shape[0] - 1)))
        # (the maximum over the grid of noisy ratios leans high: a conservative check)
        out[con.name] = {"max_ratio": float(ratio[j]), "stderr": se,
                         "at_frequency": float(con.frequencies[j]), "runs": int(good.shape[0])}
        if ratio[j] > 1.0 + 3.0 * se:
            notes.append(f"{con.name}: the Monte Carlo variance of Ĝ at ω = {con.frequencies[j]:.3g} is "
                         f"{ratio[j]:.3g} × the bound (± {se:.2g}): the asymptotic variance formula is "
                         "optimistic at this N and power")
    return out


def write_outputs(result: ExperimentDesign, out, *, figures: bool = True, contour_points: int = 25,
                  jobs: int = 1, provenance: dict | None = None) -> list[Path]:
    """Write result.json, input.csv, figures (ellipses.png, spectrum.png, hessian.png) and the
    self-contained report.html to ``out``.

    ``provenance`` (versions, command line, seed and runs that ran) is stored under that
    key of result.json. Returns the paths written.

    Parameters
    ----------
    result : ExperimentDesign or PlantDesignResult
        The design.
    out : path
        The folder.
    figures : bool
        Write the figures.
    contour_points : int
        Points per axis of the Hessian's contour figure.
    jobs : int
        Workers of that figure's evaluations.
    provenance : dict, optional
        Stored under that key of result.json.

    Returns
    -------
    list of Path
        The files written.
    """
    if isinstance(result, PlantDesignResult):
        return write_plant_outputs(result, out, figures=figures, provenance=provenance)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_signal(out / "input.csv", result.signal.values,
                          Ts=getattr(result.model, "Ts", None))]
    if figures:
        try:
            if result.scenario.application.controller != "none":   # no application set to draw
                paths.append(plotting.ellipses_figure(out / "ellipses.png", result))
            paths.append(plotting.spectrum_figure(out / "spectrum.png", result))
            if result.cost is not None:
                paths.append(plotting.hessian_figure(out / "hessian.png", result,
                                                     n=contour_points, jobs=jobs))
        except IdmpcError as exc:  # a figure must not lose the numbers
            result.notes.append(f"figure skipped: {exc}")
    return write_result(result, out, paths, provenance)


def _application_hessian(s, model, runs, seed, jobs, progress, checkpoint_dir, resume, notes):
    """The application's cost, its Hessian estimate (None when the scenario gives the matrix or
    has no application) and V''_app's PSD part."""
    app = s.application
    cost = None
    if app.controller == "none":   # no application: only the design's own constraints
        H = np.zeros((model.n_params, model.n_params))
        hess = None
    elif app.controller == "hessian":
        H = np.array(app.hessian, dtype=float)
        if H.shape != (model.n_params, model.n_params):
            raise InputError(f"application.hessian must be {model.n_params}×{model.n_params} for "
                             f"this model, got {H.shape}")
        try:  # a given matrix must be PSD (only estimates are projected)
            ApplicationEllipsoid(H, s.experiment.gamma, s.experiment.alpha, s.experiment.dof)
        except ValueError as exc:
            raise InputError(f"application.hessian: {exc}") from exc
        hess = None
    else:
        cost = ApplicationCost(model, app.controller_spec(), app.reference.signal(),
                               semantics=app.resolved_semantics, metric=app.metric)
        hcost = cost
        if checkpoint_dir is not None:  # Hessian batches resumable too
            hpath = checkpoint_log(checkpoint_dir, s, runs, seed, resume, name="hessian.jsonl")
            hcost = CheckpointedCost(cost, hpath)
        phase(progress, f"V''_app: {s.hessian.method} Hessian of {model.n_params} parameters by "
               "closed-loop simulation …")
        hess = s.hessian.estimate(hcost, gamma=s.experiment.gamma, jobs=jobs)
        H = hess.matrix
    H, min_eig = psd_part(H)
    if cost is not None and not np.any(H) and not s.design.constraints:
        raise NumericalError("V''_app: the estimated Hessian is zero — the application's cost does not "
                             "change with θ at the probed steps, so no experiment is needed; check the "
                             "application (reference, horizon, weights) or raise hessian.level",
                             field="hessian")
    if min_eig < -1e-8 * max(np.max(np.abs(H)), 1e-300):
        notes.append(f"the estimated V''_app had a negative eigenvalue {min_eig:.3g}; projected "
                     "onto the PSD cone")
    return cost, hess, H


def _application_set(s, cost, H, k, seed, jobs, progress, timing, notes):
    """The application's constraints of the SDP: its ellipsoid, and/or the scenario form from
    boundary points of the true V_app = 1/γ; and those points (or None)."""
    ex, app = s.experiment, s.application
    app_cons = []
    if app.controller != "none" and s.design.application_set in ("ellipsoid", "both"):
        app_cons.append(ApplicationEllipsoid(H, ex.gamma, ex.alpha, ex.dof))
    boundary = None
    if s.design.application_set in ("boundary", "both"):
        if cost is None:
            raise InputError("design.application_set 'boundary' needs a controller to simulate "
                             "(application.controller 'p' or 'mpc'), not a given hessian")
        t = time.perf_counter()
        phase(progress, f"application set: {s.design.boundary_directions} boundary rays of V_app = 1/γ …")
        boundary = application_boundary(cost, H, ex.gamma, n_directions=s.design.boundary_directions,
                                        seed=np.random.SeedSequence([seed, 1]), jobs=jobs)
        timing["boundary_seconds"] = time.perf_counter() - t
        if boundary.deltas.shape[0]:
            app_cons.append(ApplicationScenarios(boundary.deltas,
                                                 np.full(boundary.deltas.shape[0], 1.0 / ex.gamma),
                                                 ex.gamma, ex.alpha, ex.dof, rank=k))
        notes.append(f"application set from {boundary.deltas.shape[0]} boundary points of the true "
                     f"V_app = 1/γ ({boundary.evaluations} evaluations; {boundary.missed} rays never "
                     "left the set)")
    return app_cons, boundary


def _validate(s, model, design, signal, H, q, cost, controller, runs, seed, jobs, progress, checkpoint,
              timing, notes):
    """The Monte Carlo proof of the realized signal (None without runs) and, when the E_SI
    coverage falls short, the N that restores it (or None)."""
    ex, lam = s.experiment, s.model.lambda0
    val_seed = np.random.SeedSequence(seed).spawn(2)[1]  # the first child draws the signal
    validation = None
    if runs:
        t = time.perf_counter()
        bar = validation_bar(progress, runs)
        try:
            validation = validate_design(
                model, lam, signal.values, hessian=H, information=design.information,
                gamma=ex.gamma, r2=q, runs=runs, cost=cost, seed=val_seed, jobs=jobs,
                progress=None if bar is None else bar.update, controller=controller,
                checkpoint=checkpoint)
        finally:
            if bar is not None:
                bar.close()
        timing["validation_seconds"] = time.perf_counter() - t
        if validation.min_rank < model.n_params:
            notes.append(f"singular design: the input excites rank {validation.min_rank} of "
                         f"{model.n_params} parameter directions; identification returned the "
                         "minimum-norm deviation from θ₀ in the unexcited ones")
    sweep = None
    if validation is not None:
        si, se_si = validation.fraction_in_si_ellipsoid, validation.stderr["fraction_in_si_ellipsoid"]
        if si < ex.alpha - 3 * se_si:
            text = (f"θ̂ lies in the identification ellipsoid E_SI in {si:.3f} ± {se_si:.3f} of the "
                    f"runs, more than 3 standard errors below α = {ex.alpha}: the asymptotic covariance "
                    f"λ₀ (N I)⁻¹ is optimistic at N = {ex.N} and this power")
            if s.validation.sweep_runs:
                t = time.perf_counter()
                phase(progress, "E_SI coverage short: the same design at 2N, 4N, 8N "
                       f"({s.validation.sweep_runs} runs each) …")
                sweep = _coverage_sweep(s, model, lam, design, H, q, controller, seed, jobs)
                timing["coverage_sweep_seconds"] = time.perf_counter() - t
                found = sweep["restoring_N"]
                tried = ", ".join(f"N = {p['N']}: {p['fraction_in_si_ellipsoid']:.3f} ± {p['stderr']:.3f}"
                                  for p in sweep["points"])
                text += (f"; the same design restores it at N = {found} ({tried})" if found else
                         f"; a sweep to N = {sweep['points'][-1]['N']} did not restore it ({tried})")
            notes.append(text)
    return validation, sweep
