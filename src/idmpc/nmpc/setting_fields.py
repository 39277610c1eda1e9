"""The checks of the nonlinear MPC's settings, one field at a time: each takes what a user
gave and returns the normalized value, or raises an error naming the field
(:class:`~idmpc.nmpc.settings.NMPCSettings` calls them; the TOML scenarios reach them
through it)."""

from __future__ import annotations

import difflib
import numbers

import numpy as np

from idmpc.errors import DimensionError, InputError, InputTypeError, NotFiniteError

__all__ = ["checked_matrix", "choice", "constraint_rows", "cross_weight", "delay_samples", "interval",
           "rate_bounds", "solver_options", "terminal_setting", "vector", "wrap_indices"]


def choice(value, name: str, allowed: tuple) -> None:
    """Refuse ``value`` unless it is one of ``allowed``, naming the field and the choices."""
    if value not in allowed:
        words = ", ".join(repr(a) for a in allowed[:-1]) + f" or {allowed[-1]!r}"
        raise InputError(f"{name} must be {words}, got {value!r}", field=name)


def vector(raw, name: str) -> np.ndarray:
    """A weight or target vector: 1-D, finite, and (weights) ≥ 0."""
    try:
        v = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an array of numbers, got {raw!r}", field=name) from None
    if v.ndim > 1:
        raise DimensionError(f"{name} must be 1-D (one value per entry), got shape {v.shape}", field=name)
    v = v.reshape(-1)
    if not np.all(np.isfinite(v)):
        raise NotFiniteError(f"{name} must be finite, got {v}", field=name)
    if name.endswith("_weight") and np.any(v < 0):
        # weights multiply residuals and are squared: a negative one would act as positive
        raise InputError(f"{name} must be ≥ 0 (weights on residuals, cost w²e²), got {v}", field=name)
    return v


def constraint_rows(rows) -> tuple:
    """(C, D, lower, upper) of general rows lower ≤ C x + D u ≤ upper, checked."""
    try:
        C, D, lo, hi = rows
        if C is None or D is None:
            raise TypeError
        C, D = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (C, D))
    except (TypeError, ValueError):
        raise InputError("constraints must be (C, D, lower, upper): lower ≤ C x + D u ≤ upper, "
                         "C (r, n), D (r, m) (zeros where a term is absent), lower and upper (r,)",
                         field="constraints") from None
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(D))):
        raise NotFiniteError("constraints: C and D must be finite", field="constraints")
    lo, hi = interval((lo, hi), "constraints", "row")
    if not (C.shape[0] == D.shape[0] == lo.size):
        raise DimensionError(f"constraints: C has {C.shape[0]} rows, D {D.shape[0]}, the bounds "
                             f"{lo.size}; give one of each per constraint", field="constraints")
    return C, D, lo, hi


def wrap_indices(wrap) -> tuple:
    """The wrapped states' indices: distinct integers ≥ 0, as a tuple."""
    if (not isinstance(wrap, list | tuple)
            or any(isinstance(i, bool) or not isinstance(i, numbers.Integral) or i < 0 for i in wrap)
            or len(set(wrap)) != len(wrap)):
        raise InputError(f"wrap must be distinct state indices ≥ 0, got {wrap!r}", field="wrap")
    return tuple(int(i) for i in wrap)


def delay_samples(delay) -> tuple:
    """Input delays: whole samples ≥ 0, one for every input or one per input, as a tuple."""
    values = list(delay) if isinstance(delay, list | tuple | np.ndarray) else [delay]

    def whole(d) -> bool:
        return (not isinstance(d, bool) and isinstance(d, numbers.Real) and np.isfinite(d) and d >= 0
                and float(d).is_integer())

    if not values or not all(whole(d) for d in values):
        raise InputError(f"delay must be whole samples ≥ 0 (one number, or one per input), got {delay!r}",
                         field="delay")
    return tuple(int(d) for d in values)


def cross_weight(raw) -> np.ndarray:
    """The cross weight S (n, m) of the stage cost 2 eᵀ S u: a finite matrix."""
    try:
        S = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"S must be a matrix (n, m) of numbers, got {raw!r}", field="S") from None
    if S.ndim != 2:
        raise DimensionError(f"S must be a matrix (n, m) (states × inputs), got shape {S.shape}", field="S")
    if not np.all(np.isfinite(S)):
        raise NotFiniteError("S must be finite", field="S")
    return S


def terminal_setting(terminal):
    """"dare", "stage", "none" or a terminal weight matrix (n, n), checked."""
    if isinstance(terminal, str):
        if terminal not in ("dare", "stage", "none"):
            raise InputError(f"terminal must be 'dare', 'stage', 'none' or a matrix (n, n), got "
                             f"{terminal!r}", field="terminal")
        return terminal
    P = checked_matrix(terminal, "terminal")
    if P.ndim != 2:
        raise DimensionError("terminal: a terminal weight must be a matrix (n, n), got a "
                             "vector (write np.diag(...))", field="terminal")
    return P


# set by idmpc from other fields (eps, max_iter) or fixed by the engine (polishing)
_OSQP_OWN = {"eps_abs": "eps", "eps_rel": "eps", "max_iter": "max_iter", "polish": None, "polishing": None}


def _osqp_names() -> set[str] | None:
    """OSQP's setting names, from OSQP itself (None when it cannot say)."""
    try:
        from osqp import ext_builtin  # optional at import: OSQP is the fallback engine
    except ImportError:  # pragma: no cover
        return None
    return {n for n in dir(ext_builtin.OSQPSettings()) if not n.startswith("_")}


def solver_options(osqp, jit) -> dict:
    """The further OSQP settings, checked by name and type (and ``jit`` a boolean)."""
    if not isinstance(jit, bool):
        raise InputTypeError(f"jit must be true or false, got {jit!r}", field="jit")
    if not isinstance(osqp, dict):
        raise InputTypeError(f"osqp must be a table of OSQP settings, got {type(osqp).__name__}",
                             field="osqp")
    known = _osqp_names()
    for key, value in osqp.items():
        if key in _OSQP_OWN:
            own = _OSQP_OWN[key]
            raise InputError(f"osqp.{key} is set by idmpc" + (f": set {own} instead" if own else
                             " (the engine never polishes: its plans are warm starts)"), field=f"osqp.{key}")
        if known is not None and key not in known:
            near = difflib.get_close_matches(key, known, n=1)
            raise InputError(f"osqp.{key} is not an OSQP setting" + (f"; did you mean {near[0]!r}?" if near
                             else f"; OSQP has {', '.join(sorted(known))}"), field=f"osqp.{key}")
        if not isinstance(value, bool | int | float) or (isinstance(value, float) and not np.isfinite(value)):
            raise InputError(f"osqp.{key} must be a finite number or true/false, got {value!r}",
                             field=f"osqp.{key}")
    return dict(osqp)


def rate_bounds(raw) -> tuple:
    """du_bounds as (lower, upper): half-widths d > 0 give (−d, d); a pair keeps its sides
    (lower ≤ 0 ≤ upper, lower < upper: holding the input is always allowed)."""
    try:
        v = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.ndim > 2 or (v.ndim == 2 and v.shape[0] != 2):
        raise InputError("du_bounds must be half-widths d > 0 per input (|Δu| ≤ d) or a pair (lower, upper) "
                         f"of arrays, got {raw!r}", field="du_bounds")
    if np.any(np.isnan(v)):
        raise NotFiniteError("du_bounds must not contain NaN (inf: no rate bound)", field="du_bounds")
    v = v.reshape(-1) if v.ndim == 0 else v
    if v.ndim == 1 and np.all(v > 0):
        return -v.copy(), v.copy()
    if v.ndim == 1 and not (v.size == 2 and v[0] <= 0 <= v[1]):
        raise InputError(f"du_bounds must be half-widths > 0 per input (|Δu| ≤ d), or (lower, upper) "
                         f"with lower ≤ 0 ≤ upper; got {v}", field="du_bounds")
    lo, hi = (v[0:1], v[1:2]) if v.ndim == 1 else (v[0].copy(), v[1].copy())
    if np.any(lo > 0) or np.any(hi < 0) or np.any(lo >= hi):
        raise InputError(f"du_bounds: (lower {lo}, upper {hi}) must have lower ≤ 0 ≤ upper and lower < upper "
                         "(holding the input is always allowed)", field="du_bounds")
    return lo, hi


def interval(pair, name: str, what: str) -> tuple:
    """(lower, upper) as two float arrays of one length, lower ≤ upper, no NaN."""
    try:
        lo, hi = (np.asarray(b, dtype=float).reshape(-1) for b in pair)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be (lower, upper), two arrays of numbers (±inf where absent)",
                         field=name) from None
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
        raise NotFiniteError(f"{name} must not contain NaN (use ±inf where absent)", field=name)
    if lo.size != hi.size:
        raise DimensionError(f"{name}: {lo.size} lower and {hi.size} upper values; give one of each per "
                             f"{what}", field=name)
    if np.any(lo > hi):     # (lower = upper is an equality: meaningful, e.g. a terminal state)
        raise InputError(f"{name}: lower {lo} must be ≤ upper {hi}", field=name)
    return lo, hi


def checked_matrix(raw, name: str) -> np.ndarray:
    """A weight given as a matrix or its diagonal: finite, symmetric, positive semidefinite."""
    try:
        M = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a matrix or a diagonal of numbers, got {raw!r}",
                         field=name) from None
    if not np.all(np.isfinite(M)):
        raise NotFiniteError(f"{name} must be finite", field=name)
    if M.ndim == 1:
        if np.any(M < 0):
            raise InputError(f"{name}: a diagonal weight must be ≥ 0, got {M}", field=name)
        return M
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise DimensionError(f"{name} must be a square matrix or a diagonal, got shape {M.shape}", field=name)
    scale = max(1.0, float(np.max(np.abs(M))))
    if np.max(np.abs(M - M.T)) > 1e-9 * scale:
        raise InputError(f"{name} must be symmetric", field=name)
    M = 0.5 * (M + M.T)
    if np.linalg.eigvalsh(M).min() < -1e-10 * scale:
        raise InputError(f"{name} must be positive semidefinite (smallest eigenvalue "
                         f"{np.linalg.eigvalsh(M).min():.3g})", field=name)
    return M
