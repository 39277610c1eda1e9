"""``idmpc bench NAME [--json FILE]``: benchmarks that print JSON."""

from __future__ import annotations

import importlib
import json

from idmpc._output import check_output_file
from idmpc.errors import InputError
from idmpc.io import to_jsonable, write_json


def run(args) -> int:
    if args.repeats < 1:
        raise InputError(f"--repeats must be ≥ 1, got {args.repeats}", field="--repeats")
    if args.runs is not None and args.runs < 2:
        raise InputError(f"--runs must be ≥ 2, got {args.runs}", field="--runs")
    if args.starts < 1:
        raise InputError(f"--starts must be ≥ 1, got {args.starts}", field="--starts")
    if args.json_file:
        check_output_file(args.json_file, "--json")
    module = importlib.import_module(f"idmpc.bench.{args.name}")
    if args.name == "applications":
        result = module.run(repeats=args.repeats)
    elif args.name == "design":
        result = module.run(repeats=min(args.repeats, 5))
    elif args.name == "identification":
        result = module.run(repeats=min(args.repeats, 5))
    elif args.name == "basin":
        result = module.run(starts=args.starts)
    elif args.name == "estimators":
        result = module.run(seeds=args.runs or 50)
    elif args.name == "c_target":
        result = module.run_c_target(repeats=min(args.repeats, 9))
    elif args.name == "scaling":
        result = module.run(runs=args.runs or 10_000)
    else:   # mpc: closed loops of a few ms each, alternating engines; 5 spread noise bursts
        result = module.run(repeats=min(args.repeats, 5), starts=args.starts)
    if args.json_file:
        write_json(args.json_file, result)
    print(json.dumps(to_jsonable(result), indent=2))
    return 0
