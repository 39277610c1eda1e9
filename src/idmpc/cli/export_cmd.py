"""``idmpc export c SCENARIO``: an MPC scenario's controller as dependency-free C."""

from __future__ import annotations

import time
from pathlib import Path

from idmpc.errors import InputError
from idmpc.nmpc.ctarget.library import BENCH_MAX_REPEATS
from idmpc.scenario.kinds import load_any
from idmpc.scenario.mpc import MPCScenario
from idmpc.scenario.overrides import parse_overrides
from idmpc.studies.export import export_scenario


def run(args) -> int:
    t0 = time.perf_counter()
    if not 0 <= args.bench <= BENCH_MAX_REPEATS:
        raise InputError(f"--bench must be 0 … {BENCH_MAX_REPEATS} closed loops, got {args.bench}",
                         field="--bench")
    if args.bench and args.no_build:
        raise InputError("--bench runs the built harness: drop --no-build", field="--bench")
    sc = load_any(args.scenario, overrides=parse_overrides(args.overrides), command="mpc")
    if not isinstance(sc, MPCScenario):
        raise InputError(f"export c takes an mpc scenario (kind = \"mpc\"), got {type(sc).__name__}",
                         field="scenario")
    out = args.out or f"results/{sc.name}-c"
    ex = export_scenario(sc, out, name=args.name, force=args.force, build=False if args.no_build else None,
                         bench=args.bench, estimator=not args.no_estimator)
    d = ex.to_dict()
    print(f"{sc.name}: the MPC as C in {out}/ ({len(d['files'])} files, {d['bytes'] / 1e3:.0f} kB; "
          f"workspace {d['workspace_bytes'] / 1e3:.1f} kB)")
    for f, size in d["files"].items():
        print(f"  {f:<24} {size:>8} bytes")
    if ex.bench:
        b = ex.bench
        print(f"  step in C over {b['repeats']} closed loops of {b['steps']} samples: "
              f"median {b['median_us']:.1f} µs, p95 {b['p95_us']:.1f} µs, max {b['max_us']:.1f} µs "
              f"({b['fallbacks']} fallbacks)")
        if "estimator_median_us" in b:
            print(f"  estimator update in C: median {b['estimator_median_us']:.1f} µs, "
                  f"p95 {b['estimator_p95_us']:.1f} µs")
    took = f"{time.perf_counter() - t0:.1f} s"
    if (Path(out) / "main").exists():
        print(f"  exported and built in {took} (rebuild: make -C {out})")
    else:
        print(f"  exported in {took}, not built (build: make -C {out})")
    return 0
