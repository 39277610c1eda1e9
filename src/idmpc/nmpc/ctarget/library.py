"""``idmpc export c``: an MPC as a folder of dependency-free C for a target.

The folder (:func:`export_files`, a pure function of the plant, the settings and the
options: the same request gives byte-identical files) holds the translated kernel
(:mod:`idmpc.nmpc.ctarget.kernel_c`), an interface around it with the problem's data
(weights, bounds, target, parameters: the buffers the compiled engine's controller
fills, stored as runs of nonzero entries), an example loop, a timing harness, a Makefile,
a CMakeLists.txt and a README, rendered from ``templates/`` with :class:`string.Template`. The step
allocates nothing: the workspace is one struct of compile-time size.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc._version import __version__
from idmpc.errors import InputError, OutputPathError, UnsupportedError
from idmpc.nmpc.ctarget.build import c_compiler, compile_c, compile_objects, native_flags
from idmpc.nmpc.ctarget.c_types import c_literal
from idmpc.nmpc.ctarget.kernel_c import estimator_c_source, kernel_c_source
from idmpc.nmpc.ctarget.optional_parts import (
    delay_parts,
    lti_parts,
    reference_parts,
    reference_rows,
    render,
    terminal_parts,
)
from idmpc.nmpc.delay import input_delays
from idmpc.nmpc.kernel import KernelMPC
from idmpc.nmpc.kernel_cache import terminal_work_size
from idmpc.nmpc.records import PLAN_BOUND
from idmpc.nmpc.render import TERMINAL_ENTRIES

__all__ = ["BENCH_MAX_REPEATS", "CExport", "bench_export", "build_export", "export_c", "export_files"]

#: The most closed loops the exported timing harness runs in one call (its static buffer).
BENCH_MAX_REPEATS = 1000
_C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for
goto if inline int long register restrict return short signed sizeof static struct switch typedef union
unsigned void volatile while bool true false main""".split())


class _Buffers(KernelMPC):
    """The compiled engine's controller with its buffers filled and no step bound: what an
    export reads (no numba compile, no C compiler)."""

    @staticmethod
    def support(settings) -> str:     # (the export needs neither numba nor a compiler)
        return ""

    @staticmethod
    def _stage_weights(mod):
        return getattr(mod.stage_weights, "py_func", mod.stage_weights)

    def _bind_step(self, mod, entry: str):
        return None


def check_c_name(name: str, field: str = "name") -> str:
    """``name`` if it is a C identifier idmpc can prefix its functions with, else an
    InputError naming ``field``.

    Parameters
    ----------
    name : str
        The library's name.
    field : str
        The option's name in the message.

    Returns
    -------
    str
    """
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,40}", name) \
            or name in _C_KEYWORDS or name.startswith("idmpc_k"):
        raise InputError(f"{field} must be a C identifier (letters, digits, _; not a keyword; ≤ 41 "
                         f"characters), got {name!r}", field=field)
    return name


def _runs(buf: np.ndarray, gap: int = 4) -> list[tuple[int, int]]:
    """(offset, length) runs covering every nonzero entry (zeros shorter than ``gap`` kept
    inside a run)."""
    nz = np.flatnonzero(buf != 0)
    runs = []
    for i in nz.tolist():
        if runs and i - (runs[-1][0] + runs[-1][1]) < gap:
            runs[-1][1] = i - runs[-1][0] + 1
        else:
            runs.append([i, 1])
    return [tuple(r) for r in runs]


def _data(buf: np.ndarray, runs, literal) -> tuple[str, str]:
    table = ", ".join(f"{{{o}, {n}}}" for o, n in runs) or "{0, 0}"
    vals = [literal(v) for o, n in runs for v in buf[o:o + n].tolist()] or [literal(buf.dtype.type(0))]
    lines = [", ".join(vals[i:i + 6]) for i in range(0, len(vals), 6)]
    return table, ("\n    " + ",\n    ".join(lines) + "\n")


# the example's sample without an estimator: the MPC acts on the simulated state itself
_DIRECT_LOOP = "int status = {name}_step(&w, x, u, &info);"


# what differs between the two filters in the exported code
_ESTIMATORS = {
    "ekf_update": dict(est="ekf", what="an extended Kalman filter", jacobians=" with exact Jacobians",
                       cov_word="P", cov0="P0", cov0_name="P0", extra=False,
                       # (symmetrized, as the Python filter's prior)
                       copy="0.5 * (P[i * {N} + j] + P[j * {N} + i])"),
    "ukf_update": dict(est="ukf", what="a square-root unscented (cubature) Kalman filter", jacobians="",
                       cov_word="S, lower triangular, P = S Sᵀ",
                       cov0="S0, the prior's lower-triangular square root", cov0_name="S0", extra=True,
                       copy="j <= i ? P[i * {N} + j] : 0.0"),
}


def _estimator_files(est, plant, x0, common) -> tuple[dict, dict]:
    """The filter's files and the pieces it adds to the header, the interface and the example
    (empty without one)."""
    if est is None:
        return {}, {}
    if not hasattr(est, "compiled_arguments"):
        raise UnsupportedError("export c: the estimator must be idmpc's EKF or UKF, got "
                               f"{type(est).__name__}", field="estimator")
    name, NAME = common["name"], common["NAME"]
    try:        # (a filter that runs in Python says why: CVODES, an output map, no numba)
        e = est.compiled_arguments()
    except UnsupportedError as exc:
        raise UnsupportedError(f"export c: {exc}; the C target exports the compiled filters (kind = "
                               "\"ekf\" or \"ukf\", integrator = \"rk4\" or the EKF's \"zoh\", measured "
                               "states)",
                               field="estimator") from None
    kind = _ESTIMATORS[e["entry"]]
    EST = kind["est"].upper()
    header, body = estimator_c_source(e["module"], e["entry"])
    header, body = header.replace("idmpc_", f"{name}_"), body.replace("idmpc_", f"{name}_")
    ne, ny, n = est.plant.n, e["idx"].size, plant.n
    prior = est.initial_state(x0)
    cov0 = prior.S if kind["extra"] else prior.P
    lit = lambda vals: ", ".join(c_literal(float(v)) for v in vals)  # noqa: E731
    dist = (f"The last {NAME}_{EST}_N − {NAME}_N estimated states are the input disturbance: apply u − d̂ "
            "(clipped to the input bounds), as the example does." if ne > n else "No disturbance states.")
    off = e["offsets"]
    values = dict(common, ne=ne, ny=ny, ekf_nf=e["fb"].size, npar=e["npar"], est=kind["est"], EST=EST,
                  what=kind["what"], jacobians=kind["jacobians"], cov_word=kind["cov_word"],
                  prediction=("the exact ZOH of the plant linearized at the estimate"
                              if getattr(est, "integrator", "rk4") == "zoh" else "the plant's RK4 map"),
                  cov0=kind["cov0"], cov0_name=kind["cov0_name"], entry=e["entry"],
                  extra_args=f", {e['substeps']}" if kind["extra"] else "",
                  cov_copy=kind["copy"].format(N=f"{NAME}_{EST}_N"),
                  measured_names=", ".join(est.plant.states[i] for i in e["idx"]),
                  disturbance_note=dist, ekf_data="\n    " + lit(e["fb"]) + "\n",
                  ekf_idx=", ".join(str(int(i)) for i in e["idx"]), ekf_x0=lit(prior.x),
                  ekf_P0=lit(np.asarray(cov0).ravel()),
                  ekf_scale=lit(np.asarray(est.plant.x_scale, float)), off_x=off["x"], off_P=off["P"],
                  off_xo=off["xo"], off_Po=off["Po"], plan_bound=c_literal(PLAN_BOUND))
    lo, hi = (np.asarray(b, float) for b in plant.u_bounds)
    est_name = kind["est"]
    loop = (f"double y[{NAME}_NY], xhat[{NAME}_{EST}_N], ua[{NAME}_M];\n"
            f"        for (i = 0; i < {NAME}_NY; i++) y[i] = x[est_measured[i]];\n"
            f"        if ({name}_{est_name}_update(&e, u_applied, y, xhat) != 0) {{\n"
            f"            fprintf(stderr, \"sample %d: the estimator lost the plant\\n\", k);\n"
            "            return 1;\n        }\n"
            f"        int status = {name}_step(&w, xhat, u, &info);\n"
            f"        for (i = 0; i < {NAME}_M; i++) {{\n"
            f"            ua[i] = {NAME}_{EST}_N > {NAME}_N ? u[i] - xhat[{NAME}_N + i] : u[i];\n"
            "            ua[i] = ua[i] < u_lo[i] ? u_lo[i] : (ua[i] > u_hi[i] ? u_hi[i] : ua[i]);\n"
            "            u_applied[i] = ua[i];\n        }")
    setup = (f"    static {name}_{est_name}_workspace e;\n"
             f"    static const int64_t est_measured[{NAME}_NY] = {{{values['ekf_idx']}}};\n"
             f"    static const double u_lo[{NAME}_M] = {{{lit(lo)}}}, u_hi[{NAME}_M] = {{{lit(hi)}}};\n"
             f"    double u_applied[{NAME}_M] = {{{common['u0']}}};\n"
             f"    {name}_{est_name}_init(&e);\n")
    guard = f"{NAME}_{EST}_KERNEL_H"
    files = {f"{name}_{est_name}_kernel.h": f"#ifndef {guard}\n#define {guard}\n\n{header}\n#endif\n",
             f"{name}_{est_name}_kernel.c": f'#include "{name}_{est_name}_kernel.h"\n\n{body}'}
    return files, {"declarations": render("estimator_header.h.tmpl", **values),
                   "api": render("estimator_api.c.tmpl", **values), "loop": loop, "setup": setup,
                   "est": est_name}


def _check_request(plant, settings, x0, u_prev, steps, substeps, estimator):
    """(x0, u_prev) as arrays, after every option of an export is checked."""
    if any(settings.delay) and estimator is not None:
        raise UnsupportedError(f"export c: an estimator with input delays (mpc.delay = "
                               f"{list(settings.delay)}) is not exported: its update must be given the input "
                               "acting now, not the one sent; export without the estimator (--no-estimator)",
                               field="estimator")
    n, m = plant.n, plant.m
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(-1)
    u0 = np.zeros(m) if u_prev is None else np.asarray(u_prev, float).reshape(-1)
    if x0.size != n or not np.all(np.isfinite(x0)):
        raise InputError(f"x0 must be {n} finite numbers, got {x0.tolist()}", field="x0")
    if u0.size != m or not np.all(np.isfinite(u0)):
        raise InputError(f"u_prev must be {m} finite numbers, got {u0.tolist()}", field="u_prev")
    for fname, v in (("steps", steps), ("substeps", substeps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"{fname} must be a positive integer, got {v!r}", field=fname)
    return x0, u0


def _identifier(s: str) -> str:
    return re.sub(r"\W", "_", s)


def export_files(plant, settings, *, name: str = "idmpc_mpc", x0=None, u_prev=None, steps: int = 100,
                 substeps: int = 20, source: str = "", estimator=None, **engine_options) -> dict[str, str]:
    """The exported folder's files (file name → text) for an MPC.

    Parameters
    ----------
    plant : Plant
        The controller's model (and the example's simulated plant).
    settings : NMPCSettings
        The MPC's settings (every setting of the compiled engine: RK4 or exact ZOH,
        either solver, output references over time, input delays, the LTI check).
    name : str
        The library's name: its files and every external symbol start with it.
    x0, u_prev : array_like, optional
        The example's and the harness's initial state and previous input (default zero).
    steps : int
        The example's and the harness's closed-loop samples.
    substeps : int
        RK4 steps per sample of the example's plant simulation.
    source : str
        Where the MPC came from (for the README), e.g. the scenario's name.
    estimator : ExtendedKalmanFilter, optional
        An EKF to export beside the MPC (its compiled update, translated; the example
        loop then runs from the measured states through it).
    **engine_options
        ``max_iter``, ``pdas_passes``, ``ipm_iter``, ``ipm_tol``, ``ipm_warm`` of the
        compiled engine (:class:`~idmpc.nmpc.kernel.KernelMPC`).

    Returns
    -------
    dict
        File name → its text.
    """
    return _exported(plant, settings, name=name, x0=x0, u_prev=u_prev, steps=steps, substeps=substeps,
                     source=source, estimator=estimator, **engine_options)[0]


def _exported(plant, settings, *, name: str = "idmpc_mpc", x0=None, u_prev=None, steps: int = 100,
              substeps: int = 20, source: str = "", estimator=None, **engine_options) -> tuple[dict, int]:
    """(files, sizeof the workspace struct) of :func:`export_files`."""
    name = check_c_name(name)
    x0, u0 = _check_request(plant, settings, x0, u_prev, steps, substeps, estimator)
    # (the plan's engine has no delay: the prediction around it is the delay's C, delay_parts)
    ctrl = _Buffers(plant, dataclasses.replace(settings, delay=0), **engine_options)
    a = ctrl.step_arguments()
    # a "dare" terminal weight depends on the model: the library recomputes it where the model changes
    dare = isinstance(settings.terminal, str) and settings.terminal == "dare"
    terminal = dict((d, e) for e, d in TERMINAL_ENTRIES)[settings.discretization] if dare else ""
    kc = kernel_c_source(ctrl.source_path, entries=(a["entry"],), lti_check=settings.lti_checked,
                         terminal=terminal).renamed(name)
    fb, ib, off, T = a["fb"], a["ib"], a["offsets"], ctrl.T
    n, m, NAME = plant.n, plant.m, name.upper()
    ref_rows = reference_rows(settings, T, steps)
    if ref_rows is not None:    # the exported problem starts with the reference from t = 0
        fb[off["yref"]:off["yref"] + ref_rows[:T + 1].size] = ref_rows[:T + 1].ravel()
    fb_table, fb_data = _data(fb, _runs(fb), c_literal)
    ib_table, ib_data = _data(ib, _runs(ib), lambda x: c_literal(int(x)))
    # the workspace's size, as C lays it out (8-byte members, then an int padded to 8)
    # (and the inputs in flight of input delays)
    ws_bytes = 8 * (fb.size + ib.size + 2 * (T + 1) * n + 2 * T * m + 4 * T * m + m + 1) + 8
    ws_bytes += 8 * max(input_delays(settings, m)) * m
    ws_bytes += 8 * (n + m + terminal_work_size(n, m)) if dare else 0
    ipm = ctrl.solver == "ipm"
    solver = ("a Riccati interior point (hard and soft state, output, general and terminal rows)" if ipm
              else "a Riccati active set on the input and rate bounds"
              + (" with a quadratic state-bound penalty" if settings.x_bounds is not None else ""))
    par_lines = "\n".join(f"#define {NAME}_PAR_{_identifier(p)} {i}   /* {plant.parameters[p]!r} exported */"
                          for i, p in enumerate(kc.parameters))
    common = dict(name=name, NAME=NAME, n=n, m=m, T=T, npar=kc.n_params, nf=fb.size, ni=ib.size,
                  Ts=c_literal(float(settings.Ts)), plant=plant.name, version=__version__,
                  workspace_bytes=ws_bytes, solver=solver, steps=int(steps), substeps=int(substeps),
                  x0=", ".join(c_literal(float(v)) for v in x0),
                  u0=", ".join(c_literal(float(v)) for v in u0))
    ekf_files, ekf = _estimator_files(estimator, plant, x0, common)
    ref = reference_parts(ref_rows, off, T, common)
    dl = delay_parts(settings, m, "u_applied" if ekf else "u", common)
    dl.update(lti_parts(settings, plant, common))
    dl.update(terminal_parts(kc.terminal, common))
    files = {
        f"{name}.h": render("header.h.tmpl", guard=f"{NAME}_H", parameter_lines=par_lines,
                             ekf_declarations=ekf.get("declarations", ""),
                             reference_declarations=ref["declarations"], **dl, **common),
        f"{name}_kernel.h": f"#ifndef {NAME}_KERNEL_H\n#define {NAME}_KERNEL_H\n\n{kc.header}\n#endif\n",
        f"{name}_kernel.c": f'#include "{name}_kernel.h"\n\n{kc.body}',
        f"{name}.c": render("api.c.tmpl", entry=a["entry"], ret_type=kc.ret_type, fb_runs=fb_table,
                             fb_data=fb_data, ib_runs=ib_table, ib_data=ib_data, par_offset=off["par"],
                             target_offset=off["target"], flags_offset=off["flags"] if ipm else -1,
                             nc=a["nc"], lti="true" if a["lti"] else "false", max_iter=a["max_iter"],
                             pdas_passes=a["pdas_passes"], **dl, **common)
        + dl["delay_api"] + ref["api"] + ekf.get("api", ""),
        **ekf_files,
        "main.c": render("main.c.tmpl", ekf_loop=ekf.get("loop", _DIRECT_LOOP.format(name=name)),
                          ekf_setup=ekf.get("setup", ""), applied="u_applied" if ekf else "u",
                          x_names="".join(f",{_identifier(s)}" for s in plant.states),
                          u_names="".join(f",{_identifier(s)}" for s in plant.inputs),
                          reference_table=ref["table"], reference_update=ref["update"], **dl, **common),
        "bench.c": render("bench.c.tmpl", est=ekf.get("est", "ekf"), EST=ekf.get("est", "ekf").upper(),
                           max_repeats=BENCH_MAX_REPEATS, reference_table=ref["table"],
                           reference_update=ref["update"], **dl, **common),
        "Makefile": render("Makefile.tmpl", ekf_object=f" {name}_{ekf['est']}_kernel.o" if ekf else "",
                            **common),
        "CMakeLists.txt": render("CMakeLists.txt.tmpl",
                                  ekf_source=f" {name}_{ekf['est']}_kernel.c" if ekf else "", **common),
        "README.md": render("README.md.tmpl", source=source or f"plant {plant.name!r}",
                             state_names=", ".join(plant.states), input_names=", ".join(plant.inputs),
                             linearization=settings.linearization, model_substeps=settings.substeps,
                             parameter_names=", ".join(f"{p} = {plant.parameters[p]!r}"
                                                       for p in kc.parameters) or "none",
                             reference_note=ref["note"], **dl, **common),
    }
    return files, ws_bytes


@dataclass(frozen=True)
class CExport:
    """An exported C folder.

    Parameters
    ----------
    folder : Path
        Where it is.
    name : str
        The library's name.
    files : dict
        File name → bytes.
    workspace_bytes : int
        sizeof the workspace struct.
    bench : dict
        The harness's JSON when it was built and run (else empty).
    """

    folder: Path
    name: str
    files: dict
    workspace_bytes: int
    bench: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain data for result.json."""
        return {"folder": str(self.folder), "name": self.name, "files": dict(self.files),
                "bytes": int(sum(self.files.values())), "workspace_bytes": self.workspace_bytes,
                "bench": dict(self.bench)}


def _write_folder(folder: Path, files: dict, force: bool) -> None:
    """All files at once: written into a sibling temporary folder, then renamed."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(f"--out {folder} is a file; give a folder", field="out")
    if folder.exists() and any(folder.iterdir()) and not force:
        raise OutputPathError(f"--out {folder} exists and is not empty; give another folder or --force",
                              field="out")
    parent = folder.parent if str(folder.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=parent))
    except OSError as exc:
        raise OutputPathError(f"--out {folder}: cannot write there ({exc.strerror or exc})",
                              field="out") from exc
    try:
        for fname, text in files.items():
            (tmp / fname).write_text(text)
        os.chmod(tmp, 0o755)
        old = None
        if folder.exists():
            old = parent / f".{folder.name}.old{os.getpid()}"
            os.replace(folder, old)
        os.replace(tmp, folder)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputPathError(f"--out {folder}: cannot write there ({exc.strerror or exc})",
                              field="out") from exc


def export_c(plant, settings, folder, *, force: bool = False, **options) -> CExport:
    """Write an MPC as a folder of C (:func:`export_files`), atomically.

    Parameters
    ----------
    plant : Plant
        The controller's model.
    settings : NMPCSettings
        The MPC's settings.
    folder : str or Path
        The folder to write (refused when it exists and is not empty, unless ``force``).
    force : bool
        Replace an existing folder.
    **options
        As for :func:`export_files`.

    Returns
    -------
    CExport
    """
    files, ws = _exported(plant, settings, **options)
    folder = Path(folder)
    _write_folder(folder, files, force)
    return CExport(folder=folder, name=options.get("name", "idmpc_mpc"),
                   files={f: len(t.encode()) for f, t in files.items()}, workspace_bytes=ws)


def build_export(folder, name: str = "idmpc_mpc", flags=(), *, native: bool = False) -> dict:
    """Compile an exported folder's example and harness with the system compiler (the
    Makefile's flags, without make).

    Parameters
    ----------
    folder : Path
        The exported folder.
    name : str
        The library's name.
    flags : sequence of str
        Extra flags (e.g. ``-fsanitize=address,undefined``).
    native : bool
        For this machine's own vector instructions (``make ARCH=-march=native``): a build
        that runs where it is compiled, with the same results.

    Returns
    -------
    dict
        ``{"main": path, "bench": path}``.
    """
    folder = Path(folder)
    sources = [folder / f"{name}.c", folder / f"{name}_kernel.c"]
    sources += [folder / f"{name}_{est}_kernel.c" for est in ("ekf", "ukf")
                if (folder / f"{name}_{est}_kernel.c").exists()]
    if native:
        flags = (*flags, *native_flags(c_compiler()))
    # every translation unit at once (the compiler's processes in parallel), then two links
    objects = compile_objects([*sources, folder / "main.c", folder / "bench.c"], flags)
    library, programs = objects[:-2], dict(zip(("main", "bench"), objects[-2:], strict=True))
    return {exe: compile_c([obj, *library], folder / exe, flags) for exe, obj in programs.items()}


def bench_export(folder, repeats: int = 5) -> dict:
    """Run an exported folder's built harness; its JSON.

    Parameters
    ----------
    folder : Path
        The exported folder (after :func:`build_export`).
    repeats : int
        Closed loops timed (1 … :data:`BENCH_MAX_REPEATS`).

    Returns
    -------
    dict
    """
    if isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer)) or not (
            1 <= repeats <= BENCH_MAX_REPEATS):
        raise InputError(f"bench: repeats must be 1 … {BENCH_MAX_REPEATS} closed loops, got {repeats!r}",
                         field="bench")
    proc = subprocess.run([str(Path(folder) / "bench"), str(int(repeats))], capture_output=True, text=True)
    if proc.returncode != 0:
        raise UnsupportedError(f"the exported harness failed: {proc.stderr.strip()}", field="bench")
    out = json.loads(proc.stdout)
    if not all(math.isfinite(out[k]) for k in ("median_us", "p95_us", "max_us")):
        raise UnsupportedError("the exported harness gave non-finite times", field="bench")
    return out
