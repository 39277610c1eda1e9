"""The compiled kernels on disk: the buffers' layout shared by Python and the generated step,
the kernel's source for a plant (its generated dynamics and Jacobians, the solvers and the
step variants), and the cache that compiles it once per plant, RK4 substeps and problem size
(``$IDMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/idmpc``, else ``~/.cache/idmpc``)."""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from idmpc.nmpc.codegen import plant_module_source
from idmpc.nmpc.render import kernel_source
from idmpc.qp.ipm import IPM_WORKSPACE
from idmpc.qp.riccati import WORKSPACE, shape_of

__all__ = ["IPM_LAYOUT", "STEP_LAYOUT", "TERMINAL_LAYOUT", "buffer_views", "cache_dir", "clear_kernel_cache",
           "compile_progress", "compiled_module", "kernel_cache_entries", "load_kernel", "terminal_work_size"]


def cache_dir() -> Path:
    """Where generated kernels and numba's machine code are kept."""
    if os.environ.get("IDMPC_CACHE_DIR"):
        return Path(os.environ["IDMPC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "idmpc"


# Every array of the compiled step, as views of two flat buffers (float "f", int64 "i"):
# (name, dtype, shape in T, n (plant states), nx (augmented), m, ny (plant outputs)).
# The kernel's unpacking is generated from it and Python fills the same views; the
# solver's workspace (riccati.WORKSPACE) follows as ws_*.
STEP_LAYOUT = (
    ("Qx", "f", ("n", "n")), ("Ru", "f", ("m", "m")), ("wd2", "f", ("m",)),  # Q, R, rate weight
    ("Sx", "f", ("n", "m")),                                           # cross weight S
    ("qdiag", "i", ("2",)),                              # [0] 1: Q is diagonal, [1] 1: S ≠ 0
    ("PT", "f", ("n", "n")), ("target", "f", ("n",)),                   # terminal weight, target
    ("wy2", "f", ("ny",)), ("yref", "f", ("T + 1", "ny")),               # output cost
    ("ulo", "f", ("m",)), ("uhi", "f", ("m",)),
    ("A", "f", ("T", "nx", "nx")), ("B", "f", ("T", "nx", "m")), ("c", "f", ("T", "nx")),
    ("Q", "f", ("T + 1", "nx", "nx")), ("M", "f", ("T", "nx", "m")), ("R", "f", ("T", "m", "m")),
    ("q", "f", ("T + 1", "nx")), ("r", "f", ("T", "m")),
    ("lo", "f", ("T", "m")), ("hi", "f", ("T", "m")), ("dlo", "f", ("m",)), ("dhi", "f", ("m",)),
    ("x0a", "f", ("nx",)), ("xs", "f", ("T + 1", "nx")), ("us", "f", ("T", "m")),
    ("Y", "f", ("ny",)), ("J", "f", ("ny", "n")), ("D", "f", ("ny", "m")),  # output map scratch
    ("wrap", "i", ("n",)),                                             # 1: an angle (mod 2π)
    ("xlo", "f", ("n",)), ("xhi", "f", ("n",)), ("wpen", "f", ("n",)),   # soft state bounds
    ("region", "i", ("T + 1", "n")), ("Qd0", "f", ("T + 1", "n")), ("q0", "f", ("T + 1", "n")),
    ("ut", "f", ("T", "m")), ("xt", "f", ("T + 1", "nx")),
    ("sx", "f", ("n",)), ("su", "f", ("m",)), ("trust", "f", ("1",)),   # SQP trust region
    ("sqp", "i", ("1",)),                                              # SQP iterations
    ("par", "f", ("npar",)),                                           # plant parameters
)

# The interior point's own arrays, after the active set's workspace in the buffers so that
# the active-set steps do not cut views of them (each view costs tens of ns per step):
# the constraint rows lg ≤ Gx x + Gu u ≤ ug per stage (idmpc.qp.ipm), soft (1) or hard
# (0), soft_fb: the rows softened when the hard ones admit no point; then its workspace.
IPM_LAYOUT = (
    ("Gx", "f", ("T + 1", "nc", "nx")), ("Gu", "f", ("T + 1", "nc", "m")),
    ("lg", "f", ("T + 1", "nc")), ("ug", "f", ("T + 1", "nc")),
    ("rho1", "f", ("T + 1", "nc")), ("rho2", "f", ("T + 1", "nc")),
    ("soft", "i", ("T + 1", "nc")), ("soft_fb", "i", ("T + 1", "nc")),
    ("ylo", "f", ("ny",)), ("yhi", "f", ("ny",)), ("yrows", "i", ("ny",)),   # output bounds' rows
    ("has_hard", "i", ("1",)), ("flags", "i", ("1",)),                   # flags[0]: softened
    ("ipm_iter", "i", ("1",)), ("ipm_tol", "f", ("1",)), ("ipm_warm", "f", ("1",)),
)


# The exact ZOH's scratch (idmpc.nmpc._zoh_template.lin_zoh's zw), last in the buffers: only
# the ZOH steps cut it.
ZOH_LAYOUT = (("zoh_F", "f", ("n",)), ("zoh_Jx", "f", ("n", "n")), ("zoh_Ju", "f", ("n", "m")),
              ("zoh_Z", "f", ("n + m + 1", "n + m + 1")), ("zoh_E", "f", ("n + m + 1", "n + m + 1")),
              ("zoh_W", "f", ("6", "n + m + 1", "n + m + 1")))


# The scratch of the "dare" terminal weight's entry (templates/terminal.py.tmpl), cut from an
# array of its own (the exported library's workspace holds it): the equilibrium input's
# normal equations, the model's discretization at the target, the doubling's matrices, and
# the exact ZOH's scratch (whose f and Jacobians the equilibrium input reads).
TERMINAL_LAYOUT = (
    ("tw_G", "f", ("m", "m")), ("tw_g", "f", ("m", "1")), ("tw_A", "f", ("n", "n")),
    ("tw_B", "f", ("n", "m")), ("tw_Rr", "f", ("m", "m")), ("tw_RX", "f", ("m", "2 * n")),
    ("tw_Ak", "f", ("n", "n")), ("tw_Gk", "f", ("n", "n")), ("tw_Hk", "f", ("n", "n")),
    ("tw_Wm", "f", ("n", "n")), ("tw_Xs", "f", ("n", "2 * n")), ("tw_T1", "f", ("n", "n")),
    *ZOH_LAYOUT,
)


def terminal_work_size(n: int, m: int) -> int:
    """Doubles of the terminal weight's scratch (:data:`TERMINAL_LAYOUT`) for n states and m inputs."""
    return sum(math.prod(shape_of(shape, n=n, m=m)) for _, _, shape in TERMINAL_LAYOUT)


def _layouts():
    """(the active set's layout, the interior point's, the ZOH steps'): each extends the one
    before, so the arrays they share sit at the same offsets."""
    active = STEP_LAYOUT + tuple((f"ws_{name}", kind, shape) for name, kind, shape in WORKSPACE)
    ipm = IPM_LAYOUT + tuple((f"iw_{name}", kind, shape) for name, kind, shape in IPM_WORKSPACE)
    return active, active + ipm, active + ipm + ZOH_LAYOUT


def _full_layout():
    return _layouts()[2]


def _workspaces():
    return (("ws", tuple(f"ws_{name}" for name, _, _ in WORKSPACE)),
            ("iw", tuple(f"iw_{name}" for name, _, _ in IPM_WORKSPACE)),
            ("zw", tuple(name for name, _, _ in ZOH_LAYOUT)))


def buffer_views(T: int, n: int, nx: int, m: int, ny: int, npar: int = 0, nc: int = 0):
    """(fb, ib, views by name) of the layout, as numpy arrays (for Python to fill)."""
    sizes = dict(T=T, n=n, nx=nx, m=m, ny=ny, npar=npar, nc=nc)
    shapes = [(name, kind, shape_of(shape, **sizes)) for name, kind, shape in _full_layout()]
    nf = sum(math.prod(sh) for _, kind, sh in shapes if kind == "f")
    ni = sum(math.prod(sh) for _, kind, sh in shapes if kind == "i")
    fb, ib = np.zeros(nf), np.zeros(ni, np.int64)
    views, off = {}, {"f": 0, "i": 0}
    for name, kind, sh in shapes:
        buf, o = (fb if kind == "f" else ib), off[kind]
        views[name] = buf[o:o + math.prod(sh)].reshape(sh)
        off[kind] = o + math.prod(sh)
    return fb, ib, views


def _kernel_source(nx: int, m: int) -> str:
    """The solvers, helpers and step variants of a module specialized to (nx, m)."""
    active, ipm, zoh = _layouts()
    ws, iw, zw = _workspaces()
    return kernel_source(nx, m, {"active_set": (active, (ws,)), "ipm": (ipm, (ws, iw)),
                                 ("active_set", "zoh"): (zoh, (ws, zw)), ("ipm", "zoh"): (zoh, (ws, iw, zw)),
                                 "terminal": (active, (ws,), TERMINAL_LAYOUT, (zw,))})


_MODULES: dict = {}


def _cache_files(module: Path) -> list[Path]:
    """A generated module and numba's machine code for it (kernels/__pycache__/<stem>.*)."""
    pyc = module.parent / "__pycache__"
    return [module] + (sorted(pyc.glob(module.stem + ".*")) if pyc.is_dir() else [])


def kernel_cache_entries() -> list[dict]:
    """The compiled kernels in :func:`cache_dir`: one entry per plant, RK4 substeps and
    size (file, plant, bytes with numba's machine code, last use as a POSIX time)."""
    d = cache_dir() / "kernels"
    out = []
    for module in sorted(d.glob("*.py")) if d.is_dir() else []:
        files = _cache_files(module)
        out.append({"file": str(module), "plant": module.stem.rsplit("_", 1)[0],
                    "bytes": int(sum(f.stat().st_size for f in files if f.exists())),
                    "last_used": module.stat().st_mtime})
    return out


def clear_kernel_cache(older_than_days: float | None = None) -> list[str]:
    """Remove compiled kernels (all, or those unused for ``older_than_days``); returns
    the removed modules. A kernel removed while a process uses it stays loaded there;
    the next process compiles it again (~17 s)."""
    now = time.time()
    removed = []
    for e in kernel_cache_entries():
        if older_than_days is not None and now - e["last_used"] < older_than_days * 86400.0:
            continue
        for f in _cache_files(Path(e["file"])):
            try:
                f.unlink()
            except FileNotFoundError:
                pass
        removed.append(e["file"])
    return removed


def load_kernel(plant, substeps: int, nx: int):
    """The compiled module of a plant (generated, written and imported once; cached)."""
    extra = _kernel_source(nx, plant.m)
    src, key = plant_module_source(plant, substeps, extra)
    if key in _MODULES:
        return _MODULES[key]
    src = src + extra
    d = cache_dir() / "kernels"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{plant.name}_{key}.py"
    if not path.exists() or path.read_text() != src:
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(src)
        os.replace(tmp, path)   # atomic: concurrent workers never import half a file
    else:
        try:                    # last use, for `idmpc cache --older-than`
            os.utime(path)
        except OSError:
            pass
    name = f"idmpc_kernel_{plant.name}_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _MODULES[key] = mod
    return mod


@contextlib.contextmanager
def compile_progress(what: str, compiling: bool, every: float = 10.0):
    """Progress of a first compile on stderr: a line as it starts, the elapsed time every
    ``every`` seconds while it runs (numba's compiler is Python, so a timer thread gets
    its turns), and the wall and CPU time it took at the end. Silent when ``compiling`` is
    false (the cache holds the code).

    Parameters
    ----------
    what : str
        What is compiled, for the lines ("the MPC kernel for plant 'cstr' (…)").
    compiling : bool
        Whether a compile happens (see :func:`compiled_module`).
    every : float
        Seconds between the progress lines.
    """
    if not compiling:
        yield
        return
    t0, c0 = time.perf_counter(), time.process_time()
    print(f"idmpc: compiling {what} once (typically 20–60 s); later runs load it from {cache_dir()}",
          file=sys.stderr, flush=True)
    done = threading.Event()

    def tick():
        while not done.wait(every):
            print(f"idmpc:   … still compiling ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
                  flush=True)

    timer = threading.Thread(target=tick, daemon=True)
    timer.start()
    try:
        yield
    finally:
        done.set()
        timer.join()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"idmpc: compiled {what} in {wall:.1f} s (CPU {cpu:.1f} s)", file=sys.stderr, flush=True)


def compiled_module(mod, entry: str) -> bool:
    """Whether numba's on-disk cache already holds ``entry`` of a generated module."""
    path = Path(getattr(mod, "__file__", "") or "")
    pyc = path.parent / "__pycache__"
    return pyc.is_dir() and any(pyc.glob(f"{path.stem}.{entry}-*.nbi"))
