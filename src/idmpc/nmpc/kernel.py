"""The compiled MPC engine: one numba call per sample (THEORY §8; the fast path).

Per sample, :func:`mpc_step` (in :mod:`idmpc.nmpc._step_template`, compiled per plant)
shifts the previous plan, linearizes the RK4 map along it with exact derivatives
generated from the plant's one definition (:mod:`idmpc.nmpc.codegen`), builds the LQ
problem and solves it with the Riccati active-set solver of :mod:`idmpc.qp.riccati`.
:class:`KernelMPC` has the interface of :class:`~idmpc.nmpc.SLMPC`
(``initial_state``, ``step``, ``stats``, ``settings``) and the same cost, so the two
engines are interchangeable; :func:`make_controller` picks one.

What the fast path covers: input bounds, input-rate bounds (the state is augmented by
the previous input), rate weights, Gauss–Newton output costs with time-varying
references, wrapped angles, the DARE/stage/no terminal cost, trajectory and LTI
linearization, RK4 discretization, one QP per sample. Soft state bounds, the ZOH
discretization and SQP iterations run on the OSQP engine (``engine="auto"`` chooses it
and says why).

Compiled code is cached on disk (``$IDMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/idmpc``,
else ``~/.cache/idmpc``), one module per plant, RK4 substeps and problem size (the sample
time is an argument).
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from idmpc._jit import numba_available, numba_reason
from idmpc.errors import DimensionError, NotFiniteError
from idmpc.nmpc.slmpc import SLMPCState, StepRecord, check_sizes, terminal_weight

__all__ = ["KernelMPC", "KernelUnsupported", "kernel_support", "make_controller"]

_STATUS = {0: "solved", 1: "capped", 2: "infeasible", 3: "failed"}


class KernelUnsupported(ValueError):
    """The settings need a feature the compiled engine does not have."""


def kernel_support(settings) -> str:
    """'' when the compiled engine can run these settings, else the reason it cannot."""
    s = settings
    if s.x_bounds is not None:
        return "soft state bounds (x_bounds) run on the OSQP engine"
    if s.discretization != "rk4":
        return f"discretization {s.discretization!r} runs on the OSQP engine (the kernel uses RK4)"
    if s.iterations != 1:
        return "SQP iterations > 1 run on the OSQP engine"
    if not numba_available():
        return f"numba is not available ({numba_reason()})"
    return ""


def cache_dir() -> Path:
    """Where generated kernels and numba's machine code are kept."""
    if os.environ.get("IDMPC_CACHE_DIR"):
        return Path(os.environ["IDMPC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "idmpc"


def _kernel_source(nx: int, m: int) -> str:
    """The solver and the step, specialized to (nx, m): the sizes become constants."""
    here = Path(__file__).parent
    text = (here / "_step_template.py").read_text()
    marker = "# --- kernel ---\n"
    step = text[text.index(marker) + len(marker):]
    step = "\n".join(line for line in step.splitlines() if not line.startswith("from idmpc.qp.riccati"))
    solver = (here.parent / "qp" / "riccati.py").read_text()
    solver = solver.replace("from __future__ import annotations\n", "")
    # the compile options live in idmpc._jit: part of the source, so part of the cache key
    jit = (here.parent / "_jit.py").read_text()
    solver = "\n".join("# " + line for line in jit.splitlines()) + "\n" + solver
    dims = (f"\n\nNX = {nx}\nNU = {m}\n\n\n@njit\ndef _dims(B):  # noqa: F811\n"
            "    return B.shape[0], NX, NU\n")
    return f"\n\n# ---- idmpc.qp.riccati (specialized)\n{solver}{dims}\n\n# ---- step\n{step}\n"


_MODULES: dict = {}


def load_kernel(plant, substeps: int, nx: int):
    """The compiled module of a plant (generated, written and imported once; cached)."""
    from idmpc.nmpc.codegen import plant_module_source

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
    name = f"idmpc_kernel_{plant.name}_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _MODULES[key] = mod
    return mod


class KernelMPC:
    """Successive-linearization MPC on the compiled engine (same interface as SLMPC).

    Parameters
    ----------
    plant : Plant
    settings : NMPCSettings
        As for :class:`~idmpc.nmpc.SLMPC`; ``eps`` and ``osqp`` are not used (the
        active-set solver is exact up to rounding).
    max_iter : int
        Cap on the equality-constrained solves per sample; at the cap the best feasible
        point found is used and the record says ``"capped"``.
    pdas_passes : int
        Primal-dual active-set passes before the (finite) primal active-set phase.
    """

    engine = "kernel"

    def __init__(self, plant, settings, *, max_iter: int = 200, pdas_passes: int = 6):
        why = kernel_support(settings)
        if why:
            raise KernelUnsupported(why)
        s = settings
        n, m, T = plant.n, plant.m, int(s.horizon)
        check_sizes(plant, s)
        self.plant, self.settings, self.n, self.m, self.T = plant, s, n, m, T
        t0 = time.perf_counter()
        wd = np.zeros(m) if s.rate_weight is None else np.asarray(s.rate_weight, float).reshape(-1)
        du = None if s.du_bounds is None else np.asarray(s.du_bounds, float).reshape(-1)
        aug = bool(np.any(wd != 0)) or du is not None
        nx = n + m if aug else n
        self._mod = load_kernel(plant, s.substeps, nx)
        self.max_iter, self.pdas_passes = int(max_iter), int(pdas_passes)
        self.ulo, self.uhi = (np.ascontiguousarray(b, dtype=float) for b in plant.u_bounds)
        self._wx2, self._wu2, self._wd2 = s.state_weight**2, s.input_weight**2, wd**2
        self.P_T = terminal_weight(plant, s)
        self._target = np.ascontiguousarray(s.target, dtype=float)
        wrap = np.zeros(n, dtype=np.bool_)
        wrap[list(s.wrap)] = True
        self._wrapmask = wrap
        ny = 0
        if s.output_weight is not None:
            ny = int(self._mod.N_OUTPUTS)
            self._wy2 = np.asarray(s.output_weight, float).reshape(-1) ** 2
            if self._wy2.size != ny:
                raise DimensionError(f"output_weight must have {ny} entries for plant {plant.name!r}")
        else:
            self._wy2 = np.zeros(0)
        self._yref = np.zeros((T + 1, ny))
        self._ref_vectorized = None
        f = np.zeros
        self._A, self._B, self._c = f((T, nx, nx)), f((T, nx, m)), f((T, nx))
        if aug:   # the previous-input block of the augmented dynamics: u_{k} carried on
            self._B[:, n:, :] = np.eye(m)
        self._Q, self._M, self._R = f((T + 1, nx, nx)), f((T, nx, m)), f((T, m, m))
        self._q, self._r = f((T + 1, nx)), f((T, m))
        self._mod.stage_weights(self._Q, self._M, self._R, self._wx2, self._wu2, self._wd2, self.P_T, n)
        self._lo, self._hi = np.tile(self.ulo, (T, 1)), np.tile(self.uhi, (T, 1))
        self._dlo = np.full(m, -np.inf) if du is None else -du
        self._dhi = np.full(m, np.inf) if du is None else du.copy()
        self._x0a, self._xs, self._us = f(nx), f((T + 1, nx)), f((T, m))
        from idmpc.qp.riccati import lq_workspace

        self._ws = lq_workspace(T, nx, m)
        self._lbuf = (f(n), f((n, n)), f((n, m)), f(ny), f((ny, n)))
        self._lti = s.linearization == "lti"
        self.stats = {"steps": 0, "qp_failures": 0, "fallbacks": 0, "capped": 0}
        # compile (or load from the cache) now, not on the first sample
        self._call(np.zeros(n), np.zeros(m), True, *self._blank())
        self.load_seconds = time.perf_counter() - t0

    def _blank(self):
        T, n, m = self.T, self.n, self.m
        return (np.zeros((T + 1, n)), np.zeros((T, m)), np.zeros((T, m), np.int64),
                np.zeros((T, m), np.int64))

    def _call(self, x, u_prev, first, xo, uo, wbo, wro):
        T, n, m = self.T, self.n, self.m
        xp, up = np.empty((T + 1, n)), np.empty((T, m))
        wb, wr = np.empty((T, m), np.int64), np.empty((T, m), np.int64)
        st, it = self._mod.mpc_step(
            x, u_prev, first, xo, uo, wbo, wro, xp, up, wb, wr, self._wx2, self._wu2, self._wd2,
            self.P_T, self._target, self._wrapmask, self._wy2, self._yref, self.ulo, self.uhi, self._lti,
            float(self.settings.Ts),
            self._A, self._B, self._c, self._Q, self._M, self._R, self._q, self._r, self._lo, self._hi,
            self._dlo, self._dhi, self._x0a, self._xs, self._us, self._ws, self._lbuf, self.max_iter,
            self.pdas_passes)
        return st, it, xp, up, wb, wr

    def _fill_reference(self, k: int) -> None:
        """y_ref over the horizon: one vectorized call when the reference accepts times as
        an array (T+1 Python calls otherwise, ~1 µs each)."""
        s = self.settings
        t = (k + np.arange(self.T + 1)) * s.Ts
        if self._ref_vectorized is not False:
            try:
                Y = np.asarray(s.output_reference(t), dtype=float)
                if Y.shape == self._yref.shape:
                    self._yref[:] = Y
                    self._ref_vectorized = True
                    return
            except Exception:  # a scalar-only reference function
                pass
            self._ref_vectorized = False
        for j in range(self.T + 1):
            self._yref[j] = s.output_reference(t[j])

    def initial_state(self, x0, u_prev=None) -> SLMPCState:
        """Start: hold x₀ and u_{−1} over the horizon."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n or not np.all(np.isfinite(x0)):
            raise NotFiniteError(f"x0 must be {self.n} finite numbers, got {x0}")
        up = np.zeros(self.m) if u_prev is None else np.asarray(u_prev, float).reshape(-1)
        T, m = self.T, self.m
        return SLMPCState(np.tile(x0, (T + 1, 1)), np.tile(up, (T, 1)), up,
                          working_set=(np.zeros((T, m), np.int64), np.zeros((T, m), np.int64)))

    def step(self, state: SLMPCState, x) -> tuple[np.ndarray, SLMPCState, StepRecord]:
        """u_t for the measured state x; returns (u, next state, record)."""
        t0 = time.perf_counter()
        x = np.ascontiguousarray(x, dtype=float).reshape(-1)
        if x.size != self.n or not math.isfinite(float(x.sum())):   # NaN and ±inf propagate
            raise NotFiniteError(f"the measured state must be {self.n} finite numbers, got {x}")
        s = self.settings
        if self._wy2.size and s.output_reference is not None:
            self._fill_reference(state.k)
        wb, wr = state.working_set if state.working_set is not None else self._blank()[2:]
        t1 = time.perf_counter()
        st, it, xp, up, wb, wr = self._call(x, state.u_prev, state.k == 0, state.x_plan, state.u_plan,
                                            wb, wr)
        t2 = time.perf_counter()
        self.stats["steps"] += 1
        fallback = st >= 2
        if fallback:
            self.stats["qp_failures"] += 1
            self.stats["fallbacks"] += 1
        elif st == 1:
            self.stats["capped"] += 1
        u = up[0].copy()
        new = SLMPCState(xp, up, u, None, None, state.k + 1, working_set=(wb, wr))
        # linearization and solve are one fused call: its time is solve_seconds
        rec = StepRecord(_STATUS[st], 1, it, math.nan, t2 - t1, time.perf_counter() - t0, fallback,
                         xp, up)
        return u, new, rec


def make_controller(plant, settings, engine: str = "auto"):
    """The MPC for ``engine``: 'kernel' (compiled), 'osqp', or 'auto' (kernel if it can).

    'auto' falls back to the OSQP engine when the settings need it or numba is missing,
    with a one-line warning in the latter case; the controller's ``engine`` attribute
    says which one runs.
    """
    from idmpc.nmpc.slmpc import SLMPC

    if engine not in ("auto", "kernel", "osqp"):
        raise ValueError(f"engine must be 'auto', 'kernel' or 'osqp', got {engine!r}")
    if engine == "osqp":
        return SLMPC(plant, settings)
    why = kernel_support(settings)
    if not why:
        return KernelMPC(plant, settings)
    if engine == "kernel":
        raise KernelUnsupported(f"engine 'kernel': {why}; use engine 'osqp' or 'auto'")
    if not numba_available():
        warnings.warn(f"idmpc: compiled MPC engine unavailable ({numba_reason()}); using OSQP",
                      RuntimeWarning, stacklevel=2)
    ctrl = SLMPC(plant, settings)
    ctrl.engine_note = why
    return ctrl
