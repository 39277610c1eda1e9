"""Files: atomic writes of JSON results and signals (CSV with a header, .npy, .mat)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from idmpc.errors import InputError, InputTypeError

__all__ = ["append_record", "atomic_write_bytes", "atomic_write_text", "read_records", "to_jsonable",
           "write_json", "write_signal"]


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


def write_signal(path, values, *, name: str = "u", Ts: float | None = None) -> Path:
    """Write a signal to ``path``; the format follows the suffix.

    ``.csv``: a header line ``t,<name>`` (t in seconds if ``Ts`` is given, else
    samples) and one row per sample. ``.npy``: the raw array. ``.mat``: a MATLAB
    file with variables ``<name>`` (column vector) and ``Ts``.
    """
    path = Path(path)
    values = np.asarray(values, dtype=float)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        t = np.arange(values.size) * (Ts if Ts else 1.0)
        lines = [f"{'t' if Ts else 'sample'},{name}"]
        lines += [f"{ti:.10g},{vi:.17g}" for ti, vi in zip(t, values, strict=True)]
        return atomic_write_text(path, "\n".join(lines) + "\n")
    if suffix == ".npy":
        import io as _io

        buf = _io.BytesIO()
        np.save(buf, values)
        return atomic_write_bytes(path, buf.getvalue())
    if suffix == ".mat":
        import io as _io

        from scipy.io import savemat

        buf = _io.BytesIO()
        savemat(buf, {name: values.reshape(-1, 1), "Ts": float(Ts or 1.0)})
        return atomic_write_bytes(path, buf.getvalue())
    raise InputError(f"--out must end in .csv, .npy or .mat, got {path.name!r}")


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
