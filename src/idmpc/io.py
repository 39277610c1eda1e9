"""Files: atomic writes of JSON results and signals (CSV with a header, .npy, .mat)."""

from __future__ import annotations

import io as _io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from idmpc.errors import InputError, InputTypeError

__all__ = ["SIGNAL_SUFFIXES", "append_record", "atomic_write_bytes", "atomic_write_text", "read_records",
           "to_jsonable", "write_json", "write_signal"]


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj):
    """Convert numpy scalars/arrays (recursively) to plain Python for JSON."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


def write_json(path, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(to_jsonable(data), indent=2) + "\n")


def _mat_bytes(variables: dict) -> bytes:
    """A MATLAB v5 file of ``variables`` whose bytes depend only on them.

    scipy writes the creation time into the 116-byte text header; a fixed header makes
    the same signal the same file (the header is descriptive only).
    """
    from scipy.io import savemat

    buf = _io.BytesIO()
    savemat(buf, variables)
    data = bytearray(buf.getvalue())
    header = b"MATLAB 5.0 MAT-file, written by idmpc"
    data[:116] = header.ljust(116, b" ")
    return bytes(data)


def _npz_bytes(arrays: dict) -> bytes:
    """An .npz archive of ``arrays`` with fixed member dates (same arrays, same bytes)."""
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key, val in arrays.items():
            member = _io.BytesIO()
            np.lib.format.write_array(member, np.asarray(val), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0)),
                        member.getvalue())
    return buf.getvalue()


SIGNAL_SUFFIXES = (".csv", ".npy", ".npz", ".mat")


def write_signal(path, values, *, name: str = "u", Ts: float | None = None,
                 metadata: dict | None = None) -> Path:
    """Write a signal to ``path``; the format follows the suffix. Same input, same bytes.

    ``values`` is (N,) for one channel or (N, m) for m. ``.csv``: a header line
    ``t,<name>`` (``t,u1,u2,…`` for several channels; t in seconds if ``Ts`` is given,
    else samples) and one row per sample (17 significant digits: reading it back is
    exact). ``.npy``: the raw array. ``.mat`` (MATLAB v5) and ``.npz``: variable ``<name>``
    (one column per channel), ``Ts`` [s] (1 when not given) and each number of
    ``metadata`` (period, peak amplitude, power, … for lab equipment) as a variable:
    :func:`~idmpc.identification.data.load_data` reads every format back, channels included.
    """
    path = Path(path)
    values = np.asarray(values, dtype=float)
    suffix = path.suffix.lower()
    extra = {k: (np.nan if v is None else v) for k, v in (metadata or {}).items()
             if v is None or isinstance(v, int | float | np.number)}
    if suffix == ".csv":
        cols = values.reshape(values.shape[0], -1)
        t = np.arange(cols.shape[0]) * (Ts if Ts else 1.0)
        names = [name] if cols.shape[1] == 1 else [f"{name}{j + 1}" for j in range(cols.shape[1])]
        lines = [",".join(["t" if Ts else "sample", *names])]
        lines += [f"{ti:.10g}," + ",".join(f"{v:.17g}" for v in row) for ti, row in zip(t, cols, strict=True)]
        return atomic_write_text(path, "\n".join(lines) + "\n")
    if suffix == ".npy":
        import io as _io

        buf = _io.BytesIO()
        np.save(buf, values)
        return atomic_write_bytes(path, buf.getvalue())
    if suffix == ".npz":
        return atomic_write_bytes(path, _npz_bytes({name: values, "Ts": float(Ts or 1.0), **extra}))
    if suffix == ".mat":
        return atomic_write_bytes(path, _mat_bytes({name: values.reshape(values.shape[0], -1),
                                                    "Ts": float(Ts or 1.0),
                                                    **extra}))
    raise InputError(f"--out must end in {', '.join(SIGNAL_SUFFIXES)}, got {path.name!r}", field="--out")


def _plain(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise InputTypeError(f"cannot write {type(obj).__name__} to a record")


def append_record(path, record: dict) -> None:
    """Append ``record`` as one JSON line: a single write on an O_APPEND file, fsynced.

    A crash loses at most the line being written; :func:`read_records` stops at a cut line.
    """
    # plain json (NaN and Infinity kept as such, so numbers round-trip exactly)
    line = (json.dumps(record, default=_plain) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def read_records(path) -> list[dict]:
    """The JSON lines of ``path`` up to the first incomplete one ([] if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a line cut by a crash: what follows is re-run
    return out
