"""The C engine: the compiled engine's step, translated to C, compiled by the system's
compiler and called through ctypes.

:class:`CMPC` is :class:`~idmpc.nmpc.kernel.KernelMPC` with its step bound to the C
library instead of numba's machine code: the same problem, buffers, records and
statistics, the same arithmetic (:mod:`idmpc.nmpc.ctarget.translate`). Building it needs a C
compiler and no numba compile (a plant's library builds in seconds, where numba's first
compile of the kernel takes about a minute). A call from Python copies the step's arrays
into the library's own and passes three pointers (:class:`_CStep`): ~8 µs of Python per
step where numba's dispatcher checks its arguments in compiled code, so from Python it is
no faster than the numba step. Its speed is for C callers
(:func:`idmpc.nmpc.ctarget.export_c`, whose harness times it without Python).
"""

from __future__ import annotations

import ctypes
import functools
import os

import numpy as np

from idmpc.nmpc._step_template import STEP_BAD_STATE, STEP_NOT_FINITE
from idmpc.nmpc.ctarget.build import c_compiler, compile_shared, load_shared, native_flags
from idmpc.nmpc.ctarget.c_types import ArrayType
from idmpc.nmpc.ctarget.kernel_c import LOOP_ARGS, STEP_ARGS, kernel_c_source, packed_layout
from idmpc.nmpc.kernel import KernelMPC

__all__ = ["CMPC", "c_support"]


def c_support(settings) -> str:
    """'' when the C engine runs these settings on this machine, else why it cannot.

    Parameters
    ----------
    settings : NMPCSettings
        The MPC's settings.

    Returns
    -------
    str
    """
    if c_compiler() is None:
        cc = os.environ.get("CC", "").strip()
        return (f"no C compiler (CC={cc!r} is not on this machine)" if cc else
                "no C compiler (set CC or install gcc)")
    return ""


@functools.lru_cache(maxsize=32)
def _library(module_path: str, entry: str):
    """The compiled library of one step entry of a kernel module: (library, its packed step,
    the packed closed loop of that step)."""
    kc = kernel_c_source(module_path, entries=(entry,), packed=True, loops=True)
    # (built and run here: the machine's own vector instructions, the same results)
    lib = load_shared(compile_shared(kc.source, f"{kc.module.stem}_{entry}", native_flags(c_compiler())))
    fns = [getattr(lib, kc.entries[entry][1] + "_packed"), getattr(lib, kc.loops[entry])]
    for fn in fns:
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        fn.restype = None
    return lib, *fns


class _CLoop:
    """A Python callable of the numba closed loop's signature around its packed C function
    (one call per closed loop: its arguments are packed at each call)."""

    def __init__(self, fn):
        self.fn = fn
        self.where, na, nf = packed_layout(LOOP_ARGS)
        self.args = LOOP_ARGS
        self.na, self.nf = na, nf

    def __call__(self, *values):
        if len(values) != len(self.args):
            raise TypeError(f"the C closed loop takes {len(self.args)} arguments, got {len(values)}")
        a, f = np.zeros(self.na, np.int64), np.zeros(max(self.nf, 1))
        for (name, t), v in zip(self.args, values, strict=True):
            kind, i = self.where[name]
            if isinstance(t, ArrayType):      # (the caller's own arrays: their addresses are passed)
                want = np.float64 if t.kind == "f" else np.int64
                if (not isinstance(v, np.ndarray) or v.dtype != want or v.ndim != t.ndim
                        or not v.flags.c_contiguous):
                    raise TypeError(f"the C closed loop's {name} must be a C-contiguous {want.__name__} "
                                    f"array of {t.ndim} dimensions")
                a[i:i + 4] = (v.ctypes.data, *(v.shape + (1,) * (3 - v.ndim)))
            elif kind == "f":
                f[i] = float(v)
            else:
                a[i] = int(v)
        ret = np.zeros(2, np.int64)
        self.fn(a.ctypes.data, f.ctypes.data, ret.ctypes.data)
        return int(ret[0]), int(ret[1])


class _CStep:
    """A Python callable of the numba step's signature around the C entry ``fn``.

    Why it keeps arrays of its own: ctypes converts every argument of every call, and
    reading an array's address from Python costs about a microsecond. The step's arrays live
    here, of the controller's sizes (T, n, m) at fixed addresses, written once with the per-controller
    arguments into the two arrays the packed entry reads (:func:`packed_layout`); a call
    copies the five input arrays in and the three plan arrays out and passes three
    pointers.

    The numba step's contract holds: what is not an array raises TypeError (the caller
    converts it and calls again; a measurement of another dtype is converted by the copy);
    arrays of another shape get the step's own statuses (a measurement of the wrong size:
    STEP_NOT_FINITE; plan arrays: STEP_BAD_STATE).
    """

    _INPUTS = ("x_meas", "u_prev", "xp_old", "up_old", "W_old")
    _OUTPUTS = ("xp", "up", "W")

    def __init__(self, fn, T: int, n: int, m: int):
        self.fn = fn
        self.where, na, nf = packed_layout()
        self.kinds = dict(STEP_ARGS)
        self.names = [name for name, _ in STEP_ARGS]
        self.a, self.f = np.zeros(na, np.int64), np.zeros(max(nf, 1))
        self.ret = np.zeros(3, np.int64)
        self.addresses = (self.a.ctypes.data, self.f.ctypes.data, self.ret.ctypes.data)
        self.first = self.where["first"][1]
        # the nine arrays' own copies, of the controller's sizes (what the step checks against)
        plan = {"xp": ((T + 1, n), np.float64), "up": ((T, m), np.float64), "W": ((2, T, m), np.int64)}
        shapes = {"x_meas": ((n,), np.float64), "u_prev": ((m,), np.float64),
                  **{f"{k}_old": v for k, v in plan.items()}, **plan}
        self.buf = {name: np.zeros(*shapes[name]) for name in self._INPUTS + self._OUTPUTS}
        for name, b in self.buf.items():
            self._put(name, b)
        self.tail = None         # the per-controller arguments last written into a and f
        self.order = self._INPUTS + self._OUTPUTS
        self.arrays = tuple(self.buf[name] for name in self.order)
        self.shapes = tuple(a.shape for a in self.arrays)

    def _put(self, name: str, value) -> None:
        kind, i = self.where[name]
        t = self.kinds[name]
        if isinstance(t, ArrayType):
            want = np.float64 if t.kind == "f" else np.int64
            if (not isinstance(value, np.ndarray) or value.dtype != want or value.ndim != t.ndim
                    or not value.flags.c_contiguous or not value.flags.writeable):
                raise TypeError("the C step takes C-contiguous, writeable float64/int64 arrays")
            sh = value.shape + (1,) * (3 - value.ndim)
            self.a[i:i + 4] = (value.ctypes.data, *sh)
        elif kind == "f":
            self.f[i] = value
        else:
            self.a[i] = int(value)

    def __call__(self, *args):
        # (the hot path: a tuple compare of the shapes, slice copies, one ctypes call: about
        # 4 µs of Python, where checking each array and np.copyto took 12 µs)
        if len(args) != len(self.names):
            raise TypeError(f"the C step takes {len(self.names)} arguments, got {len(args)}")
        x, u_prev, first, xo, uo, Wo, xp, up, W = args[:9]
        arrays = (x, u_prev, xo, uo, Wo, xp, up, W)
        for a in arrays:
            if type(a) is not np.ndarray:
                raise TypeError("the C step takes arrays (the caller converts and calls again)")
        shapes = tuple(a.shape for a in arrays)
        if shapes != self.shapes:   # the step's own answers (mpc_step.py.tmpl): a state that does not fit
            misfit = [name for name, got, want in zip(self.order, shapes, self.shapes, strict=True)
                      if got != want]
            return (STEP_NOT_FINITE if misfit == ["x_meas"] else STEP_BAD_STATE), 0, 0
        if W.dtype != np.int64 or Wo.dtype != np.int64 or xp.dtype != np.float64 or up.dtype != np.float64:
            raise TypeError("the C step takes float64 plans and int64 working sets")
        tail = args[9:]
        t = self.tail
        if t is None or tail[0] is not t[0] or tail[1] is not t[1] or tail[2:] != t[2:]:
            for name, value in zip(self.names[9:], tail, strict=True):   # (fb, ib and the scalars)
                self._put(name, value)
            self.tail = tail
        bx, bu, bxo, buo, bWo, bxp, bup, bW = self.arrays
        bx[...] = x      # (a slice copy converts another dtype, as numba's caller would)
        bu[...] = u_prev
        bxo[...] = xo
        buo[...] = uo
        bWo[...] = Wo
        self.a[self.first] = 1 if first else 0
        self.fn(*self.addresses)
        xp[...] = bxp
        up[...] = bup
        W[...] = bW
        r = self.ret
        return int(r[0]), int(r[1]), int(r[2])


class CMPC(KernelMPC):
    """Successive-linearization MPC on the C engine (same interface and results as
    :class:`~idmpc.nmpc.kernel.KernelMPC`).

    Parameters
    ----------
    plant : Plant
    settings : NMPCSettings
    max_iter, pdas_passes, ipm_iter, ipm_tol, ipm_warm
        As for :class:`~idmpc.nmpc.kernel.KernelMPC`.
    """

    engine = "c"
    # (checked by KernelMPC's constructor: a C compiler, not numba, for the module is translated)
    support = staticmethod(c_support)
    numba_rollout = False     # the LTI check's rollout: CasADi's of the same RK4 (no numba here)

    @staticmethod
    def _stage_weights(mod):
        # (the plain Python: one call at build time, no numba compile for it)
        return getattr(mod.stage_weights, "py_func", mod.stage_weights)

    def _bind_step(self, mod, entry: str):
        _, fn, _ = _library(str(mod.__file__), entry)
        return _CStep(fn, self.T, self.n, self.m)

    def _bind_loop(self, mod, entry: str):
        # (the closed loop's C is in the step's library: the entry of the step it runs)
        _, _, loop = _library(str(mod.__file__), self._step_entry)
        return _CLoop(loop)

