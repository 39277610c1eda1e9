"""Compile generated C with the system's compiler, into idmpc's cache, once per source.

The compiler is ``$CC`` or, if unset, the first of ``gcc``, ``cc``, ``clang`` on the path.
A shared library is named by a hash of its source, the compiler and the flags, written
under a temporary name and renamed (atomic: concurrent workers never load half a file).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import time
from pathlib import Path

from idmpc.errors import UnsupportedError
from idmpc.nmpc.kernel_cache import cache_dir

__all__ = ["GCC_UNROLL", "NATIVE_FLAGS", "OPT_FLAGS", "STRICT_FLAGS", "c_cache_entries", "c_compiler",
           "clear_c_cache", "compile_c", "compile_objects", "compile_shared", "load_shared", "native_flags",
           "native_macros", "opt_flags"]

#: The flags the generated C is held to (a warning is an error; IEEE arithmetic: the
#: solvers test for infinities and NaN; no fused multiply-adds, so that every target
#: rounds each product as numba's step does: C99 mode's default, said for any mode).
STRICT_FLAGS = ("-std=c99", "-fno-fast-math", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror")
#: The optimization: -O3 unrolls the loops over the plant's fixed sizes (measured on the
#: pendulum swing-up: median 13 µs per step against 15 µs at -O2, the same inputs).
OPT_FLAGS = ("-O3",)
#: GCC only: unroll those loops completely, nested ones too (its default limits stop at
#: the inner ones): 7 % fewer instructions per swing-up step (callgrind), the same results.
GCC_UNROLL = ("--param=max-completely-peeled-insns=1000", "--param=max-completely-peel-times=16")


#: For code that runs where it is compiled (the ``c`` engine's library, a harness timed on
#: this machine): the machine's own vector instructions (AVX2 on the development VM: the
#: swing-up's step 4–7 % faster, the arm's 4–14 %, the same bits with -ffp-contract=off).
NATIVE_FLAGS = ("-march=native",)


def c_compiler() -> str | None:
    """The C compiler to use (a path), or None when there is none."""
    cc = os.environ.get("CC", "").strip()
    if cc:      # (a CC that is not there: no compiler, so "auto" takes another engine)
        return shutil.which(cc) or (cc if os.path.isfile(cc) else None)
    for name in ("gcc", "cc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _need_compiler() -> str:
    cc = c_compiler()
    if cc is None:
        raise UnsupportedError("no C compiler found (set CC, or install gcc): the C engine compiles the "
                               "exported step; `idmpc export c` itself needs none", field="engine")
    return cc


def compile_c(sources, output: Path, flags=(), *, shared: bool = False) -> Path:
    """Compile C files into ``output`` (an executable, or a shared library).

    Parameters
    ----------
    sources : sequence of Path
        The C files.
    output : Path
        The file to write (replaced atomically).
    flags : sequence of str
        Flags after :data:`STRICT_FLAGS` and :data:`OPT_FLAGS` (a later -O wins).
    shared : bool
        A shared library (``-shared -fPIC``) instead of an executable.

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    UnsupportedError
        No compiler, or the compiler refused the code (its message included).
    """
    cc = _need_compiler()
    output = Path(output)
    tmp = output.with_name(f".{output.name}.tmp{os.getpid()}")
    cmd = [cc, *STRICT_FLAGS, *opt_flags(cc), *(("-shared", "-fPIC") if shared else ()), *flags,
           *(str(s) for s in sources), "-o", str(tmp), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise UnsupportedError(f"the C compiler failed on the generated code ({' '.join(cmd)}):\n"
                               f"{proc.stderr.strip()[-4000:]}", field="engine")
    os.replace(tmp, output)
    return output


def compile_objects(sources, flags=(), *, pic: bool = False) -> list[Path]:
    """Compile C files to object files beside them, all at once (one compiler process
    each, in parallel: a kernel and its interface build on two cores in the time of the
    larger).

    Parameters
    ----------
    sources : sequence of Path
        The C files.
    flags : sequence of str
        Flags after :data:`STRICT_FLAGS` and :data:`OPT_FLAGS`.
    pic : bool
        Position-independent code (for a shared library).

    Returns
    -------
    list of Path
        The objects (``name.o``), in the order of ``sources``.
    """
    cc = _need_compiler()
    jobs = []
    for src in map(Path, sources):
        obj = src.with_suffix(".o")
        tmp = obj.with_name(f".{obj.name}.tmp{os.getpid()}")
        cmd = [cc, *STRICT_FLAGS, *opt_flags(cc), *(("-fPIC",) if pic else ()), *flags, "-c", str(src),
               "-o", str(tmp)]
        jobs.append((obj, tmp, cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                     text=True)))
    failed = None
    for obj, tmp, cmd, proc in jobs:
        _, err = proc.communicate()
        if proc.returncode != 0 and failed is None:
            failed = (cmd, err)
        if proc.returncode == 0:
            os.replace(tmp, obj)
        else:
            tmp.unlink(missing_ok=True)
    if failed is not None:
        raise UnsupportedError(f"the C compiler failed on the generated code ({' '.join(failed[0])}):\n"
                               f"{failed[1].strip()[-4000:]}", field="engine")
    return [obj for obj, *_ in jobs]


@functools.cache
def native_flags(cc: str) -> tuple[str, ...]:
    """:data:`NATIVE_FLAGS` where ``cc`` takes them (GCC and Clang on most hosts), else ().

    Parameters
    ----------
    cc : str
        The compiler.

    Returns
    -------
    tuple of str
    """
    return NATIVE_FLAGS if native_macros(cc) else ()


@functools.cache
def native_macros(cc: str) -> str:
    """What "native" means here: the compiler's predefined macros under -march=native
    (``__AVX2__``, ``__FMA__``, …), part of a library's cache key, so that a cache shared by
    machines of different CPUs never hands one a library built for another; "" if the
    compiler refuses the flag."""
    proc = subprocess.run([cc, *NATIVE_FLAGS, "-dM", "-E", "-x", "c", os.devnull], capture_output=True,
                          text=True)
    return proc.stdout if proc.returncode == 0 else ""


@functools.cache
def _version_text(cc: str) -> str:
    proc = subprocess.run([cc, "--version"], capture_output=True, text=True)
    return proc.stdout if proc.returncode == 0 else ""


def _compiler_id(cc: str) -> str:
    text = _version_text(cc)
    return text.splitlines()[0] if text else cc


def opt_flags(cc: str) -> tuple[str, ...]:
    """:data:`OPT_FLAGS`, and :data:`GCC_UNROLL` when ``cc`` is GCC.

    Parameters
    ----------
    cc : str
        The compiler.

    Returns
    -------
    tuple of str
    """
    return OPT_FLAGS + (GCC_UNROLL if "Free Software Foundation" in _version_text(cc) else ())


def compile_shared(source: str, stem: str, flags=()) -> Path:
    """The shared library of one C source in the cache (compiled on first use).

    Parameters
    ----------
    source : str
        The C translation unit.
    stem : str
        The file's name before its hash (the plant's name).
    flags : sequence of str
        Extra compiler flags (part of the key).

    Returns
    -------
    Path
        The shared library.
    """
    cc = _need_compiler()
    target = native_macros(cc) if any(f in NATIVE_FLAGS for f in flags) else ""
    text = "\0".join([source, _compiler_id(cc), *STRICT_FLAGS, *opt_flags(cc), *flags, target])
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    d = cache_dir() / "c"
    d.mkdir(parents=True, exist_ok=True)
    lib = d / f"{stem}_{key}.so"
    if lib.exists():
        try:                    # last use, for `idmpc cache --clear --older-than`
            os.utime(lib)
        except OSError:
            pass
        return lib
    src = d / f"{stem}_{key}.c"
    tmp = src.with_name(f".{src.name}.tmp{os.getpid()}")
    tmp.write_text(source)
    os.replace(tmp, src)
    return compile_c([src], lib, flags, shared=True)


def c_cache_entries() -> list[dict]:
    """The C libraries in the cache (``cache_dir()/c``): one per plant module and step
    entry (file, library, bytes with its source, last use as a POSIX time).

    Returns
    -------
    list of dict
    """
    d = cache_dir() / "c"
    out = []
    for lib in sorted(d.glob("*.so")) if d.is_dir() else []:
        files = [lib, lib.with_suffix(".c")]
        out.append({"file": str(lib), "library": lib.stem.rsplit("_", 1)[0],
                    "bytes": int(sum(f.stat().st_size for f in files if f.exists())),
                    "last_used": lib.stat().st_mtime})
    return out


def clear_c_cache(older_than_days: float | None = None) -> list[str]:
    """Remove the cached C libraries and their sources (all, or those unused for
    ``older_than_days``); returns the removed libraries. A process that loaded one keeps it.

    Parameters
    ----------
    older_than_days : float, optional
        Only libraries not used for that many days.

    Returns
    -------
    list of str
    """
    now = time.time()
    removed = []
    for e in c_cache_entries():
        if older_than_days is not None and now - e["last_used"] < older_than_days * 86400.0:
            continue
        lib = Path(e["file"])
        for f in (lib, lib.with_suffix(".c")):
            f.unlink(missing_ok=True)
        removed.append(e["file"])
    return removed


def load_shared(path: Path) -> ctypes.CDLL:
    """The library at ``path``, loaded."""
    return ctypes.CDLL(str(path))
