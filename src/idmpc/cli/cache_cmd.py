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
    p.add_argument("--show", default=None, metavar="PLANT",
                   help="print the generated source of PLANT's most recently used kernel")
    p.set_defaults(run=run)


def run(args) -> int:
    from idmpc.nmpc.kernel import cache_dir, clear_kernel_cache, kernel_cache_entries

    if args.show is not None:
        if args.clear:
            raise InputError("--show and --clear do not go together", field="--show")
        entries = [e for e in kernel_cache_entries() if e["plant"] == args.show]
        if not entries:
            known = sorted({e["plant"] for e in kernel_cache_entries()})
            raise InputError(f"--show {args.show}: no compiled kernel of that plant in {cache_dir()} "
                             f"(compiled: {', '.join(known) or 'none'})", field="--show")
        latest = max(entries, key=lambda e: e["last_used"])
        print(f"# {latest['file']}")
        from pathlib import Path

        print(Path(latest["file"]).read_text())
        return 0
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
