"""Measured input/output data: :class:`IOData` and :func:`load_data`.

A record of one input u and one output y sampled every ``Ts`` seconds, from one or more
experiments. Experiments merged into one record keep their boundaries (``starts``): the
identification criterion restarts its predictor at each one, so no transient is invented
where one experiment ends and the next begins (MATLAB's ``merge`` of iddata objects).

Files: CSV with a header line, NumPy ``.npz``, MATLAB ``.mat`` (v5/v7; the common case is
an iddata exported as ``u``, ``y`` and ``Ts``), or a pandas DataFrame. Column headers may
carry units as ``name [unit]`` or ``name (unit)``.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from idmpc.errors import DimensionError, InputError, UnsupportedError
from idmpc.identification.readers import READERS, read_columns, register_reader

__all__ = ["READERS", "IOData", "load_data", "register_reader"]

# A time column is uniform when every step is within this fraction of the median step
# (CSV writers round times to ~10 significant digits; a dropped sample is a 100 % jump).
_UNIFORM_TOL = 1e-6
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


@dataclass(frozen=True, eq=False)
class IOData:
    """Input/output samples of one or more experiments.

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input and output samples (finite, equal lengths).
    Ts : float
        Sampling period [s] (1 for data given in samples).
    input_name, output_name : str
        Names for reports and figures.
    input_unit, output_unit : str
        Units for figure axes ("" when unknown).
    t0 : float
        Time of the first sample [s].
    starts : tuple of int
        Index of the first sample of each experiment, ``(0,)`` for one experiment.
    offsets : tuple of float
        (u, y) levels removed by :meth:`detrend` (zeros if none), to add back.
    source : str
        Where the data came from (a file name), for messages.
    """

    u: np.ndarray
    y: np.ndarray
    Ts: float = 1.0
    input_name: str = "u"
    output_name: str = "y"
    input_unit: str = ""
    output_unit: str = ""
    t0: float = 0.0
    starts: tuple = (0,)
    offsets: tuple = (0.0, 0.0)
    source: str = ""

    def __post_init__(self):
        where = f"{self.source}: " if self.source else ""
        u = _column(self.u, self.input_name, where)
        y = _column(self.y, self.output_name, where)
        if u.size != y.size:
            raise DimensionError(f"{where}input {self.input_name!r} has {u.size} samples but output "
                                 f"{self.output_name!r} has {y.size}; they must be equal")
        if u.size < 2:
            raise InputError(f"{where}need at least 2 samples, got {u.size}")
        Ts = float(self.Ts)
        if not (np.isfinite(Ts) and Ts > 0):
            raise InputError(f"{where}Ts must be a finite sampling period > 0 [s], got {self.Ts!r}",
                             field="Ts")
        starts = tuple(int(s) for s in self.starts)
        if not starts or starts[0] != 0 or any(b <= a for a, b in pairwise(starts)) \
                or starts[-1] >= u.size:
            raise InputError(f"{where}starts must begin at 0 and increase within the {u.size} samples, "
                             f"got {starts}", field="starts")
        for name, arr in (("u", u), ("y", y)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "Ts", Ts)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "offsets", tuple(float(v) for v in self.offsets))

    # ------------------------------------------------------------------ facts
    def __len__(self) -> int:
        return int(self.u.size)

    @property
    def n_experiments(self) -> int:
        """How many experiments the record holds."""
        return len(self.starts)

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], shape (N,) (each experiment restarts at t0)."""
        t = np.empty(len(self))
        for a, b in self._bounds():
            t[a:b] = self.t0 + self.Ts * np.arange(b - a)
        return t

    def _bounds(self) -> list[tuple[int, int]]:
        ends = [*self.starts[1:], len(self)]
        return list(zip(self.starts, ends, strict=True))

    def experiments(self) -> list[IOData]:
        """The experiments as separate records."""
        return [dataclasses.replace(self, u=self.u[a:b], y=self.y[a:b], starts=(0,))
                for a, b in self._bounds()]

    def segments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(y, u) of each experiment, in order: what the identification criterion sums over."""
        return [(self.y[a:b], self.u[a:b]) for a, b in self._bounds()]

    # ---------------------------------------------------------------- editing
    def __getitem__(self, index) -> IOData:
        """Samples ``index`` (a slice with step 1) of the record, boundaries kept."""
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise InputError("IOData takes a slice with step 1, e.g. data[100:500]; resample the "
                             "signals yourself for another sampling period")
        a, b, _ = index.indices(len(self))
        if b - a < 2:
            raise InputError(f"the slice [{index.start}:{index.stop}] leaves {max(b - a, 0)} samples; "
                             "need at least 2")
        starts = sorted({0, *(s - a for s in self.starts if a < s < b)})
        first = max(s for s in self.starts if s <= a)
        return dataclasses.replace(self, u=self.u[a:b], y=self.y[a:b], starts=tuple(starts),
                                   t0=self.t0 + self.Ts * (a - first))

    def detrend(self, kind: str = "constant") -> IOData:
        """Remove each experiment's mean ("constant") or straight line ("linear").

        The removed means of the first experiment are kept in ``offsets`` (a linear
        trend has no single level to add back). Identification assumes signals that
        vary around zero: the models have no constant term.
        """
        if kind not in ("constant", "linear"):
            raise InputError(f"detrend kind must be 'constant' or 'linear', got {kind!r}", field="kind")
        from scipy.signal import detrend as _detrend

        u, y = self.u.copy(), self.y.copy()
        for a, b in self._bounds():
            u[a:b] = _detrend(self.u[a:b], type=kind)
            y[a:b] = _detrend(self.y[a:b], type=kind)
        a, b = self._bounds()[0]
        offsets = (float(np.mean(self.u[a:b])), float(np.mean(self.y[a:b])))
        return dataclasses.replace(self, u=u, y=y, offsets=offsets)

    def merge(self, *others: IOData) -> IOData:
        """This record followed by ``others`` as separate experiments (same Ts and names)."""
        parts = [self, *others]
        for other in others:
            if not isinstance(other, IOData):
                raise InputError(f"merge takes IOData records, got {type(other).__name__}")
            if abs(other.Ts - self.Ts) > _UNIFORM_TOL * self.Ts:
                raise InputError(f"cannot merge data sampled at Ts = {other.Ts:g} s"
                                 f"{' (' + other.source + ')' if other.source else ''} with Ts = "
                                 f"{self.Ts:g} s; resample one of them first")
        starts, n = [], 0
        for p in parts:
            starts += [n + s for s in p.starts]
            n += len(p)
        return dataclasses.replace(self, u=np.concatenate([p.u for p in parts]),
                                   y=np.concatenate([p.y for p in parts]), starts=tuple(starts),
                                   source=" + ".join(p.source for p in parts if p.source))

    def __repr__(self) -> str:
        exp = f", {self.n_experiments} experiments" if self.n_experiments > 1 else ""
        src = f" from {self.source}" if self.source else ""
        return (f"IOData({self.output_name} ← {self.input_name}, N = {len(self)}, Ts = {self.Ts:g} s"
                f"{exp}{src})")


def _column(values, name: str, where: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}variable {name!r} is not numeric ({exc})", field=name) from None
    arr = np.squeeze(arr) if arr.ndim > 1 else arr
    if arr.ndim != 1:
        raise DimensionError(f"{where}variable {name!r} must be one signal (a vector), got shape "
                             f"{np.shape(values)}; idmpc's models are single-input single-output",
                             field=name)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InputError(f"{where}variable {name!r} has {bad.size} missing or non-finite values "
                         f"(first at sample {bad[0]}); fill or cut them (data[a:b]) before identifying",
                         field=name)
    return arr.copy()


_UNIT = re.compile(r"^\s*(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")


def _split_unit(header: str) -> tuple[str, str]:
    """'u [V]' → ('u', 'V'); 'u' → ('u', '')."""
    m = _UNIT.match(header)
    if m and m.group("name"):
        return m.group("name"), (m.group("u1") or m.group("u2") or "").strip()
    return header.strip(), ""


def _channel(wanted, what: str, where: str):
    """One channel's name from ``wanted``: a name, a one-element list, or a comma string."""
    if wanted is None:
        return None
    if isinstance(wanted, str):
        parts = [p.strip() for p in wanted.split(",")] if "," in wanted else [wanted]
    elif isinstance(wanted, list | tuple) and all(isinstance(w, str) for w in wanted):
        parts = list(wanted)
    else:
        raise InputError(f"{where}{what} must name a column (a string, a list of names or 'a,b'), "
                         f"got {type(wanted).__name__} {wanted!r}", field=what)
    if not all(parts):
        raise InputError(f"{where}{what} = {wanted!r} has an empty column name; name the column",
                         field=what)
    if len(parts) != 1:
        role = {"u": "input", "y": "output"}.get(what, what)
        raise UnsupportedError(f"{where}{what} = {wanted!r} names {len(parts)} {role} channels; idmpc's "
                               f"linear models and identification take one {role}: pass one name",
                               field=what)
    return parts[0]


def _pick(columns: dict, wanted, what: str, where: str, default_names) -> tuple[str, np.ndarray, str]:
    """Column ``wanted`` (a name, a name without its unit, a struct's field without the
    struct's name, or None for a default name)."""
    wanted = wanted if what == "time" else _channel(wanted, what, where)
    plain = {_split_unit(k)[0]: k for k in columns}
    fields: dict = {}
    for k in columns:   # 'data.u' of a .mat struct answers to 'u' when no other struct has a u
        if "." in k:
            fields.setdefault(_split_unit(k.rsplit(".", 1)[1])[0], []).append(k)
    names = [wanted] if wanted is not None else list(default_names)
    for n in names:
        key = n if n in columns else plain.get(n)
        if key is None and len(fields.get(n, ())) == 1:
            key = fields[n][0]
        if key is not None:
            name, unit = _split_unit(key)
            name, unit = _struct_name(columns, key, what, name, unit)
            return name, columns[key], unit
    avail = ", ".join(repr(k) for k in columns) or "none"
    role = {"u": "input", "y": "output"}.get(what, what)
    asked = repr(wanted) if wanted is not None else " or ".join(repr(n) for n in default_names)
    raise InputError(f"{where}no variable {asked} for the {role}; the file has {avail}. Pass "
                     f"{what}=NAME with one of them", field=what)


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
    name, unit = _split_unit(key)
    return name.strip().lower() in _TIME_NAMES or (bool(unit) and unit.strip().lower() in _TIME_UNITS)


def _seconds(key: str, where: str) -> float:
    """Seconds per unit of time column ``key`` ('time [ms]' → 1e-3; no unit: seconds)."""
    unit = _split_unit(key)[1].strip()
    if unit.lower() not in _TIME_UNITS and unit not in _TIME_UNITS:
        raise InputError(f"{where}time column {key!r} has the unit {unit!r}, which is not a time unit; "
                         "write s, ms, us, min or h (or pass time= and Ts=)", field="time")
    return _TIME_UNITS.get(unit, _TIME_UNITS.get(unit.lower()))


def _time_step(t: np.ndarray, name: str, where: str) -> tuple[float, float]:
    """(t0, Ts) of a uniform time column (in its own unit); an error naming the first
    irregular sample."""
    t = _column(t, name, where)
    if t.size < 2:
        raise InputError(f"{where}time column {name!r} needs at least 2 samples")
    dt = np.diff(t)
    Ts = float(np.median(dt))
    if not Ts > 0:
        raise InputError(f"{where}time column {name!r} does not increase (median step {Ts:g})", field=name)
    off = np.flatnonzero(np.abs(dt - Ts) > _UNIFORM_TOL * Ts)
    if off.size:
        k = int(off[0])
        raise InputError(f"{where}time column {name!r} is not uniform: step {dt[k]:g} between samples "
                         f"{k} and {k + 1} (t = {t[k]:g}, {t[k + 1]:g}) against Ts = {Ts:g}; idmpc needs "
                         "uniformly sampled data (split the record at gaps and merge the parts)",
                         field=name)
    # the mean step, not the median: rounding in the file's times averages out
    return float(t[0]), float((t[-1] - t[0]) / (t.size - 1))


def _from_frame(frame, where: str) -> tuple[dict, np.ndarray | None, str]:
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
    if _split_unit(label)[0].lower() in _COUNTERS:
        return cols, None, label
    return cols, index.to_numpy(dtype=float) * (_seconds(label, where) if label != "index" else 1.0), label


def _time_column(cols: dict, time, picked, t_index, index_label: str, where: str):
    """(its key or None, t0 [s], Ts [s] or None) of the data's time: the column ``time``,
    else the first column (not u or y) named or united as a time, else the frame's index.
    A sample counter gives t0 = 0 and no period."""
    if time is not None:
        key = _pick(cols, time, "time", where, ())[0]
        key = next(k for k in cols if _split_unit(k)[0] == key or k == time)
    else:
        key = next((k for k in cols if not any(cols[k] is p for p in picked) and np.size(cols[k]) > 1
                    and _is_time(k)), None)
    if key is None:
        return (None, *_time_step(t_index, index_label, where)) if t_index is not None else (None, 0.0, None)
    t0, step = _time_step(cols[key], key, where)      # (a counter must be uniform too)
    if _split_unit(key)[0].lower() in _COUNTERS:     # its step is 1 sample, not a period
        return key, 0.0, None
    scale = _seconds(key, where)
    return key, t0 * scale, step * scale


def _file_period(cols: dict, where: str) -> tuple[float | None, str]:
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


def load_data(source, *, u: str | None = None, y: str | None = None, Ts: float | None = None,
              time: str | None = None) -> IOData:
    """Read input/output data from a file or a pandas DataFrame.

    Parameters
    ----------
    source : str, Path or pandas.DataFrame
        A ``.csv`` file with a header line, a ``.npz``, a ``.mat`` file, or a DataFrame
        (a numeric or datetime index is its time).
    u, y : str or list of str, optional
        Names of the input and output columns/variables (a unit in brackets may be left
        out: ``u="voltage"`` finds ``"voltage [V]"``; a .mat struct's field may be named
        without the struct: ``u`` finds ``data.u``). A one-element list or a comma string
        is accepted; several channels are refused by name (the linear models are SISO).
        Default: ``u``/``y`` (also ``input``/``output``).
    Ts : float, optional
        Sampling period [s]. Default: the file's ``Ts`` variable, else the step of its
        time column, else 1 (samples). Given together with a time column, both must agree.
    time : str, optional
        Name of the time column. Default: a column named ``t``, ``time``, ``timestamp``…
        or any column whose unit is a time unit (``time (s)``, ``t [ms]``, ``clock [min]``:
        s, ms, us, ns, min, h; no unit: seconds). Whatever its name, a time column must be
        uniform (a dropped sample is an error naming it). A ``sample`` column counts
        samples (Ts then comes from ``Ts=`` or defaults to 1).

    Returns
    -------
    IOData

    Raises
    ------
    InputError
        Naming the file and the variable: a missing column (with the ones available),
        unequal lengths, NaNs, a non-uniform time column, a Ts that contradicts it.
    """
    if hasattr(source, "columns") and hasattr(source, "index"):
        where = "DataFrame"
        cols, t_index, index_label = _from_frame(source, where + ": ")
    else:
        path = Path(source)
        where = str(path)
        if not path.exists():
            raise InputError(f"{path}: no such file", field="data")
        suffix = path.suffix.lower()
        if suffix not in READERS:
            raise InputError(f"{path}: unknown data format {suffix!r}; use "
                             f"{', '.join(sorted(READERS))} (or register_reader), or pass a pandas "
                             "DataFrame", field="data")
        cols = read_columns(READERS[suffix], path)
        t_index, index_label = None, "index"
    prefix = f"{where}: "
    u_name, u_val, u_unit = _pick(cols, u, "u", prefix, ("u", "input"))
    y_name, y_val, y_unit = _pick(cols, y, "y", prefix, ("y", "output"))
    ts_file, ts_key = _file_period(cols, prefix)
    time_key, t0, ts_time = _time_column(cols, time, (u_val, y_val), t_index, index_label, prefix)
    candidates = [(v, what) for v, what in ((Ts, "Ts="), (ts_file, f"the file's {ts_key}"),
                                            (ts_time, f"the time column {time_key or index_label!r}"))
                  if v is not None]
    period = candidates[0][0] if candidates else 1.0
    for v, what in candidates[1:]:
        if abs(v - period) > 1e-6 * period:
            raise InputError(f"{prefix}{candidates[0][1]} says Ts = {period:g} s but {what} says {v:g} s; "
                             "they must agree", field="Ts")
    return IOData(u_val, y_val, Ts=period, input_name=u_name, output_name=y_name, input_unit=u_unit,
                  output_unit=y_unit, t0=t0, source=where)
