"""Argument validation shared by every module.

Each helper returns a clean numpy array or float, or raises an idmpc error that
names the argument. No silent broadcasting: shapes are checked, not coerced.
"""

from __future__ import annotations

import difflib
import numbers

import numpy as np

from idmpc.errors import DimensionError, InputError, InputTypeError, NotFiniteError


def vector(x, name: str, *, length: int | None = None, min_length: int = 0) -> np.ndarray:
    """Return ``x`` as a finite 1-D float array, or raise naming ``name``."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        shown = repr(x) if len(repr(x)) <= 60 else repr(x)[:57] + "…"
        raise InputTypeError(f"{name} must be a sequence of numbers, got {type(x).__name__} {shown}",
                             field=name) from exc
    if arr.ndim == 2 and 1 in arr.shape and arr.size > 1:
        raise DimensionError(f"{name} must be 1-D with shape (n,), got shape {arr.shape}; pass x.ravel() if "
                             "a single signal was meant", field=name)
    if arr.ndim != 1:
        raise DimensionError(f"{name} must be 1-D with shape (n,), got shape {arr.shape}", field=name)
    if length is not None and arr.shape[0] != length:
        raise DimensionError(f"{name} must have length {length}, got length {arr.shape[0]}", field=name)
    if arr.shape[0] < min_length:
        what = "entry" if min_length == 1 else "entries"
        raise DimensionError(f"{name} must have at least {min_length} {what}, got {arr.shape[0]}", field=name)
    finite(arr, name)
    return arr


def matrix(x, name: str, *, shape: tuple[int | None, int | None] = (None, None)) -> np.ndarray:
    """Return ``x`` as a finite 2-D float array with the given (partial) shape."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2:
        raise DimensionError(f"{name} must be 2-D, got shape {arr.shape}", field=name)
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            raise DimensionError(
                f"{name} must have shape {tuple(s if s is not None else 'n' for s in shape)}, "
                f"got {arr.shape}"
            )
    finite(arr, name)
    return arr


def finite(arr: np.ndarray, name: str) -> None:
    """Raise :class:`NotFiniteError` if ``arr`` has NaN or inf entries."""
    bad = ~np.isfinite(arr)
    if np.any(bad):
        idx = np.argwhere(bad)[0]
        where = f" (first at index {tuple(int(i) for i in idx)})" if arr.ndim else ""
        raise NotFiniteError(f"{name} contains {int(bad.sum())} non-finite values{where}", field=name)


def frequencies(x, name: str = "frequencies", *, distinct: bool = True) -> np.ndarray:
    """A grid or set of frequencies [rad/sample]: 1-D, finite, in [0, π] (rounding above π
    clipped), and distinct unless ``distinct`` is false; else an error naming ``name`` and the
    first bad entry."""
    w = vector(x, name, min_length=1)
    bad = np.flatnonzero((w < 0) | (w > np.pi + 1e-12))
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{name}[{i}] must lie in [0, π] rad/sample, got {w[i]:.6g} (divide Hz by the "
                         "sampling rate and multiply by 2π)", field=f"{name}[{i}]")
    if distinct and np.unique(w).size != w.size:
        dup = sorted({float(v) for v in w if np.count_nonzero(w == v) > 1})
        raise InputError(f"{name} must be distinct, got {dup} more than once", field=name)
    return np.minimum(w, np.pi)


def positive(x, name: str, *, allow_zero: bool = False) -> float:
    """Return ``x`` as a float > 0 (or ≥ 0), or raise naming ``name``."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise InputTypeError(f"{name} must be a real number, got {type(x).__name__}", field=name)
    val = float(x)
    if not np.isfinite(val):
        raise NotFiniteError(f"{name} must be finite, got {val}", field=name)
    if val < 0 or (val == 0 and not allow_zero):
        bound = "≥ 0" if allow_zero else "> 0"
        raise InputError(f"{name} must be {bound}, got {val}", field=name)
    return val


def integer(x, name: str, *, minimum: int | None = None) -> int:
    """Return ``x`` as an int (≥ ``minimum``), or raise naming ``name``."""
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise InputTypeError(f"{name} must be an integer, got {type(x).__name__} {x!r}", field=name)
    val = int(x)
    if minimum is not None and val < minimum:
        raise InputError(f"{name} must be ≥ {minimum}, got {val}", field=name)
    return val


def probability(x, name: str) -> float:
    """Return ``x`` as a float in the open interval (0, 1)."""
    val = float(x)
    if not 0.0 < val < 1.0:
        raise InputError(f"{name} must lie in (0, 1), got {val}", field=name)
    return val


def seed(value, name: str = "seed"):
    """A seed for numpy: None, an integer ≥ 0 (or a sequence of them), a SeedSequence or a
    Generator, returned unchanged; anything else raises naming ``name``."""
    if value is None or isinstance(value, np.random.SeedSequence | np.random.Generator
                                   | np.random.BitGenerator):
        return value
    vals = value if isinstance(value, list | tuple) else [value]
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
            raise InputError(f"{name} must be an integer ≥ 0, got {value!r}", field=name)
    return value


def seed_sequence(value, name: str = "seed") -> np.random.SeedSequence:
    """A SeedSequence from a checked seed (see :func:`seed`)."""
    value = seed(value, name)
    if isinstance(value, np.random.SeedSequence):
        return value
    if isinstance(value, np.random.Generator | np.random.BitGenerator):
        raise InputError(f"{name} must be an integer ≥ 0 or a SeedSequence here, got a generator",
                         field=name)
    return np.random.SeedSequence(value)


def rng(seed_value) -> np.random.Generator:
    """A numpy Generator from a seed, a SeedSequence or a Generator (never global state)."""
    if isinstance(seed_value, np.random.Generator):
        return seed_value
    return np.random.default_rng(seed(seed_value))


def unknown_key_message(key: str, valid) -> str:
    """"unknown key" with the nearest valid key, or every valid key when none is near.

    Parameters
    ----------
    key : str
        The key given.
    valid : sequence of str
        The keys accepted.

    Returns
    -------
    str
    """
    near = difflib.get_close_matches(key, list(valid), n=1)
    return "unknown key" + (f"; did you mean {near[0]!r}?" if near else f"; valid keys: {', '.join(valid)}")


def largest_index(values) -> int:
    """The index of the entry largest in magnitude, the first of those equal to it within
    rounding (1e-6 relative): what a message names (the parameter of a singular direction),
    the same in every run whatever the rounding of the vector (m and l of a pendulum, ±1
    each, must not swap places between runs)."""
    big = np.abs(np.asarray(values, dtype=float))
    return int(np.flatnonzero(big >= (1.0 - 1e-6) * big.max())[0])
