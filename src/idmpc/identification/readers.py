"""The file formats :func:`~idmpc.identification.data.load_data` reads, by suffix (CSV with
a header line, NumPy ``.npz``, MATLAB ``.mat`` v5/v7 with structs as ``struct.field``
columns), and pandas DataFrames: each turns its source into columns ``{name: values}``.
What the columns mean (which is u, y, the time, Ts) is decided in one place, by
``load_data``, for every format. New formats: :func:`register_reader`.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from idmpc.errors import InputError

__all__ = ["READERS", "read_columns", "register_reader"]


def _read_csv(path: Path) -> dict:
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    def _number(text: str) -> bool:
        try:
            float(text)
        except ValueError:
            return False
        return True

    if all(_number(h) for h in header):
        raise InputError(f"{path}: the first line must be a header naming the columns (e.g. t,u,y), "
                         f"got numbers {rows[0][:4]}")
    body = rows[1:]
    cols = {h: [] for h in header}
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise InputError(f"{path}: line {i} has {len(row)} fields, the header {len(header)}")
        for h, v in zip(header, row, strict=True):
            v = v.strip()
            try:
                cols[h].append(float(v) if v not in ("", "NA", "nan", "NaN") else np.nan)
            except ValueError:
                raise InputError(f"{path}: line {i}, column {h!r}: {v!r} is not a number") from None
    return {h: np.asarray(v) for h, v in cols.items()}


def _read_mat(path: Path) -> dict:
    from scipy.io import loadmat

    try:
        raw = loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        raise InputError(f"{path}: a MATLAB v7.3 (HDF5) file, which scipy cannot read; save it with "
                         "save(FILE, 'u', 'y', 'Ts', '-v7')") from None
    except (ValueError, TypeError, OSError) as exc:
        raise InputError(f"{path}: not a readable MATLAB file ({exc})") from None
    out = {}
    for key, val in raw.items():
        if key.startswith("__"):
            continue
        fields = getattr(val, "_fieldnames", None)
        if fields:  # a struct: its fields as 'struct.field'
            for f in fields:
                out[f"{key}.{f}"] = getattr(val, f)
        else:
            out[key] = val
    return out


def _read_npz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def read_columns(read, path: Path) -> dict:
    """The columns ``read`` finds in ``path``; a reader's failure is reported as the file's."""
    try:
        cols = read(path)
    except InputError:
        raise
    except Exception as exc:   # a registered reader is user code: name it and the file
        raise InputError(f"{path}: the {path.suffix} reader {getattr(read, '__name__', read)!r} failed: "
                         f"{type(exc).__name__}: {exc}", field="data") from exc
    if not isinstance(cols, dict):
        raise InputError(f"{path}: the {path.suffix} reader must return {{column name: values}}, got "
                         f"{type(cols).__name__}", field="data")
    return cols


#: The file formats of :func:`load_data` by suffix: ``read(path) -> {column name: values}``.
READERS: dict = {".csv": _read_csv, ".npz": _read_npz, ".mat": _read_mat}


def register_reader(suffix: str, read) -> None:
    """Teach :func:`load_data` (and ``idmpc identify --data``) a file format.

    Parameters
    ----------
    suffix : str
        The files' suffix, e.g. ``".dat"`` (case is ignored).
    read : callable
        ``read(path) -> {column name: array}``; a scalar ``Ts``/``dt`` entry is the period.
        The columns then get the same checks as a CSV's (names, units in headers, time
        column, finiteness, Ts agreement).
    """
    suffix = str(suffix).lower()
    if not suffix.startswith(".") or not callable(read):
        raise InputError(f"register_reader needs a suffix like '.dat' and a callable, got {suffix!r}",
                         field="suffix")
    READERS[suffix] = read
