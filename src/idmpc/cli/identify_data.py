"""``idmpc identify --data FILE --model SPEC``: a model from measured data, validated.

Reads the data (CSV, .npz, .mat), identifies the structure (or each structure of an order
grid, ranked), and writes result.json (θ̂ with names, std, covariance, λ̂, fits, residual
tests, the order table), model.json (the estimate, for ``idmpc check`` and the library's
``load_estimate``) and the figures compare.png and residuals.png.
"""

from __future__ import annotations

import io as _io
import time
from pathlib import Path

import numpy as np

from idmpc._output import RunFolder
from idmpc._provenance import provenance
from idmpc.errors import InputError
from idmpc.identification.data import load_data
from idmpc.identification.fit import identify
from idmpc.identification.mimo_spec import MIMO_METHODS
from idmpc.identification.plant_delay import DELAY_SEARCHES
from idmpc.identification.validate import channel_label, compare, order_selection, residual_analysis
from idmpc.io import atomic_write_bytes, write_json
from idmpc.models.spec import parse_structures
from idmpc.plants.user import UserPlantError
from idmpc.scenario.kinds import load_any, load_scenario
from idmpc.scenario.overrides import parse_overrides
from idmpc.studies.identify_mimo import identify_mimo
from idmpc.studies.identify_plant_data import LINEAR_FAMILIES, identify_from_scenario, identify_plant_data


def _structures(spec: str, Ts: float):
    if spec.lower().endswith(".toml"):
        import dataclasses


        model = load_scenario(spec).model.build()
        if hasattr(model, "integrators"):
            model = dataclasses.replace(model, Ts=Ts)
        elif abs(getattr(model, "Ts", Ts) - Ts) > 1e-9 * Ts:
            raise InputError(f"--model {spec}: the scenario's model is sampled at Ts = {model.Ts:g} s, the "
                             f"data at {Ts:g} s", field="--model")
        return [model], True
    return parse_structures(spec, Ts=Ts), False


def _load(paths, args, option, *, detrend: bool = True):
    """The record of one file, or the experiments of several merged (each detrended alone)."""
    parts = []
    for path in [paths] if isinstance(paths, str) else paths:
        data = load_data(path, u=args.u, y=args.y, Ts=args.Ts)
        parts.append(data if args.detrend == "none" or not detrend else data.detrend(args.detrend))
    try:
        return parts[0].merge(*parts[1:]) if len(parts) > 1 else parts[0]
    except ValueError as exc:
        raise InputError(f"{option}: {exc}", field=option) from None


def run_data(args) -> int:
    t0 = time.perf_counter()
    if args.plant is not None:
        return _run_plant(args, t0)
    if args.model is None:
        raise InputError("--data needs --model SPEC (e.g. oe(nb=2,nf=2,nk=1)) or --plant FILE",
                         field="--model")
    if not 0 < args.level < 1:
        raise InputError(f"--level must lie in (0, 1), got {args.level}", field="--level")
    if args.horizon < 1:
        raise InputError(f"--horizon must be ≥ 1, got {args.horizon}", field="--horizon")
    data = _load(args.data, args, "--data")
    validation = _load(args.validation, args, "--validation") if args.validation else None
    if data.nu > 1 or data.ny > 1 or _mimo_method(args.model):
        return _run_mimo(args, data, validation, t0)
    structures, from_scenario = _structures(args.model, data.Ts)
    out = Path(args.out or f"results/identify-{Path(args.data[0]).stem}")
    with RunFolder(out) as folder:
        return _run(args, data, validation, structures, from_scenario, out, folder, t0, provenance)


def _numbers(text, option: str):
    """A comma list of numbers from the command line, or None."""
    if text is None:
        return None
    try:
        return [float(v) for v in str(text).split(",")]
    except ValueError:
        raise InputError(f"{option} must be numbers separated by commas, got {text!r}",
                         field=option) from None


def _delay(text):
    """--delay: numbers, or a search: 'auto' (one delay for every input) or 'auto-each' (one
    per input), each with an optional ':MAX'."""
    word, colon, top = str(text).strip().lower().partition(":") if text is not None else ("", "", "")
    if word in DELAY_SEARCHES:
        if not colon:
            return word
        try:
            top = int(top)
        except ValueError:
            top = -1
        if top < 0:
            raise InputError(f"--delay {word}:MAX takes a whole number of samples ≥ 0, got {text!r}",
                             field="--delay")
        return (word, top)
    if word.startswith("auto"):
        raise InputError(f"--delay must be numbers, {' or '.join(DELAY_SEARCHES)} (with an optional :MAX), "
                         f"got {text!r}", field="--delay")
    return _numbers(text, "--delay")


#: identify_plant_data's arguments → idmpc identify's options (for the errors' names)
_OPTIONS = {"u_op": "--u-op", "x0": "--x-op", "n_starts": "--starts", "window": "--window", "free": "--free",
            "measured": "--measured", "u": "--u", "y": "--y", "segment_length": "--shooting",
            "lags": "--lags", "level": "--level", "delay": "--delay", "--model": "--linear"}


def _run_plant(args, t0) -> int:
    """A plant of the user's own from measured data: θ̂ and x̂(0), validated against a linear model."""
    if args.model is not None:
        raise InputError("give --plant or --model, not both", field="--plant")
    if not args.free:
        raise InputError("--plant needs --free name,… (the parameters to identify)", field="--free")
    if args.detrend != "constant":
        raise InputError("a plant is identified from the raw signals: drop --detrend", field="--detrend")
    data = _load(args.data, args, "--data", detrend=False)
    validation = _load(args.validation, args, "--validation", detrend=False) if args.validation else None
    try:
        result = identify_plant_data(
            data, args.plant, args.free.split(","), validation=validation,
            measured=None if args.measured is None else args.measured.split(","),
            u_op=_numbers(args.u_op, "--u-op"), x_op=_numbers(args.x_op, "--x-op"),
            x0="given" if args.x0 == "zero" else "estimate", window=args.window, n_starts=args.starts,
            criterion="output-error" if args.shooting == 0 else "multiple-shooting",
            segment_length=args.shooting or None, lags=args.lags, level=args.level,
            delay=_delay(args.delay), linear=_linear_families(args.linear),
            horizon=args.horizon)
    except UserPlantError as exc:
        exc.field = "--plant"
        raise
    except InputError as exc:        # the library's argument, named as the command line's option
        option = _OPTIONS.get(exc.field)
        if option is None:
            raise
        raise InputError(f"{option}: {exc}", field=option) from None
    return finish_plant(result, Path(args.out or f"results/identify-{Path(args.data[0]).stem}"), t0)


def _linear_families(text):
    """--linear: specs separated by ';' (each may hold commas), 'none', or the default."""
    if text is None:
        return LINEAR_FAMILIES
    if text.strip().lower() == "none":
        return None
    specs = [s.strip() for s in text.split(";") if s.strip()]
    if not specs:
        raise InputError("--linear: give model specs separated by ';' (e.g. ss(n=2:4);arx(na=2,nb=2,nk=1)) "
                         "or none", field="--linear")
    return specs


def run_plant_scenario(args, t0) -> int:
    """``idmpc identify SCENARIO.toml``: a plant-identification scenario, its files and plant."""
    for option in ("model", "plant", "free", "validation", "u", "y", "linear"):
        if getattr(args, option) is not None:
            raise InputError(f"--{option} is the scenario's to set ([data], [model], [plant]); drop it or "
                             "use --set", field=f"--{option}")
    sc = load_any(args.system, overrides=parse_overrides(args.overrides), command="identify")
    return finish_plant(identify_from_scenario(sc), Path(args.out or f"results/{sc.name}"), t0,
                        {"scenario": sc.to_dict()})


def finish_plant(result, out: Path, t0, extra: dict | None = None) -> int:
    """A plant identification's files written and its lines printed; the exit code (3 when the
    optimizer stopped at its cap)."""
    with RunFolder(out) as folder:
        written = result.write(out, {**(extra or {}), "timing": {"total_seconds": time.perf_counter() - t0},
                                     "provenance": provenance(seed=None, runs=None)})
        folder.finish(written)
    data = result.record
    e, v = result.estimate, result.validation
    std = np.sqrt(np.diag(e.covariance))
    print(f"{e.model.plant.name}: " + ", ".join(f"{n} = {t:.6g} ± {s:.2g}" for n, t, s in
                                                 zip(e.model.free, e.theta, std, strict=True)))
    starts = result.to_dict()["starts"]
    if starts is not None:
        print(f"  {starts['reached_best']} of {starts['starts_converged']} converged starts reached the "
              "least loss" + ("" if starts["reached_best"] == starts["starts_converged"] else
                              f" (others stopped at losses up to {starts['minima'][-1]['loss']:.3g})"))
    names = data.output_names
    for i, name in enumerate(names):
        line = f"  {name}: RMS error {v.rms[i]:.4g}, fit {v.fit[i]:.1f} %"
        if result.linear is not None:
            line += (f"; linear {result.linear['structure']}: RMS {result.linear['rms'][i]:.4g}, "
                     f"fit {result.linear['fit_percent'][i]:.1f} %")
        print(line)
        if v.horizon:
            line = (f"    {v.horizon}-step prediction: RMS {v.prediction_rms[i]:.4g}, "
                    f"fit {v.prediction_fit[i]:.1f} %")
            if result.linear is not None and "prediction" in result.linear:
                lp = result.linear["prediction"]
                line += f"; linear: RMS {lp['rms'][i]:.4g}, fit {lp['fit_percent'][i]:.1f} %"
            print(line)
        alpha = 1 - v.level
        indep = ", ".join(f"{u} p = {p:.3g}"
                          for u, p in zip(data.input_names, v.independence_p[i], strict=True))
        print(f"    simulation error independent of the inputs: {indep}"
              + ("" if np.all(v.independence_p[i] >= alpha) else " — NOT independent: the model misses "
                 "part of the input's effect") + f"; white p = {v.whiteness_p[i]:.3g}")
    for n in result.notes:
        print(f"  note: {n}")
    print(f"wrote {out}/" + ", ".join(p.name for p in written))
    return 0 if e.converged else 3


def _mimo_method(spec: str) -> bool:
    """Whether SPEC names a method only the multivariable path has (ss, n4sid, quadtank)."""
    name = spec.split("(", 1)[0].strip().lower()
    return name in MIMO_METHODS and name not in ("arx", "fir")


def _run_mimo(args, data, validation, t0) -> int:
    """Several inputs or outputs: identify_mimo, its files, a line per output."""
    if args.criterion == "fpe":
        raise InputError("--criterion fpe is for one output; use fit, aic or bic", field="--criterion")
    result = identify_mimo(data, args.model, validation, criterion=args.criterion, horizon=args.horizon,
                           lags=args.lags, level=args.level, x0=args.x0)
    out = Path(args.out or f"results/identify-{Path(args.data[0]).stem}")
    with RunFolder(out) as folder:
        written = result.write(out, {"timing": {"total_seconds": time.perf_counter() - t0},
                                     "provenance": provenance(seed=None, runs=None)})
        folder.finish(written)
    m = result.model
    print(f"{result.table[result.best]['structure']}: order {m.order}, {m.nu} inputs "
          f"({', '.join(m.input_names)}), {m.ny} outputs ({', '.join(m.output_names)})")
    v = result.validation
    for i, name in enumerate(v.output_names):
        p_ind = ", ".join(f"{u} p = {v.independence_p[i, j]:.3g}" for j, u in enumerate(v.input_names))
        print(f"  {name}: simulation fit {v.simulation_fit[i]:.1f} %, {v.horizon}-step "
              f"{v.prediction_fit[i]:.1f} %; whiteness p = {v.whiteness_p[i]:.3g}; {p_ind}")
    for n in result.notes:
        print(f"  note: {n}")
    print(f"wrote {out}/" + ", ".join(p.name for p in written))
    # an optimizer that stopped short is a numerical failure: the files are written, exit 3
    return 0 if getattr(result.estimate, "converged", True) else 3


def _run(args, data, validation, structures, from_scenario, out, folder, t0, provenance) -> int:
    options = {}
    if not from_scenario and not getattr(structures[0], "is_linear_regression", True) \
            and hasattr(structures[0], "orders"):
        options["theta_init"] = "arx"   # polynomial PEM starts from an ARX fit, not from θ = 0
    rows, best = order_selection(structures, data, validation, criterion=args.criterion, **options) \
        if len(structures) > 1 or validation is not None else _single(structures[0], data, options)
    est = rows[best]["estimate"]
    check = validation if validation is not None else data
    sim, kstep = compare(est, check), compare(est, check, args.horizon)
    resid = residual_analysis(est, data, lags=args.lags, level=args.level)
    resid_val = residual_analysis(est, validation, lags=args.lags, level=args.level) \
        if validation is not None else None
    notes = []
    if not est.converged:
        notes.append(f"the prediction-error optimizer stopped after {est.iterations} iterations without "
                     "converging; the estimate and its covariance may be off")
    if not resid.white:
        notes.append(f"the residuals are not white (p = {resid.whiteness_p:.3g} < {1 - args.level:.3g}): "
                     "the noise model or the orders are too small; the covariance is then not reliable")
    if not resid.independent:
        notes.append(f"the residuals depend on the input (p = {resid.independence_p:.3g}): the input "
                     "dynamics G are not captured; try higher orders or another delay nk")
    result = {
        "data": {"source": data.source, "N": len(data), "Ts": data.Ts, "experiments": data.n_experiments,
                 "input": {"name": data.input_name, "unit": data.input_unit},
                 "output": {"name": data.output_name, "unit": data.output_unit},
                 "detrend": args.detrend, "offsets": {"u": data.offsets[0], "y": data.offsets[1]},
                 "validation": None if validation is None else {"source": validation.source,
                                                                "N": len(validation)}},
        "estimate": {**est.to_dict(), "structure": rows[best]["structure"]},
        "fit": {"on": "validation" if validation is not None else "estimation",
                "simulation_percent": sim.fit_percent, "k_step_percent": kstep.fit_percent,
                "horizon": args.horizon},
        "residuals": {"estimation": resid.summary(),
                      **({"validation": resid_val.summary()} if resid_val is not None else {})},
        "notes": notes,
    }
    if len(rows) > 1:
        result["order_selection"] = {
            "criterion": args.criterion or ("fit" if validation is not None else "bic"),
            "best": rows[best]["structure"],
            "table": [{k: v for k, v in r.items() if k != "estimate"} for r in rows]}
    result["timing"] = {"total_seconds": time.perf_counter() - t0}
    result["provenance"] = provenance(seed=None, runs=None)
    written = [est.save(out / "model.json"),
               _compare_figure(out / "compare.png", data if validation is None else validation, sim, kstep,
                               args.detrend),
               _residual_figure(out / "residuals.png", resid, data)]
    written.append(write_json(out / "result.json", result))
    folder.finish(written)
    names = est.model.names if hasattr(est.model, "names") else range(est.n_params)
    print(f"{rows[best]['structure']}: " + ", ".join(
        f"{n} = {v:.5g} ± {s:.2g}" for n, v, s in zip(names, est.theta, est.std, strict=True)))
    print(f"  fit on {result['fit']['on']} data: simulation {sim.fit_percent:.1f} %, "
          f"{args.horizon}-step {kstep.fit_percent:.1f} %; residuals: whiteness p = {resid.whiteness_p:.3g}"
          f", input-independence p = {resid.independence_p:.3g} "
          f"({'passed' if resid.passed else 'REJECTED'} at {args.level:g})")
    for n in notes:
        print(f"  note: {n}")
    print(f"wrote {out}/result.json, model.json, compare.png, residuals.png")
    # an optimizer that stopped short is a numerical failure: the files are written, exit 3
    return 0 if est.converged else 3


def _single(model, data, options):
    est = identify(model, data, **options)
    return [{"structure": channel_label(model), "estimate": est}], 0


def _save(fig, path):
    import matplotlib.pyplot as plt

    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _axis_label(name, unit):
    return f"{name} [{unit}]" if unit else name


def _compare_figure(path, data, sim, kstep, detrend: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = data.time
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, data.y, color="0.3", lw=1.0, label="measured")
    ax.plot(t, sim.y_hat, color="C0", lw=1.0, label=f"simulated (fit {sim.fit_percent:.1f} %)")
    ax.plot(t, kstep.y_hat, color="C1", lw=0.8, ls="--",
            label=f"{kstep.horizon}-step ahead (fit {kstep.fit_percent:.1f} %)")
    ax.set_xlabel("time [s]" if data.Ts != 1.0 else "sample")
    ax.set_ylabel(_axis_label(data.output_name, data.output_unit))
    removed = {"constant": " (mean removed)", "linear": " (trend removed)"}.get(detrend, "")
    ax.set_title(f"model output against {data.source or 'the data'}{removed}")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def _residual_figure(path, ra, data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5))
    a1.stem(ra.lags[1:], ra.autocorrelation[1:], basefmt=" ", label="r_ε(τ)/r_ε(0)")
    a2.stem(ra.cross_lags, ra.cross_correlation, basefmt=" ", label="r_εu(τ)")
    for ax, what, p in ((a1, "whiteness", ra.whiteness_p), (a2, "input independence", ra.independence_p)):
        ax.axhspan(-ra.band, ra.band, color="C1", alpha=0.2, label=f"{100 * ra.level:g} % band")
        ax.set_title(f"{what}: p = {p:.3g} ({'passed' if p >= 1 - ra.level else 'rejected'})", fontsize=9)
        ax.legend(fontsize=8, loc="upper right")
    a1.set_xlabel("lag τ [samples]")
    a1.set_ylabel("autocorrelation")
    a2.set_xlabel(f"lag τ [samples] (ε(t) against {data.input_name}(t − τ))")
    a2.set_ylabel("cross-correlation")
    fig.tight_layout()
    return _save(fig, path)
