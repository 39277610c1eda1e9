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
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from idmpc.errors import DimensionError, InputError, UnsupportedError
from idmpc.identification.columns import UNIFORM_TOL, file_period, frame_columns, pick_channels, time_column
from idmpc.identification.readers import READERS, read_columns, register_reader

__all__ = ["READERS", "IOData", "load_data", "register_reader"]

@dataclass(frozen=True, eq=False)
class IOData:
    """Input/output samples of one or more experiments, with one or several channels.

    Parameters
    ----------
    u : array_like, shape (N,) or (N, nu)
        Input samples (finite): a vector for one input, one column per input otherwise.
    y : array_like, shape (N,) or (N, ny)
        Output samples (finite), as many rows as ``u``.
    Ts : float
        Sampling period [s] (1 for data given in samples).
    input_name, output_name : str or tuple of str
        Channel names for reports and figures: one per column (a single string for
        several columns is numbered: ``"u"`` → ``u1, u2``).
    input_unit, output_unit : str or tuple of str
        Units for figure axes ("" when unknown), one per column or one for all.
    t0 : float
        Time of the first sample [s].
    starts : tuple of int
        Index of the first sample of each experiment, ``(0,)`` for one experiment.
    offsets : tuple
        (u, y) levels removed by :meth:`detrend` (zeros if none), to add back: floats
        for one channel, tuples of floats per channel otherwise.
    source : str
        Where the data came from (a file name), for messages.

    Notes
    -----
    A one-channel record keeps ``u`` and ``y`` as vectors, as every SISO routine reads
    them; :attr:`U` and :attr:`Y` are always (N, channels) for multivariable code.
    """

    u: np.ndarray
    y: np.ndarray
    Ts: float = 1.0
    input_name: str | tuple = "u"
    output_name: str | tuple = "y"
    input_unit: str | tuple = ""
    output_unit: str | tuple = ""
    t0: float = 0.0
    starts: tuple = (0,)
    offsets: tuple = (0.0, 0.0)
    source: str = ""

    def __post_init__(self):
        where = f"{self.source}: " if self.source else ""
        u, u_names = _signal(self.u, self.input_name, "input_name", where)
        y, y_names = _signal(self.y, self.output_name, "output_name", where)
        if u.shape[0] != y.shape[0]:
            raise DimensionError(f"{where}input {_label(u_names)} has {u.shape[0]} samples but output "
                                 f"{_label(y_names)} has {y.shape[0]}; they must be equal")
        if u.shape[0] < 2:
            raise InputError(f"{where}need at least 2 samples, got {u.shape[0]}")
        Ts = float(self.Ts)
        if not (np.isfinite(Ts) and Ts > 0):
            raise InputError(f"{where}Ts must be a finite sampling period > 0 [s], got {self.Ts!r}",
                             field="Ts")
        starts = tuple(int(s) for s in self.starts)
        if not starts or starts[0] != 0 or any(b <= a for a, b in pairwise(starts)) \
                or starts[-1] >= u.shape[0]:
            raise InputError(f"{where}starts must begin at 0 and increase within the {u.shape[0]} "
                             f"samples, got {starts}", field="starts")
        for name, arr in (("u", u), ("y", y)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for field, names in (("input_name", u_names), ("output_name", y_names)):
            object.__setattr__(self, field, names[0] if len(names) == 1 else names)
        for field, count in (("input_unit", len(u_names)), ("output_unit", len(y_names))):
            units = _units(getattr(self, field), count, field, where)
            object.__setattr__(self, field, units[0] if count == 1 else units)
        object.__setattr__(self, "Ts", Ts)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "offsets", _offsets(self.offsets, len(u_names), len(y_names), where))

    # ------------------------------------------------------------------ facts
    def __len__(self) -> int:
        return int(self.u.shape[0])

    @property
    def nu(self) -> int:
        """Number of input channels."""
        return 1 if self.u.ndim == 1 else int(self.u.shape[1])

    @property
    def ny(self) -> int:
        """Number of output channels."""
        return 1 if self.y.ndim == 1 else int(self.y.shape[1])

    @property
    def U(self) -> np.ndarray:
        """Inputs, shape (N, nu), whatever the channel count."""
        return self.u.reshape(len(self), -1)

    @property
    def Y(self) -> np.ndarray:
        """Outputs, shape (N, ny), whatever the channel count."""
        return self.y.reshape(len(self), -1)

    @property
    def input_names(self) -> tuple[str, ...]:
        """One name per input channel."""
        return _as_tuple(self.input_name)

    @property
    def output_names(self) -> tuple[str, ...]:
        """One name per output channel."""
        return _as_tuple(self.output_name)

    @property
    def input_units(self) -> tuple[str, ...]:
        """One unit per input channel ("" when unknown)."""
        return _as_tuple(self.input_unit)

    @property
    def output_units(self) -> tuple[str, ...]:
        """One unit per output channel ("" when unknown)."""
        return _as_tuple(self.output_unit)

    def siso(self, what: str) -> IOData:
        """This record, checked to have one input and one output.

        Parameters
        ----------
        what : str
            What needs SISO data, for the message ("pem", "idmpc check" …).

        Returns
        -------
        IOData
            ``self``.

        Raises
        ------
        UnsupportedError
            Naming the channel counts and the multivariable routines to use instead.
        """
        if self.nu != 1 or self.ny != 1:
            where = f"{self.source}: " if self.source else ""
            raise UnsupportedError(
                f"{where}{what} takes one input and one output; these data have {self.nu} inputs "
                f"({', '.join(self.input_names)}) and {self.ny} outputs "
                f"({', '.join(self.output_names)}). Identify several channels with idmpc.n4sid, "
                "idmpc.pem_ss or idmpc.arx_mimo, or pick one channel of each: "
                "load_data(..., u=NAME, y=NAME)", field="data")
        return self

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
        """The experiments as separate records.

        Returns
        -------
        list of IOData
            One record per experiment.
        """
        return [dataclasses.replace(self, u=self.u[a:b], y=self.y[a:b], starts=(0,))
                for a, b in self._bounds()]

    def segments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(y, u) of each experiment, in order: what the identification criterion sums over.

        Returns
        -------
        list of (ndarray, ndarray)
            (y (N_e, ny), u (N_e, nu)) per experiment.
        """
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

        Parameters
        ----------
        kind : {"constant", "linear"}
            What to remove from each channel of each experiment.

        Returns
        -------
        IOData
            The detrended record.
        """
        if kind not in ("constant", "linear"):
            raise InputError(f"detrend kind must be 'constant' or 'linear', got {kind!r}", field="kind")
        from scipy.signal import detrend as _detrend

        u, y = self.u.copy(), self.y.copy()
        for a, b in self._bounds():
            u[a:b] = _detrend(self.u[a:b], type=kind, axis=0)
            y[a:b] = _detrend(self.y[a:b], type=kind, axis=0)
        a, b = self._bounds()[0]
        levels = [np.mean(v[a:b], axis=0) for v in (self.u, self.y)]
        offsets = tuple(float(v) if v.ndim == 0 else tuple(float(x) for x in v) for v in levels)
        return dataclasses.replace(self, u=u, y=y, offsets=offsets)

    def remove_levels(self, u, y) -> IOData:
        """Subtract known operating levels (the rig at rest before the experiment) and keep
        them in ``offsets``.

        Prefer this to :meth:`detrend` when the operating point is known: a record's mean is
        not the operating point when the plant is slow or the input's mean is not its rest
        value, and the difference is a constant no linear model can fit.

        Parameters
        ----------
        u : float or array_like, shape (nu,)
            Input levels.
        y : float or array_like, shape (ny,)
            Output levels.

        Returns
        -------
        IOData
        """
        where = f"{self.source}: " if self.source else ""
        levels = _offsets((u, y), self.nu, self.ny, where)
        du = np.asarray(levels[0], dtype=float)
        dy = np.asarray(levels[1], dtype=float)
        return dataclasses.replace(self, u=self.u - du, y=self.y - dy, offsets=levels)

    def merge(self, *others: IOData) -> IOData:
        """This record followed by ``others`` as separate experiments (same Ts and names).

        Parameters
        ----------
        others : IOData
            Records with the same Ts and channel names.

        Returns
        -------
        IOData
            One record of all experiments.
        """
        parts = [self, *others]
        for other in others:
            if not isinstance(other, IOData):
                raise InputError(f"merge takes IOData records, got {type(other).__name__}")
            if (other.nu, other.ny) != (self.nu, self.ny):
                raise DimensionError(f"cannot merge data with {other.nu} inputs and {other.ny} outputs"
                                     f"{' (' + other.source + ')' if other.source else ''} into data "
                                     f"with {self.nu} and {self.ny}; the channels must match")
            if abs(other.Ts - self.Ts) > UNIFORM_TOL * self.Ts:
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
        return (f"IOData({_label(self.output_names)} ← {_label(self.input_names)}, N = {len(self)}, "
                f"Ts = {self.Ts:g} s"
                f"{exp}{src})")


def _signal(values, names, field: str, where: str) -> tuple[np.ndarray, tuple[str, ...]]:
    """Samples as (N,) for one channel or (N, k) for k, finite, and one name per channel
    (a single name for k columns is numbered)."""
    label = names if isinstance(names, str) else field
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}variable {label!r} is not numeric ({exc})", field=label) from None
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim not in (1, 2):
        raise DimensionError(f"{where}variable {label!r} must be a vector (one channel) or a matrix "
                             f"with one column per channel, got shape {np.shape(values)}", field=label)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        # the channel of the first bad value by its own name (a record's column), not the field's
        column = label
        if arr.ndim == 2:
            j = int(bad[0][1])
            if isinstance(names, list | tuple) and len(names) == arr.shape[1]:
                column = names[j]
            elif isinstance(names, str):
                column = f"{names}{j + 1}"
        raise InputError(f"{where}variable {column!r} has {len(bad)} missing or non-finite values "
                         f"(first at sample {bad[0][0]}); fill them or cut the record around them "
                         "(data[a:b])", field=label)
    count = 1 if arr.ndim == 1 else arr.shape[1]
    if isinstance(names, str):
        out = (names,) if count == 1 else tuple(f"{names}{i + 1}" for i in range(count))
    elif isinstance(names, list | tuple) and all(isinstance(n, str) and n for n in names):
        out = tuple(names)
    else:
        raise InputError(f"{where}{field} must be a name or a tuple of names, got {names!r}", field=field)
    if len(out) != count:
        raise DimensionError(f"{where}{field} has {len(out)} names for {count} channels", field=field)
    if len(set(out)) != len(out):
        raise InputError(f"{where}{field} names a channel twice: {out}", field=field)
    return arr, out


def _units(units, count: int, field: str, where: str) -> tuple[str, ...]:
    """One unit per channel (a single string is every channel's)."""
    if isinstance(units, str):
        return (units,) * count
    if isinstance(units, list | tuple) and len(units) == count and all(isinstance(x, str) for x in units):
        return tuple(units)
    raise InputError(f"{where}{field} must be a unit or one unit per channel ({count}), got {units!r}",
                     field=field)


def _offsets(offsets, nu: int, ny: int, where: str) -> tuple:
    """(u, y) levels: floats for one channel, tuples per channel otherwise."""
    out = []
    for value, count, what in zip(offsets, (nu, ny), ("u", "y"), strict=True):
        level = np.broadcast_to(np.asarray(value, dtype=float), (count,)) if np.size(value) in (1, count) \
            else None
        if level is None:
            raise DimensionError(f"{where}offsets: the {what} level needs {count} values, got {value!r}",
                                 field="offsets")
        out.append(float(level[0]) if count == 1 else tuple(float(v) for v in level))
    return tuple(out)


def _as_tuple(value) -> tuple[str, ...]:
    return (value,) if isinstance(value, str) else tuple(value)


def _label(names: tuple[str, ...]) -> str:
    return repr(names[0]) if len(names) == 1 else "(" + ", ".join(names) + ")"


def load_data(source, *, u: str | list | None = None, y: str | list | None = None,
              Ts: float | None = None,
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
        without the struct: ``u`` finds ``data.u``). Several channels: a list of names
        or a comma string (``u="v1,v2"``), or a matrix variable with one column per
        channel (a .mat iddata's ``u``; its InputName list names them). Default: ``u``
        / ``y`` (also ``input`` / ``output``), else every numbered column ``u1, u2, …``
        (``u_1 …``; ``y1, y2, …``) in numeric order.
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
        cols, t_index, index_label = frame_columns(source, where + ": ")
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
    u_name, u_val, u_unit, u_keys = pick_channels(cols, u, "u", prefix, ("u", "input"))
    y_name, y_val, y_unit, y_keys = pick_channels(cols, y, "y", prefix, ("y", "output"))
    ts_file, ts_key = file_period(cols, prefix)
    time_key, t0, ts_time = time_column(cols, time, {*u_keys, *y_keys}, t_index, index_label, prefix)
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
