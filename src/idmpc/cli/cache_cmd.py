"""``idmpc cache [--clear] [--older-than DAYS]``: the compiled MPC kernels on disk."""

from __future__ import annotations

import json

from idmpc.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "cache", help="list or clear the compiled MPC kernels",
        description="List the compiled MPC kernels (one per plant, RK4 substeps and problem "
        "size; in $IDMPC_CACHE_DIR, else ~/.cache/idmpc) as JSON, or remove them. Each new "
        "idmpc version or plant definition compiles new ones; old ones are never used again.",
    )
    p.add_argument("--clear", action="store_true", help="remove the kernels (all, or see --older-than)")
    p.add_argument("--older-than", type=float, default=None, metavar="DAYS",
                   help="with --clear: only kernels not used for DAYS days")
    p.set_defaults(run=run)


def run(args) -> int:
    from idmpc.nmpc.kernel import cache_dir, clear_kernel_cache, kernel_cache_entries

    if args.older_than is not None and not args.clear:
        raise InputError("--older-than needs --clear")
    if args.older_than is not None and not args.older_than >= 0:
        raise InputError(f"--older-than must be ≥ 0 days, got {args.older_than}")
    if args.clear:
        removed = clear_kernel_cache(args.older_than)
        print(json.dumps({"cache_dir": str(cache_dir()), "removed": removed}, indent=2))
        return 0
    entries = kernel_cache_entries()
    print(json.dumps({"cache_dir": str(cache_dir()), "kernels": entries,
                      "total_bytes": sum(e["bytes"] for e in entries)}, indent=2))
    return 0
