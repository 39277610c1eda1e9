"""``idmpc design SCENARIO`` and ``idmpc scenarios``."""

from __future__ import annotations

import time
from pathlib import Path

from idmpc._output import RunFolder
from idmpc._provenance import provenance
from idmpc.cli.jobs import check_jobs, resolve_jobs
from idmpc.errors import InputError, Interrupted
from idmpc.scenario import builtin_scenarios, load_scenario
from idmpc.scenario.base import read_scenario
from idmpc.scenario.mimo_design import MIMODesignScenario
from idmpc.scenario.overrides import parse_overrides
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.scenario.resources import check_design_resources
from idmpc.studies.design import design_experiment, write_outputs
from idmpc.studies.mimo_design import design_mimo_experiment, write_mimo_outputs
from idmpc.studies.plant_design import design_plant_experiment, write_plant_outputs

_OBJECTIVES = {"input_power": "input power", "output_power": "output power",
               "reference_power": "reference power"}


def power_summary(d) -> str:
    """The design's powers, each named (in closed loop the reference's and the input's), and
    the white design's beside them: the ratio is of the objective, and says which.

    Parameters
    ----------
    d : DesignResult
        The design.

    Returns
    -------
    str
    """
    powers = (f"reference power {d.reference_power:.4g}, input power {d.input_power:.4g}" if d.closed_loop
              else f"input power {d.input_power:.4g}")
    if d.white_noise_power is None or d.power_ratio is None:
        return powers
    what = _OBJECTIVES.get(d.objective, f"objective {d.objective!r}")
    signal = "reference" if d.closed_loop else "input"
    if what == f"{signal} power":       # the objective is the white signal's own power
        white = f"{what} {d.white_objective_value:.4g}"
    else:
        white = f"{signal} power {d.white_noise_power:.4g}, {what} {d.white_objective_value:.4g}"
    return (f"{powers}; white {signal} of the same guarantee: {white} (ratio of {what}, white / "
            f"designed: {d.power_ratio:.3g})")


def run(args) -> int:
    if args.mc is not None and args.mc < 0:
        raise InputError(f"--mc must be ≥ 0, got {args.mc}", field="--mc")
    check_jobs(args.jobs)
    t0 = time.perf_counter()
    overrides = parse_overrides(args.overrides)
    scenario = load_scenario(args.scenario, overrides=overrides)
    runs = scenario.validation.runs if args.mc is None else args.mc
    seed = scenario.seed if args.seed is None else args.seed
    if isinstance(scenario, PlantDesignScenario):
        return _run_plant(args, scenario, overrides, runs, seed, t0)
    if isinstance(scenario, MIMODesignScenario):
        return _run_mimo(args, scenario, overrides, runs, seed, t0)
    check_design_resources(scenario, runs=runs, jobs=args.jobs, max_memory=args.max_memory)
    out = Path(args.out or f"results/{scenario.name}")

    def design(jobs):
        return design_experiment(scenario, runs=runs, seed=seed, jobs=jobs, progress=True,
                                 checkpoint_dir=out, resume=args.resume)

    def write(result, jobs):
        return write_outputs(result, out, figures=not args.no_figures, jobs=jobs,
                             provenance=provenance(overrides=overrides, seed=seed, runs=runs))

    result = _run_in_folder(out, args, design, write)
    d, v = result.design, result.validation
    print(f"{scenario.name}: {d.family} (order {d.order}), {power_summary(d)}; "
          f"active: {', '.join(d.active) or 'none'}")
    if v is not None:
        se = v.stderr
        line = (f"  validation, {v.runs} runs: V_app(θ̂) ≤ 1/γ in {v.fraction_app_ok:.3f} ± "
                f"{se['fraction_app_ok']:.3f};" if v.fraction_app_ok is not None else
                f"  validation, {v.runs} runs:")
        if scenario.application.controller != "none":
            line += f" θ̂ ∈ E_app {v.fraction_in_app_ellipsoid:.3f},"
        line += f" θ̂ ∈ E_SI {v.fraction_in_si_ellipsoid:.3f} (α = {scenario.experiment.alpha})"
        signal = "reference" if d.closed_loop else "input"
        if v.white_fraction_app_ok is not None:
            line += f"; white {signal} of the same {signal} power: {v.white_fraction_app_ok:.3f}"
        print(line)
        for kind, e in result.empirical_power.items():
            label = (f"calibrated design (its shape at the least {signal} power)" if kind == "design"
                     else f"least {kind} {signal} power")
            if e.value is None:
                print(f"  {label} meeting α: none up to the largest power tried")
                continue
            print(f"  {label} meeting α in the Monte Carlo: {e.value:.4g} "
                  f"[{e.lower:.4g}, {e.upper:.4g}] ({e.runs} runs per power; designed {signal} power "
                  f"{d.designed_power:.4g}, "
                  f"empirical ratio {e.value / d.designed_power:.3g})" if d.designed_power > 0 else "")
        for name, c in result.constraint_checks.items():
            print(f"  {name}: Monte Carlo variance of Ĝ at most {c['max_ratio']:.3f} ± {c['stderr']:.3f} "
                  f"× the bound (worst at ω = {c['at_frequency']:.3g} rad/sample)")
    for note in result.notes:
        print(f"  note: {note}")
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0


def _run_in_folder(out: Path, args, run, write):
    """Run a design into the results folder ``out``: ``run(jobs)`` → result, ``write(result,
    jobs)`` → the files written; the folder is locked meanwhile and finished atomically. An
    interruption says whether finished Monte Carlo chunks can be resumed."""
    with RunFolder(out) as folder:
        jobs = resolve_jobs(args)
        try:
            result = run(jobs)
        except Interrupted as exc:
            exc.hint = (f"finished Monte Carlo chunks are kept in {out}; rerun with --resume to continue"
                        if (out / "validation.jsonl").exists() or (out / "hessian.jsonl").exists()
                        else "nothing to resume")
            raise
        folder.finish(write(result, jobs))
    return result


def _run_study(args, scenario, overrides, runs, seed, study, writer):
    """(folder, result) of ``study(scenario, …)`` run into its results folder and written there
    by ``writer(result, folder, figures=…, provenance=…)`` (plant and multivariable designs)."""
    out = Path(args.out or f"results/{scenario.name}")

    def design(jobs):
        return study(scenario, runs=runs, seed=seed, jobs=jobs, progress=True, checkpoint_dir=out,
                     resume=args.resume)

    def write(result, jobs):
        return writer(result, out, figures=not args.no_figures,
                      provenance=provenance(overrides=overrides, seed=seed, runs=runs))

    return out, _run_in_folder(out, args, design, write)


def _run_plant(args, scenario, overrides, runs, seed, t0) -> int:
    """``idmpc design`` of a plant-design scenario (a nonlinear plant under its own MPC)."""
    out, result = _run_study(args, scenario, overrides, runs, seed, design_plant_experiment,
                             write_plant_outputs)
    d, v = result.design, result.validation
    what = d.power_key.replace("_", " ")
    ref = d.reference.get("prbs", {})
    line = f"{scenario.name}: {len(d.chosen())} of {d.family.size} segments, {what} {d.power:.4g}"
    if ref.get(d.power_key) is not None:
        line += (f" vs the least PRBS meeting the same requirement {ref[d.power_key]:.4g} "
                 f"(ratio {d.power_ratio:.3g})")
    print(line + f"; realized margin {d.margin:.3g}")
    if v is not None:
        se = v.stderr
        line = (f"  validation, {v.runs} runs: V_app(θ̂) ≤ 1/γ in {v.fraction_app_ok:.3f} ± "
                f"{se['fraction_app_ok']:.3f}; θ̂ ∈ E_app {v.fraction_in_app_ellipsoid:.3f}, θ̂ ∈ E_SI "
                f"{v.fraction_in_si_ellipsoid:.3f} (α = {scenario.experiment.alpha})")
        if v.white_fraction_app_ok is not None:
            line += f"; white input of the same power: {v.white_fraction_app_ok:.3f}"
        print(line)
    for kind, e in result.empirical_power.items():
        name = {"white": "white", "prbs": "PRBS", "design": "calibrated design (its shape)"}[kind]
        u = result.empirical_units.get(kind)
        if e.value is None or u is None:
            print(f"  least {name} power meeting α: none up to the largest power tried")
            continue
        hold = f" (hold {u['hold']})" if "hold" in u else ""
        per = "in all channels" if kind == "design" else "per channel"
        head = f"{name} at its least power" if kind == "design" else f"least {name}{hold}"
        lo, hi = (end[d.power_key] for end in u["interval"])
        print(f"  {head} meeting α in the Monte Carlo: {what} {u[d.power_key]:.4g} [{lo:.4g}, {hi:.4g}] "
              f"(excitation {e.value:.4g} [{e.lower:.4g}, {e.upper:.4g}] {per}, {e.runs} runs per power; "
              f"empirical ratio {u[d.power_key] / d.power:.3g})")
    for note in result.notes:
        print(f"  note: {note}")
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0


def _run_mimo(args, scenario, overrides, runs, seed, t0) -> int:
    """``idmpc design`` of a multivariable design scenario (several inputs, an MPC application)."""
    out, result = _run_study(args, scenario, overrides, runs, seed, design_mimo_experiment,
                             write_mimo_outputs)
    data = result.to_dict()
    d, white, sig = data["design"], data["white"], data["signal"]
    print(f"{scenario.name}: MA({d['order']}) matrix spectrum, total input power {d['total_power']:.4g} "
          f"(channels {d['channel_powers'][0]:.3g}, {d['channel_powers'][1]:.3g}; input correlation "
          f"{d['input_correlation']:.2f}); independent white inputs of the same guarantee "
          f"{white['total_power']:.4g} (ratio {white['ratio']:.3g})")
    how = (f"the least of {sig['candidates']} draws, scaled ×{sig['calibration_scale']:.3g} so that its own "
           "information meets the requirement" if d["objective"] == "input_power" else
           f"the best of {sig['candidates']} draws in the {d['objective']} criterion at the budget; realized "
           f"margin {sig['realized_margin']:.3g}")
    print(f"  realized signal: total power {sig['total_power']:.4g} ({how}; ratio to white "
          f"{white['ratio_realized']:.3g})")
    if data["cross_spectrum_saving"] is not None:
        print(f"  uncorrelated inputs (diagonal spectrum) of the same guarantee: total power "
              f"{data['diagonal_design']['total_power']:.4g}: the cross-spectrum saves a factor "
              f"{data['cross_spectrum_saving']:.3g}")
    elif data["diagonal_design"] is not None:
        print(f"  {d['objective']} criterion at the budget: correlated inputs "
              f"{d['criterion']['design']:.5g}, uncorrelated {data['diagonal_design']['criterion']:.5g}, "
              f"white {d['criterion']['white_at_budget']:.5g} (larger is better)")
    v = data["validation"]
    if v is not None:
        se = v["stderr"]
        line = (f"  validation, {v['runs']} runs: V_app(θ̂) ≤ 1/γ in {v['fraction_app_ok']:.3f} ± "
                f"{se['fraction_app_ok']:.3f}; θ̂ ∈ E_app {v['fraction_in_app_ellipsoid']:.3f}, θ̂ ∈ E_SI "
                f"{v['fraction_in_si_ellipsoid']:.3f} (α = {scenario.experiment.alpha})")
        if v["white_fraction_app_ok"] is not None:
            line += f"; white inputs of the same total power: {v['white_fraction_app_ok']:.3f}"
        print(line)
        if v["meets_alpha"] is False:
            print("  warning: the design did not keep its α-promise in this Monte Carlo")
    for kind, e in data["empirical_power"].items():
        label = ("calibrated design (the realized signal's shape) at its least total power meeting α"
                 if kind == "design" else
                 f"least independent {kind.upper() if kind == 'prbs' else kind} total power meeting α")
        if e["value"] is None:
            print(f"  {label}: none up to the largest power tried")
        else:
            print(f"  {label} in the Monte Carlo: {e['value']:.4g} [{e['lower']:.4g}, {e['upper']:.4g}] "
                  f"({e['runs']} runs per power; empirical ratio {e['ratio']:.3g})")
    for note in result.notes:
        print(f"  note: {note}")
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0


def run_list(args) -> int:
    names = builtin_scenarios()
    width = max(len(n) for n in names)
    for name in names:
        data, _ = read_scenario(name)
        kind = data.get("kind", "design")
        print(f"{name:{width}s} [{kind:12s}] {data.get('description', '')}")
    print("run design and plant-design scenarios with `idmpc design NAME`, mpc and mpcx scenarios with "
          "`idmpc mpc NAME`")
    return 0
