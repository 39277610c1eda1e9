"""The C engine: the compiled engine's step, translated to C, compiled by the system's
compiler and called through ctypes.

:class:`CMPC` is :class:`~idmpc.nmpc.kernel.KernelMPC` with its step bound to the C
library instead of numba's machine code: the same problem, buffers, records and
statistics, the same arithmetic (:mod:`idmpc.nmpc.ctarget.translate`). Building it needs a C
compiler and no numba compile (a plant's library builds in seconds, where numba's first
compile of the kernel takes about a minute); each call pays ctypes' conversion of its
arguments (a few microseconds), so from Python it is no faster than the numba step — its
speed is for C callers (:func:`idmpc.nmpc.ctarget.export_c`, whose harness times it without
Python).
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np

from idmpc.errors import UnsupportedError
from idmpc.nmpc.ctarget.build import c_compiler, compile_shared, load_shared
from idmpc.nmpc.ctarget.c_types import ArrayType
from idmpc.nmpc.ctarget.kernel_c import STEP_ARGS, kernel_c_source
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
        return "no C compiler (set CC or install gcc)"
    return c_target_support(settings)


def c_target_support(settings) -> str:
    """'' when the C target covers these settings (compiler or not), else why not.

    Parameters
    ----------
    settings : NMPCSettings
        The MPC's settings.

    Returns
    -------
    str
    """
    if settings.discretization != "rk4":
        return (f"the C target has the RK4 step only (discretization = {settings.discretization!r}: "
                "the exact ZOH's matrix exponential is not translated)")
    if settings.linearization == "lti" and settings.lti_tolerance < np.inf:
        return "the C target does not check the LTI plan's validity (lti_tolerance must be inf)"
    if settings.output_weight is not None and settings.output_reference is not None:
        return "the C target has no output reference over time (output_reference)"
    return ""


@functools.lru_cache(maxsize=32)
def _library(module_path: str, entry: str):
    """The compiled library of one step entry of a kernel module, and its raw wrapper."""
    kc = kernel_c_source(module_path, entries=(entry,))
    lib = load_shared(compile_shared(kc.source, f"{kc.module.stem}_{entry}"))
    fn = getattr(lib, kc.entries[entry][1])
    argtypes = []
    for _, t in STEP_ARGS:
        if isinstance(t, ArrayType):
            argtypes += [ctypes.c_void_p] + [ctypes.c_int64] * 3
        else:
            argtypes.append({"bool": ctypes.c_bool, "i64": ctypes.c_int64, "f64": ctypes.c_double}[t])
    fn.argtypes = [*argtypes, ctypes.c_void_p]
    fn.restype = None
    return lib, fn


def _c_step(fn):
    """A Python callable of the numba step's signature around the C entry ``fn``."""
    kinds = [t for _, t in STEP_ARGS]
    ret = np.zeros(3, np.int64)
    rp = ret.ctypes.data

    def step(*args):
        if len(args) != len(kinds):
            raise TypeError(f"the C step takes {len(kinds)} arguments, got {len(args)}")
        c = []
        for a, t in zip(args, kinds, strict=True):
            if isinstance(t, ArrayType):
                want = np.float64 if t.kind == "f" else np.int64
                # (the numba step's contract: its own types, else TypeError and step converts)
                if (not isinstance(a, np.ndarray) or a.dtype != want or a.ndim != t.ndim
                        or not a.flags.c_contiguous or (t.kind == "f" and not a.flags.writeable)):
                    raise TypeError("the C step takes C-contiguous float64/int64 arrays")
                sh = a.shape + (1,) * (3 - a.ndim)
                c += [a.ctypes.data, sh[0], sh[1], sh[2]]
            else:
                c.append(a)
        fn(*c, rp)
        return int(ret[0]), int(ret[1]), int(ret[2])

    return step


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

    def __init__(self, plant, settings, **options):
        why = c_support(settings)
        if why:
            raise UnsupportedError(f"engine 'c': {why}", field="engine")
        super().__init__(plant, settings, **options)

    @staticmethod
    def _stage_weights(mod):
        # (the plain Python: one call at build time, no numba compile for it)
        return getattr(mod.stage_weights, "py_func", mod.stage_weights)

    def _bind_step(self, mod, entry: str):
        _, fn = _library(str(mod.__file__), entry)
        return _c_step(fn)

    def closed_loop(self, *args, **kwargs):
        """Not on the C engine from Python (its loop is the exported harness's): raises
        UnsupportedError, so callers take the sample-by-sample loop."""
        raise UnsupportedError("closed_loop: the C engine runs sample by sample from Python "
                               "(simulate_mpc); the exported library's harness runs the whole loop in C")

