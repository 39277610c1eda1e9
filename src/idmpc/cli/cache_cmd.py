"""``idmpc cache [--clear] [--older-than DAYS]``: the compiled MPC kernels on disk (numba's
modules and the C engine's libraries)."""

from __future__ import annotations

import json

from idmpc.errors import InputError
from idmpc.nmpc.ctarget.build import c_cache_entries, clear_c_cache
from idmpc.nmpc.kernel_cache import cache_dir, clear_kernel_cache, kernel_cache_entries


def run(args) -> int:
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
        removed = clear_kernel_cache(args.older_than) + clear_c_cache(args.older_than)
        print(json.dumps({"cache_dir": str(cache_dir()), "removed": removed}, indent=2))
        return 0
    entries, libraries = kernel_cache_entries(), c_cache_entries()
    print(json.dumps({"cache_dir": str(cache_dir()), "kernels": entries, "c_libraries": libraries,
                      "total_bytes": sum(e["bytes"] for e in entries + libraries)}, indent=2))
    return 0
