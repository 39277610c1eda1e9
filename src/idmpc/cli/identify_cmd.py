"""``idmpc identify SYSTEM``: one identification experiment on a built-in system, with a
Monte Carlo check that the reported uncertainty is honest; ``idmpc identify --data FILE
--model SPEC``: a model from measured data (:mod:`idmpc.cli.identify_data`)."""

from __future__ import annotations

import io as _io
import time
from argparse import Namespace
from pathlib import Path

import numpy as np

from idmpc._output import RunFolder
from idmpc._provenance import provenance
from idmpc.cli.identify_data import run_data, run_plant_scenario
from idmpc.cli.jobs import check_jobs, resolve_jobs
from idmpc.cli.signal_cmd import make_signal
from idmpc.errors import InputError
from idmpc.identification import ConfidenceEllipsoid, identify
from idmpc.io import atomic_write_bytes, write_json, write_signal
from idmpc.systems import get_system
from idmpc.validation import identification_study


def _input(args):
    return make_signal(Namespace(kind=args.input, length=args.length, power=args.power, band=None,
                           seed=args.seed, period=None, design_file=None))


def run(args) -> int:
    t0 = time.perf_counter()
    if args.data is not None:
        if args.system is not None:
            raise InputError(f"give either SYSTEM ({args.system}) or --data, not both", field="--data")
        return run_data(args)
    if args.system is None:
        raise InputError("give a built-in SYSTEM, a plant-identification scenario (.toml) or --data FILE "
                         "--model SPEC", field="system")
    if args.system.endswith(".toml"):
        return run_plant_scenario(args, t0)
    for option in ("model", "validation", "u", "y", "plant", "free"):
        if getattr(args, option) is not None:
            raise InputError(f"--{option} applies to --data only", field=f"--{option}")
    system = get_system(args.system)
    if args.mc < 0 or args.mc == 1:
        raise InputError(f"--mc must be 0 or ≥ 2, got {args.mc}", field="--mc")
    if not 0 < args.alpha < 1:
        raise InputError(f"--alpha must lie in (0, 1), got {args.alpha}", field="--alpha")
    check_jobs(args.jobs)
    k = len(system.model.names)
    if args.length <= 2 * k:
        raise InputError(f"--length must exceed twice the number of parameters ({k} for {system.name}) "
                         f"to identify them, got {args.length}", field="--length")
    out = Path(args.out or f"results/identify-{system.name}")
    with RunFolder(out) as folder:
        return _run(args, system, out, folder, t0, provenance)


def _run(args, system, out, folder, t0, provenance) -> int:
    u = _input(args).values
    model, lam = system.model, system.lambda0
    rng = np.random.default_rng(np.random.SeedSequence(args.seed).spawn(1)[0])
    y = model.simulate(u, np.sqrt(lam) * rng.standard_normal(u.size))
    est = identify(model, y, u)
    result = {
        "system": {"name": system.name, "description": system.description,
                   "structure": getattr(model, "structure", type(model).__name__),
                   "names": list(model.names), "theta0": model.theta, "lambda0": lam},
        "experiment": {"input": args.input, "N": int(u.size), "power": args.power,
                       "seed": args.seed},
        "estimate": est.summary(),
    }
    study = None
    if args.mc:
        study = identification_study(model, lam, u, args.mc, alpha=args.alpha, seed=args.seed,
                                     jobs=resolve_jobs(args))
        result["monte_carlo"] = study.summary()
    result["timing"] = {"total_seconds": time.perf_counter() - t0}
    result["provenance"] = provenance(seed=args.seed, runs=args.mc)
    written = [write_signal(out / "input.csv", u, Ts=getattr(model, "Ts", None))]
    if study is not None:
        written.append(_figure(out / "ellipse.png", model, est, study))
    written.append(write_json(out / "result.json", result))
    folder.finish(written)
    line = (f"{system.name}: θ̂ = {np.array2string(est.theta, precision=5)}, "
            f"std = {np.array2string(est.std, precision=2)}")
    if study is not None:
        line += (f"; MC {len(study.estimates)} runs: coverage {study.coverage:.3f} "
                 f"± {study.stderr:.3f} (α = {args.alpha})")
    print(line)
    print(f"wrote {out}/result.json, input.csv" + (", ellipse.png" if study is not None else ""))
    return 0


def _figure(path, model, est, study) -> None:
    """The Monte Carlo θ̂ cloud and E_SI on every pair of parameters (the four with the
    largest relative spread when there are more), projections both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rel = np.sqrt(np.diag(study.predicted_covariance)) / np.maximum(np.abs(study.theta0), 1e-12)
    keep = sorted(np.argsort(rel)[::-1][:4].tolist()) if rel.size > 1 else [0]
    pairs = [(i, j) for a, i in enumerate(keep) for j in keep[a + 1:]] or [(0, 0)]
    cols = min(3, len(pairs))
    rows = -(-len(pairs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), squeeze=False)
    e_si = ConfidenceEllipsoid(study.theta0, study.predicted_covariance, study.alpha)
    names = list(model.names)
    for k, (ax, (i, j)) in enumerate(zip(axes.flat, pairs, strict=False)):
        ax.plot(study.estimates[:, i], study.estimates[:, j], ".", ms=3, alpha=0.5, label="θ̂ (Monte Carlo)")
        if i != j:
            e_si.plot(ax, dims=(i, j), color="C1", label=f"E_SI (projection), α = {study.alpha}")
        ax.plot(study.theta0[i], study.theta0[j], "k+", ms=10, label="θ₀")
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.ticklabel_format(style="sci", scilimits=(-3, 3))
        ax.tick_params(labelsize=7)
        ax.locator_params(nbins=5)
        if k == 0:
            ax.legend(loc="best", fontsize=7)
    for ax in list(axes.flat)[len(pairs):]:
        ax.set_visible(False)
    more = f" (4 of {rel.size} parameters: the widest)" if rel.size > 4 else ""
    fig.suptitle(f"{len(study.estimates)} experiments: θ₀ ∈ E_SI in {study.coverage_true:.3f} "
                 f"(α = {study.alpha}){more}", fontsize=9)
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
