"""``idmpc check --estimate RESULT --scenario SCENARIO``: is the identified model good enough
for the design's application? (:mod:`idmpc.validation.check`, :mod:`idmpc.studies.check`)"""

from __future__ import annotations

import io as _io
import json
import time
from pathlib import Path

from idmpc._output import RunFolder
from idmpc._provenance import provenance
from idmpc.cli.jobs import check_jobs, resolve_jobs
from idmpc.errors import InputError
from idmpc.identification import load_estimate
from idmpc.io import atomic_write_bytes, write_json
from idmpc.scenario.kinds import load_scenario
from idmpc.scenario.overrides import parse_overrides
from idmpc.studies.check import check_against_scenario


def run(args) -> int:
    import numpy as np

    t0 = time.perf_counter()
    if args.samples < 0:
        raise InputError(f"--samples must be ≥ 0, got {args.samples}", field="--samples")
    if args.seed < 0:
        raise InputError(f"--seed must be ≥ 0, got {args.seed}", field="--seed")
    check_jobs(args.jobs)
    est = load_estimate(args.estimate)
    scenario = load_scenario(args.scenario, overrides=parse_overrides(args.overrides))
    hessian = None
    if args.hessian_from:
        try:
            hessian = np.asarray(json.loads(Path(args.hessian_from).read_text())["hessian"]["matrix"], float)
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise InputError(f"--hessian-from {args.hessian_from}: no hessian.matrix of a design result "
                             f"({type(exc).__name__}: {exc})", field="--hessian-from") from None
    out = Path(args.out or f"results/check-{scenario.name}")
    with RunFolder(out) as folder:
        res = check_against_scenario(est, scenario, samples=args.samples, seed=args.seed,
                                     jobs=resolve_jobs(args), hessian=hessian)
        data = {"estimate": {"source": str(args.estimate), "names": list(est.model.names),
                             "theta": est.theta, "std": est.std},
                "scenario": scenario.name, "check": res.summary(),
                "timing": {"total_seconds": time.perf_counter() - t0},
                "provenance": provenance(seed=args.seed, runs=args.samples)}
        written = [_figure(out / "check.png", res, list(est.model.names)),
                   write_json(out / "result.json", data)]
        folder.finish(written)
    p = res.probability
    print(f"{scenario.name}: V_app(θ) ≤ 1/γ = {1 / res.gamma:.4g} with probability {p:.3f} ± "
          f"{res.probability_stderr:.3f} (α = {res.alpha}; quadratic {res.quadratic_probability:.3f}); "
          f"confidence ellipsoid in the application set: {'yes' if res.contained else 'no'} "
          f"(ratio {res.ellipsoid_ratio:.3g}"
          + (f", boundary {res.boundary_ratio:.3g}" if res.boundary_ratio is not None else "") + ")")
    print(f"  verdict: {'yes' if res.ok else 'no'} — the model is "
          f"{'good enough' if res.ok else 'NOT good enough'} for the application")
    if res.data_factor is not None:
        print(f"  the design's test passes with about {res.data_factor:.3g}× the information: "
              f"{res.data_factor:.3g}× the samples at the same input power, or {res.data_factor:.3g}× the "
              "input power at the same length (the covariance scales as 1/(N · power))")
    elif not res.ok:
        print("  the design's test passes but the sampled probability falls short: the quadratic "
              "approximation of V_app is optimistic at this uncertainty; more data will help, by an "
              "amount the test cannot say")
    for n in res.notes:
        print(f"  note: {n}")
    print(f"wrote {out}/result.json, check.png")
    # the answer is the exit status too: 0 good enough, 1 not (2 and 3 are errors)
    return 0 if res.ok else 1


def _figure(path, res, names):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = res.theta.size
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)] or [(0, 0)]
    cols = min(len(pairs), 3)
    rows = -(-len(pairs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), squeeze=False)
    for ax, dims in zip(axes.flat, pairs, strict=False):
        res.plot(ax, dims=dims, names=names)
    for ax in list(axes.flat)[len(pairs):]:
        ax.set_visible(False)
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
