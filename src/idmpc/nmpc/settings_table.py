"""The nonlinear MPC's settings as a table (a scenario's ``[mpc]``): the one translation
between :class:`~idmpc.nmpc.settings.NMPCSettings` and the keys a TOML file writes.

Every field of the settings is a key of the same name, read and checked by the settings
themselves. A table cannot hold pairs of arrays or a tuple of matrices as readably as
Python can, so four settings are written as separate keys (:data:`SPLIT_KEYS`): the state
bounds as ``x_lower``/``x_upper``, the general rows as ``C``, ``D``, ``c_lower``,
``c_upper``, and so on; a given terminal weight is ``P``. The target and an output
reference are not in the table: they are the task's (the scenario passes them).

Errors name the table's key (``x_upper``, not ``x_bounds``), so a scenario reports them
under ``mpc.<key>``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from idmpc._checks import unknown_key_message
from idmpc.errors import InputError, message_body
from idmpc.nmpc.settings import NMPCSettings, check_sizes

__all__ = ["FROM_TASK", "SPLIT_KEYS", "settings_from_table", "settings_table", "table_key", "table_keys"]

#: The settings a table writes as separate keys: setting → its keys, in the setting's order
#: (a missing side of a bound is ±inf; a missing C or D is zeros).
SPLIT_KEYS = {
    "x_bounds": ("x_lower", "x_upper"),
    "terminal_bounds": ("terminal_lower", "terminal_upper"),
    "output_bounds": ("output_lower", "output_upper"),
    "constraints": ("C", "D", "c_lower", "c_upper"),
}
#: Settings the table does not hold: the scenario's task gives them.
FROM_TASK = ("target", "output_reference")
#: The residual weight each cost matrix replaces (give one of the pair).
_MATRIX_FOR = {"Q": "state_weight", "R": "input_weight", "P": "terminal"}


def table_keys() -> tuple[str, ...]:
    """Every key an [mpc] table may hold (the settings' fields, split as :data:`SPLIT_KEYS`
    says, and ``P``).

    Returns
    -------
    tuple of str
    """
    keys = []
    for f in dataclasses.fields(NMPCSettings):
        if f.name in FROM_TASK:
            continue
        keys.extend(SPLIT_KEYS.get(f.name, (f.name,)))
    return (*keys, "P")


def _fail(key: str, msg: str):
    raise InputError(f"{key}: {msg}", field=key)


def _rows(value, key: str, *, diagonal: bool) -> np.ndarray:
    """A matrix written as rows; with ``diagonal`` a flat list or a single row is the diagonal."""
    if isinstance(value, list | tuple) and value and all(isinstance(r, list | tuple) for r in value):
        if diagonal and len(value) == 1:
            return np.asarray(value[0], dtype=object)
        lengths = {len(r) for r in value}
        if len(lengths) > 1:
            _fail(key, f"rows of one length make a matrix, got lengths {sorted(lengths)}"
                  + (" (or one row: the diagonal)" if diagonal else ""))
    return np.asarray(value, dtype=object)


def _side(table: dict, key: str, size: int, fill: float):
    value = table.get(key)
    return np.full(size, fill) if value is None else value


def _numbers(value, key: str, *, inf_ok: bool) -> None:
    """Each key of a split setting checked alone, so its errors name it (not its partner)."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _fail(key, f"must be an array of numbers, got {value!r}")
    if np.any(np.isnan(v)):
        _fail(key, "must not contain NaN" + (" (±inf where a side is absent)" if inf_ok else ""))
    if not inf_ok and not np.all(np.isfinite(v)):
        _fail(key, "must be finite")


def _joined(setting: str, table: dict, n: int, m: int):
    """One split setting from its keys (None when none of them is given)."""
    keys = SPLIT_KEYS[setting]
    if all(table.get(k) is None for k in keys):
        return None
    for key in keys:
        value = table.get(key)
        if value is None:
            continue
        if key in ("C", "D"):
            if (not isinstance(value, list | tuple) or not value
                    or not all(isinstance(r, list | tuple) and r for r in value)):
                _fail(key, f"must be the rows of a matrix (a list of lists of numbers), got {value!r}")
        elif not isinstance(value, list | tuple) or not value:
            _fail(key, f"must be a non-empty array of numbers (±inf where a side is absent), got {value!r}")
        else:
            _numbers(value, key, inf_ok=True)
    if setting != "constraints":
        lo, hi = keys
        for key in keys:
            value = table.get(key)
            if value is not None and setting != "output_bounds" and len(value) != n:
                _fail(key, f"must have {n} entries (one per state), got {len(value)}")
        size = len(table.get(lo) or table.get(hi))      # (each a non-empty list by now)
        return _side(table, lo, size, -np.inf), _side(table, hi, size, np.inf)
    C, D, lo, hi = (table.get(k) for k in keys)
    if C is None and D is None:
        _fail(keys[2] if lo is not None else keys[3], "general constraints c_lower ≤ C x + D u ≤ c_upper "
              "need C or D (the rows)")
    if lo is None and hi is None:
        _fail("C" if C is not None else "D", "general constraints c_lower ≤ C x + D u ≤ c_upper need "
              "c_lower or c_upper (the sides)")
    C = None if C is None else _rows(C, "C", diagonal=False)
    D = None if D is None else _rows(D, "D", diagonal=False)
    for key, value in (("C", C), ("D", D)):
        if value is not None:
            _numbers(value, key, inf_ok=False)
    r = len(C if C is not None else D)
    C = np.zeros((r, n)) if C is None else C
    D = np.zeros((r, m)) if D is None else D
    return C, D, _side(table, "c_lower", r, -np.inf), _side(table, "c_upper", r, np.inf)


def _key_of(setting: str, given: set) -> str:
    """The table key an error about ``setting`` names: the first of its keys the table gave."""
    if setting == "terminal" and "P" in given:
        return "P"
    keys = SPLIT_KEYS.get(setting)
    if keys is None:
        return setting
    return next((k for k in keys if k in given), keys[0])


def table_key(setting: str, settings: NMPCSettings | None = None) -> str:
    """The table key that writes ``setting`` (an error's field) of ``settings``.

    Parameters
    ----------
    setting : str
        A field of the settings, possibly dotted (``osqp.rho``).
    settings : NMPCSettings, optional
        The settings (a terminal matrix is the key ``P``; a bound names the side that is
        set).

    Returns
    -------
    str
    """
    head, dot, rest = setting.partition(".")
    given = set()
    if settings is not None:
        table = settings_table(settings)
        given = {k for k, v in table.items() if not (isinstance(v, list) and v and all(
            isinstance(x, float) and np.isinf(x) for x in v))}
    return _key_of(head, given) + dot + rest


def settings_from_table(table: dict, plant, *, target, output_reference=None, extra=()) -> NMPCSettings:
    """The MPC settings of a table (a scenario's ``[mpc]``), checked against the plant.

    Parameters
    ----------
    table : dict
        The keys of :func:`table_keys` (each optional but the weights and ``Ts``).
    plant : Plant
        The controller's plant: the sizes of the bounds, and every per-state, per-input
        and per-output setting checked against it (:func:`~idmpc.nmpc.settings.check_sizes`).
    target : array_like, shape (n,)
        x_ref.
    output_reference : callable, optional
        t [s] ↦ y_ref(t).
    extra : sequence of str
        Other keys the caller reads from the same table (suggested for a misspelt key,
        never passed to the settings).

    Returns
    -------
    NMPCSettings

    Raises
    ------
    InputError
        Naming the table's key (``field``) and the fix.
    """
    if not isinstance(table, dict):
        raise InputError(f"must be a table of MPC settings, got {type(table).__name__}", field="")
    valid = table_keys()
    table = {k: v for k, v in table.items() if k not in extra}
    for key in table:
        if key not in valid:
            _fail(key, unknown_key_message(key, [*valid, *extra]))
    for matrix, residual in _MATRIX_FOR.items():
        if table.get(matrix) is not None and table.get(residual) is not None:
            _fail(residual, f"does not apply with {matrix} given (the cost's matrix replaces it); remove it")
    given = {k for k, v in table.items() if v is not None}
    kwargs = {k: v for k, v in table.items() if k not in {k for ks in SPLIT_KEYS.values() for k in ks}
              and k != "P" and v is not None}
    for name in ("Q", "R"):
        if name in kwargs:
            kwargs[name] = _rows(kwargs[name], name, diagonal=True)
    if "S" in kwargs:
        kwargs["S"] = _rows(kwargs["S"], "S", diagonal=False)
    if table.get("P") is not None:
        P = _rows(table["P"], "P", diagonal=True)
        kwargs["terminal"] = np.diag(P) if P.ndim == 1 else P
    for setting in SPLIT_KEYS:
        value = _joined(setting, table, plant.n, plant.m)
        if value is not None:
            kwargs[setting] = value
    if "wrap" in kwargs and isinstance(kwargs["wrap"], list):
        kwargs["wrap"] = tuple(kwargs["wrap"])
    if "osqp" in kwargs and isinstance(kwargs["osqp"], dict):
        kwargs["osqp"] = {"check_termination": 5, **kwargs["osqp"]}   # (NMPCSettings' default kept)
    try:
        settings = NMPCSettings(target=target, output_reference=output_reference, **kwargs)
        check_sizes(plant, settings)
    except (TypeError, ValueError) as exc:
        f = getattr(exc, "field", None) or ""
        head, dot, rest = f.partition(".")
        key = _key_of(head, given) + dot + rest if f else ""
        body = message_body(exc)
        raise InputError(f"{key}: {body}" if key else body, field=key) from None
    return settings


def _plain(value):
    """A setting's value as TOML writes it (arrays as lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def settings_table(settings: NMPCSettings) -> dict:
    """The table that :func:`settings_from_table` reads back into ``settings`` (the task's
    target and reference left out; settings that are not set left out).

    Parameters
    ----------
    settings : NMPCSettings

    Returns
    -------
    dict
        Plain lists and numbers (±inf where a bound is absent).
    """
    out = {}
    for f in dataclasses.fields(NMPCSettings):
        value = getattr(settings, f.name)
        if f.name in FROM_TASK or value is None:
            continue
        if f.name in SPLIT_KEYS:
            for key, part in zip(SPLIT_KEYS[f.name], value, strict=True):
                out[key] = _plain(part)
        elif f.name == "terminal" and isinstance(value, np.ndarray):
            out["P"] = value.tolist()
        else:
            out[f.name] = _plain(value)
    return out
