"""``idmpc sweep SCENARIO --grid KEY=V1,V2,… [--grid …]``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from idmpc._output import RunFolder
from idmpc.cli.jobs import check_jobs, resolve_jobs
from idmpc.errors import InputError, Interrupted
from idmpc.scenario import load_scenario
from idmpc.scenario.overrides import parse_grid, parse_overrides
from idmpc.studies.sweep import sweep


def run(args) -> int:
    if args.mc < 0 or args.mc == 1:
        raise InputError(f"--mc must be 0 or ≥ 2, got {args.mc}", field="--mc")
    check_jobs(args.jobs)
    t0 = time.perf_counter()
    overrides = parse_overrides(args.overrides)
    sc = load_scenario(args.scenario, overrides=overrides)
    grid = parse_grid(args.grid)
    both = sorted(set(grid) & set(overrides))
    if both:
        raise InputError(f"{both[0]} is given both in --grid and in --set; keep one", field="--grid")
    out = Path(args.out or f"results/sweep-{sc.name}")
    total = 1
    for v in grid.values():
        total *= len(v)
    from tqdm import tqdm

    tty = sys.stderr.isatty()  # a bar with ETA on a terminal; plain periodic lines otherwise
    bar = tqdm(total=total, desc="sweep", unit="point", mininterval=0.5 if tty else 30.0,
               ascii=not tty)
    try:
        with RunFolder(out):
            rows = sweep(sc, grid, out, runs=args.mc, jobs=resolve_jobs(args), resume=args.resume,
                         progress=None if bar is None else bar.update)
    except Interrupted as exc:
        exc.hint = f"finished points are kept in {out}/points.jsonl; rerun with --resume to continue"
        raise
    finally:
        if bar is not None:
            bar.close()
    failed = sum(r.get("status") != "ok" for r in rows)
    print(f"{sc.name}: {len(rows)} points ({failed} failed) in {time.perf_counter() - t0:.1f} s; "
          f"wrote {out}/sweep.csv")
    if failed == len(rows):
        print("  every point failed (see the error column of sweep.csv)", file=sys.stderr)
        return 3
    return 0
