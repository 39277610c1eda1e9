"""Which columns of a data file are the inputs, the outputs and the time, and what the
sampling period is: one set of rules for every format (:mod:`idmpc.identification.readers`
turns a file into columns; :func:`~idmpc.identification.data.load_data` applies these).

Headers may carry units as ``name [unit]`` or ``name (unit)``; a .mat struct's fields
are columns ``struct.field``; time columns are recognized by name or by a time unit.
"""

from __future__ import annotations

import re

import numpy as np

from idmpc.errors import DimensionError, InputError

__all__ = ["UNIFORM_TOL", "file_period", "frame_columns", "pick_channels", "split_unit", "time_column"]

# A time column is uniform when every step is within this fraction of the median step
# (CSV writers round times to ~10 significant digits; a dropped sample is a 100 % jump).
UNIFORM_TOL = 1e-6
# Names (without a unit) that make a column the time; any column whose unit is a time
# unit is one too ("clock [ms]"). A sample counter counts samples, not seconds.
_TIME_NAMES = ("t", "time", "times", "timestamp", "seconds", "sec", "sample", "samples")
_COUNTERS = ("sample", "samples", "k", "n")
# Time units → seconds.
_TIME_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
               "ms": 1e-3, "msec": 1e-3, "millisecond": 1e-3, "milliseconds": 1e-3,
               "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "microseconds": 1e-6, "ns": 1e-9,
               "min": 60.0, "mins": 60.0, "minute": 60.0, "minutes": 60.0,
               "h": 3600.0, "hr": 3600.0, "hrs": 3600.0, "hour": 3600.0, "hours": 3600.0}
# Struct fields of an exported iddata that name its channels.
_NAME_FIELDS = {"u": ("InputName", "InputUnit"), "y": ("OutputName", "OutputUnit")}


_UNIT = re.compile(r"^\s*(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")


def split_unit(header: str) -> tuple[str, str]:
    """'u [V]' → ('u', 'V'); 'u' → ('u', '')."""
    m = _UNIT.match(header)
    if m and m.group("name"):
        return m.group("name"), (m.group("u1") or m.group("u2") or "").strip()
    return header.strip(), ""


def _channels(wanted, what: str, where: str) -> list[str] | None:
    """The channel names in ``wanted``: a name, a list of names, or a comma string."""
    if wanted is None:
        return None
    if isinstance(wanted, str):
        parts = [p.strip() for p in wanted.split(",")] if "," in wanted else [wanted]
    elif isinstance(wanted, list | tuple) and wanted and all(isinstance(w, str) for w in wanted):
        parts = [w.strip() for w in wanted]
    else:
        raise InputError(f"{where}{what} must name a column (a string, a list of names or 'a,b'), "
                         f"got {type(wanted).__name__} {wanted!r}", field=what)
    if not all(parts):
        raise InputError(f"{where}{what} = {wanted!r} has an empty column name; name the column",
                         field=what)
    if len(set(parts)) != len(parts):
        raise InputError(f"{where}{what} = {wanted!r} names a column twice", field=what)
    return parts


def _key(columns: dict, name: str) -> str | None:
    """The column answering to ``name``: itself, itself without its unit, or a struct's
    field without the struct's name (when one struct only has it)."""
    if name in columns:
        return name
    plain = {split_unit(k)[0]: k for k in columns}
    if name in plain:
        return plain[name]
    fields = [k for k in columns if "." in k and split_unit(k.rsplit(".", 1)[1])[0] == name]
    return fields[0] if len(fields) == 1 else None


_NUMBERED = re.compile(r"^(?P<stem>[A-Za-z]+)_?(?P<k>[0-9]+)$")


def _numbered(columns: dict, stems) -> list[str]:
    """Columns ``u1, u2, …`` (or ``u_1 …``) of the first stem that has any, in numeric order."""
    for stem in stems:
        found = []
        for k in columns:
            m = _NUMBERED.match(split_unit(k.rsplit(".", 1)[-1])[0])
            if m and m.group("stem") == stem:
                found.append((int(m.group("k")), k))
        if found:
            return [k for _, k in sorted(found)]
    return []


def _pick(columns: dict, wanted, what: str, where: str, default_names) -> tuple[str, np.ndarray, str]:
    """One column ``wanted`` (the time column)."""
    key = _key(columns, wanted)
    if key is None:
        avail = ", ".join(repr(k) for k in columns) or "none"
        raise InputError(f"{where}no variable {wanted!r} for the {what}; the file has {avail}. Pass "
                         f"{what}=NAME with one of them", field=what)
    name, unit = split_unit(key)
    return name, columns[key], unit


def pick_channels(columns: dict, wanted, what: str, where: str, default_names):
    """(names, values (N,) or (N, k), units) of the channels ``wanted`` (names, or None:
    the default names, else the numbered columns ``u1, u2 …``). A matrix variable (a .mat
    or .npz ``u`` with one column per channel) gives all its columns."""
    asked = _channels(wanted, what, where)
    keys = [_key(columns, n) for n in (asked or default_names)]
    if asked is None:
        found = next((k for k in keys if k is not None), None)
        keys = [found] if found is not None else _numbered(columns, default_names)
    missing = [n for n, k in zip(asked or (), keys, strict=False) if k is None]
    if missing or not keys:
        avail = ", ".join(repr(k) for k in columns) or "none"
        role = {"u": "input", "y": "output"}.get(what, what)
        shown = (repr(missing[0]) if missing else
                 " or ".join(repr(n) for n in default_names) + f" (or {default_names[0]}1, "
                 f"{default_names[0]}2, …)")
        raise InputError(f"{where}no variable {shown} for the {role}; the file has {avail}. Pass "
                         f"{what}=NAME (or a list of names) with some of them", field=what)
    role = {"u": "input", "y": "output"}.get(what, what)
    for key in keys:
        if _is_time(key) and np.size(columns[key]) > 1:
            # a clock is not a signal: as a channel it is a ramp every model would "explain"
            raise InputError(f"{where}column {key!r} is the record's time (by its name or unit) and "
                             f"cannot be an {role}; name the {role} columns (if it really is a signal, "
                             "rename it)", field=what)
    names, values, units = [], [], []
    for key in keys:
        name, unit = split_unit(key)
        name, unit = _struct_name(columns, key, what, name, unit)
        v = np.asarray(columns[key])
        if v.ndim == 2 and min(v.shape) > 1:    # one variable holding several channels
            cols = v if v.shape[0] >= v.shape[1] else v.T
            label = _struct_names(columns, key, what, cols.shape[1])
            names += list(label or (f"{name}{i + 1}" for i in range(cols.shape[1])))
            values += list(cols.T)
            units += [unit] * cols.shape[1]
        else:
            names.append(name)
            values.append(v)
            units.append(unit)
    lengths = {np.size(v) for v in values}
    if len(lengths) != 1:
        raise DimensionError(f"{where}the {what} channels {names} have different lengths "
                             f"{[np.size(v) for v in values]}", field=what)
    stacked = values[0] if len(values) == 1 else np.column_stack([np.ravel(v) for v in values])
    return (names[0] if len(names) == 1 else tuple(names), stacked,
            units[0] if len(units) == 1 else tuple(units), keys)


def _struct_names(columns: dict, key: str, what: str, count: int) -> tuple[str, ...] | None:
    """A .mat iddata struct's InputName (OutputName) list for its matrix u (y)."""
    if "." not in key or what not in _NAME_FIELDS:
        return None
    v = columns.get(f"{key.rsplit('.', 1)[0]}.{_NAME_FIELDS[what][0]}")
    names = [str(x) for x in np.ravel(v)] if v is not None else []
    return tuple(names) if len(names) == count and all(names) else None


def _struct_name(columns: dict, key: str, what: str, name: str, unit: str) -> tuple[str, str]:
    """A .mat iddata struct's InputName/InputUnit (OutputName/OutputUnit) for its u (y)."""
    if "." not in key or what not in _NAME_FIELDS:
        return name, unit
    struct = key.rsplit(".", 1)[0]
    label = []
    for f in _NAME_FIELDS[what]:
        v = columns.get(f"{struct}.{f}")
        v = v.item() if isinstance(v, np.ndarray) and v.size == 1 else v
        label.append(v if isinstance(v, str) and v.strip() else None)
    return label[0] or name, label[1] if label[1] is not None else unit


def _is_time(key: str) -> bool:
    name, unit = split_unit(key)
    return name.strip().lower() in _TIME_NAMES or (bool(unit) and unit.strip().lower() in _TIME_UNITS)


def _seconds(key: str, where: str) -> float:
    """Seconds per unit of time column ``key`` ('time [ms]' → 1e-3; no unit: seconds)."""
    unit = split_unit(key)[1].strip()
    if unit.lower() not in _TIME_UNITS and unit not in _TIME_UNITS:
        raise InputError(f"{where}time column {key!r} has the unit {unit!r}, which is not a time unit; "
                         "write s, ms, us, min or h (or pass time= and Ts=)", field="time")
    return _TIME_UNITS.get(unit, _TIME_UNITS.get(unit.lower()))


def _time_step(t: np.ndarray, name: str, where: str) -> tuple[float, float]:
    """(t0, Ts) of a uniform time column (in its own unit); an error naming the first
    irregular sample."""
    t = np.asarray(t, dtype=float).reshape(-1)
    if not np.all(np.isfinite(t)):
        raise InputError(f"{where}time column {name!r} has missing or non-finite values", field=name)
    if t.size < 2:
        raise InputError(f"{where}time column {name!r} needs at least 2 samples")
    dt = np.diff(t)
    Ts = float(np.median(dt))
    if not Ts > 0:
        raise InputError(f"{where}time column {name!r} does not increase (median step {Ts:g})", field=name)
    off = np.flatnonzero(np.abs(dt - Ts) > UNIFORM_TOL * Ts)
    if off.size:
        k = int(off[0])
        raise InputError(f"{where}time column {name!r} is not uniform: step {dt[k]:g} between samples "
                         f"{k} and {k + 1} (t = {t[k]:g}, {t[k + 1]:g}) against Ts = {Ts:g}; idmpc needs "
                         "uniformly sampled data (split the record at gaps and merge the parts)",
                         field=name)
    # the mean step, not the median: rounding in the file's times averages out
    return float(t[0]), float((t[-1] - t[0]) / (t.size - 1))


def frame_columns(frame, where: str) -> tuple[dict, np.ndarray | None, str]:
    """The columns of a DataFrame, its index as times [s] when it is a time (datetime,
    timedelta, or numeric and not a plain row counter), and the index's label."""
    cols = {str(c): frame[c].to_numpy() for c in frame.columns}
    index = frame.index
    label = str(index.name) if index.name is not None else "index"
    kind = getattr(getattr(index, "dtype", None), "kind", "O")    # tz-aware datetimes too
    if type(index).__name__ == "RangeIndex" or getattr(index, "nlevels", 1) > 1 or kind not in "Mmiuf":
        return cols, None, label
    if kind in "Mm":    # datetimes (with or without a time zone) and timedeltas
        elapsed = index - index[0] if kind == "M" else index
        return cols, np.asarray(elapsed.total_seconds(), dtype=float), label
    if split_unit(label)[0].lower() in _COUNTERS:
        return cols, None, label
    return cols, index.to_numpy(dtype=float) * (_seconds(label, where) if label != "index" else 1.0), label


def time_column(cols: dict, time, picked, t_index, index_label: str, where: str):
    """(its key or None, t0 [s], Ts [s] or None) of the data's time: the column ``time``,
    else the first column (not u or y) named or united as a time, else the frame's index.
    A sample counter gives t0 = 0 and no period."""
    if time is not None:
        key = _key(cols, time)
        if key is None:
            _pick(cols, time, "time", where, ())     # the error naming the columns there are
    else:
        key = next((k for k in cols if k not in picked and np.size(cols[k]) > 1
                    and _is_time(k)), None)
    if key is None:
        return (None, *_time_step(t_index, index_label, where)) if t_index is not None else (None, 0.0, None)
    t0, step = _time_step(cols[key], key, where)      # (a counter must be uniform too)
    if split_unit(key)[0].lower() in _COUNTERS:     # its step is 1 sample, not a period
        return key, 0.0, None
    scale = _seconds(key, where)
    return key, t0 * scale, step * scale


def file_period(cols: dict, where: str) -> tuple[float | None, str]:
    """The sampling period a file states (a scalar ``Ts``, ``ts`` or ``dt``, also as a
    struct's field, e.g. an exported iddata's ``data.Ts``), and the variable's name."""
    found = [(k, cols[k]) for k in cols
             if k.rsplit(".", 1)[-1] in ("Ts", "ts", "dt") and np.size(cols[k]) == 1]
    if not found:
        return None, ""
    key, value = found[0]
    try:
        period = float(np.asarray(value, dtype=float).ravel()[0])
    except (TypeError, ValueError):
        raise InputError(f"{where}{key} = {value!r} is not a sampling period [s]", field="Ts") from None
    if not (np.isfinite(period) and period > 0):
        raise InputError(f"{where}{key} = {period!r} must be a sampling period > 0 [s]", field="Ts")
    for other, v in found[1:]:
        if abs(float(np.asarray(v, dtype=float).ravel()[0]) - period) > 1e-9 * period:
            raise InputError(f"{where}{key} and {other} state different sampling periods", field="Ts")
    return period, key

