"""The C target beside the numba engine, in one run (part of ``idmpc bench mpc``).

Per task: the exported step timed by its own C harness (each step by the monotonic
clock; median, p95, max; and the whole closed loop per sample, plant simulation
included), built for this machine (``-march=native``, as the ``c`` engine's library is and
as numba compiles for its host: the targets are judged on it) and with the exported
Makefile's portable defaults (``c_portable``), against the numba engine's compiled
closed loop per sample (the same loop: step and a 20-substep RK4 of the plant, no Python
between samples) and its step from Python (``simulate_mpc``), and the ``c`` engine's closed
loop and step called from Python (the same C through ctypes), alternating run by run. And
the first use: exporting and compiling a plant's C library in a fresh process with an empty
cache, beside numba's cold compile of the same kernel.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from idmpc.nmpc.ctarget.build import c_compiler, native_flags
from idmpc.nmpc.ctarget.library import bench_export, build_export, export_c
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.sim.nonlinear import simulate_mpc
from idmpc.studies.mpc import build_controller

__all__ = ["C_TARGETS", "run_c_target"]

#: The issue's goals for the C step on this machine (medians and p95 in µs; build in s).
C_TARGETS = {"pendulum-swingup_median_us": 10.0, "pendulum-swingup_p95_us": 20.0, "arm-reach_median_us": 15.0,
             "build_s": 5.0}


def _task(name: str, repeats: int, folder: Path) -> dict:
    sc = load_mpc_scenario(name)
    x0 = np.asarray(sc.task.x0, float)
    K = round(sc.task.duration / sc.mpc.settings.Ts)
    plant, ker = build_controller(sc, "slmpc", "kernel")
    # the same export built twice: for this machine (-march=native, as the c engine is, and
    # as numba compiles for its host) and with the Makefile's portable defaults
    builds = {}
    for kind in ("native", "portable"):
        ex = export_c(plant, ker.settings, folder / kind / name, x0=x0, steps=K, source=f"scenario {name!r}")
        build_export(ex.folder, native=kind == "native")
        builds[kind] = ex.folder
    cc = build_controller(sc, "slmpc", "c")[1]        # the same C, called from Python
    runs = {kind: [] for kind in builds}
    numba_loop, numba_py, c_loop, c_py = [], [], [], []
    for _ in range(repeats):    # alternating, so machine noise hits all alike
        for kind, path in builds.items():
            runs[kind].append(bench_export(path, 1))
        numba_loop.append(ker.closed_loop(x0, K).step_seconds[0] * 1e6)
        c_loop.append(cc.closed_loop(x0, K).step_seconds[0] * 1e6)
        numba_py.append(np.median(simulate_mpc(plant, ker, x0, K).step_seconds) * 1e6)
        c_py.append(np.median(simulate_mpc(plant, cc, x0, K).step_seconds) * 1e6)
    keys = ("median_us", "p95_us", "max_us", "loop_us_per_sample")
    c, portable = ({key: float(np.median([r[key] for r in runs[kind]])) for key in keys}
                   for kind in ("native", "portable"))
    loop, py = float(np.median(numba_loop)), float(np.median(numba_py))
    return {"steps": K, "repeats": repeats, "c": c, "c_portable": portable,
            "c_build": " ".join(native_flags(c_compiler())) or "portable",
            "numba_closed_loop_us_per_sample": loop,
            "numba_step_from_python_us": py, "closed_loop_c_over_numba": c["loop_us_per_sample"] / loop,
            "c_engine_closed_loop_us_per_sample": float(np.median(c_loop)),
            "c_engine_step_from_python_us": float(np.median(c_py)),
            "bytes": int(sum(ex.files.values())), "workspace_bytes": ex.workspace_bytes}


def _first_use() -> dict:
    """Export + compile of the swing-up's C library, and numba's cold compile, each in a
    fresh process with an empty cache."""
    code_c = ("import time, tempfile; t0 = time.perf_counter(); "
              "from idmpc.scenario.kinds import load_mpc_scenario; from idmpc.studies.export import "
              "export_scenario; t1 = time.perf_counter(); d = tempfile.mkdtemp(); "
              "export_scenario(load_mpc_scenario('pendulum-swingup'), d + '/x'); "
              "import json; print(json.dumps({'export_and_build_s': time.perf_counter() - t1, "
              "'import_s': t1 - t0}))")
    code_n = ("import time; from idmpc.scenario.kinds import load_mpc_scenario; "
              "from idmpc.studies.mpc import build_controller; t1 = time.perf_counter(); "
              "build_controller(load_mpc_scenario('pendulum-swingup'), 'slmpc', 'kernel'); "
              "import json; print(json.dumps({'numba_cold_compile_s': time.perf_counter() - t1}))")
    out = {}
    for code in (code_c, code_n):
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "IDMPC_CACHE_DIR": d},
                               capture_output=True, text=True, check=False)
        if r.returncode != 0:
            return {"error": (r.stderr.strip().splitlines() or ["failed"])[-1]}
        out.update(json.loads(r.stdout.strip().splitlines()[-1]))
    return out


def run_c_target(repeats: int = 5, tasks=("pendulum-swingup", "pendulum-balance", "arm-reach")) -> dict:
    """The C target's benchmark (see the module docstring).

    Parameters
    ----------
    repeats : int
        Closed loops per engine per task.
    tasks : sequence of str
        Built-in MPC scenarios.

    Returns
    -------
    dict
        JSON-ready: per task the C and numba figures, the first use, the targets and whether
        they are met; ``{"skipped": reason}`` without a C compiler.
    """
    if c_compiler() is None:
        return {"skipped": "no C compiler"}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        per = {name: _task(name, repeats, Path(d)) for name in tasks}
    first = _first_use()
    sw, ar = per.get("pendulum-swingup"), per.get("arm-reach")
    met = {"build_s": first.get("export_and_build_s", np.inf) <= C_TARGETS["build_s"]}
    if sw:
        met["pendulum-swingup_median_us"] = sw["c"]["median_us"] <= C_TARGETS["pendulum-swingup_median_us"]
        met["pendulum-swingup_p95_us"] = sw["c"]["p95_us"] <= C_TARGETS["pendulum-swingup_p95_us"]
    if ar:
        met["arm-reach_median_us"] = ar["c"]["median_us"] <= C_TARGETS["arm-reach_median_us"]
    return {"tasks": per, "first_use": first, "targets": C_TARGETS, "meets_targets": met,
            "seconds": time.perf_counter() - t0}
