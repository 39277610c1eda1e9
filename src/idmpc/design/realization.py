"""Realizing a design as a signal (theory §4, last column of the table)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from idmpc.errors import InputError
from idmpc.signals.generators import multisine
from idmpc.signals.realize import caratheodory_fejer, max_entropy_spectrum, realize, realize_correlations
from idmpc.spectra import MovingAverageSpectrum

__all__ = ["load_design_spectrum", "realize_design", "realize_parameters", "reproduce_signal",
           "signal_digest", "signal_record", "validated_signal"]


def _periodic_lines(spectrum, n: int):
    """Lines 2πk/n with powers from Φ sampled on the n-point DFT grid.

    Their periodic correlation is Σ_j R(τ + jn), i.e. exactly R(τ) for an MA
    spectrum of order < n/2 (and R(τ) up to aliasing for an AR one).
    """
    k = np.arange(n // 2 + 1)
    w = 2.0 * np.pi * k / n
    phi = np.maximum(spectrum.density(w), 0.0)
    a = 2.0 * phi / n
    a[0] = phi[0] / n
    if n % 2 == 0:
        a[-1] = phi[-1] / n
    return w, a


def realize_parameters(family: str, parameters, n: int, *, frequencies=None, seed=None,
                       period: int | None = None, method: str = "filter"):
    """A signal of length ``n`` from a design's family and parameters.

    ``method="filter"`` (theory §4): partial correlation → the maximum-entropy AR
    process (Carathéodory–Fejér lines when the Toeplitz matrix is singular);
    moving average → the spectral factor on white noise. ``method="periodic"``:
    a multisine on the n-point DFT grid whose periodic correlations equal the
    design's (exactly for MA, up to negligible aliasing for the AR extension), so
    the record's power and correlations are the design's, not a random draw of
    them. Multisine designs are always periodic (``period``, default n).

    Parameters
    ----------
    family : str
        "partial_correlation", "moving_average" or "multisine".
    parameters : array_like
        The design's spectrum parameters.
    n : int
        Samples.
    frequencies : array_like, optional
        A multisine's lines [rad/sample].
    seed : seed, optional
        Of the random draw.
    period : int, optional
        Of a periodic realization.
    method : {"filter", "periodic"}
        See above.

    Returns
    -------
    Signal
    """
    c = np.asarray(parameters, dtype=float)
    if method not in ("filter", "periodic"):
        raise InputError(f"method must be 'filter' or 'periodic', got {method!r}")
    if family == "multisine":
        w = np.asarray(frequencies, dtype=float)
        keep = c > 1e-12 * max(c.max(), 1e-300)
        return multisine(n, w[keep], np.maximum(c[keep], 0.0), period=period or n)
    if family not in ("partial_correlation", "moving_average"):
        raise InputError(f"unknown design family {family!r}")
    if method == "filter":
        if family == "partial_correlation":
            return realize_correlations(c, n, seed=seed, tol=1e-7)
        c = c.copy()
        c[0] = max(c[0], 0.0)
        return realize(MovingAverageSpectrum(c), n, seed=seed)
    if family == "moving_average":
        c = c.copy()
        c[0] = max(c[0], 0.0)
        spectrum = MovingAverageSpectrum(c)
    else:
        T = np.array([[c[abs(i - j)] for j in range(c.size)] for i in range(c.size)])
        vals = np.linalg.eigvalsh(T)
        # an SDP optimum on the boundary of the Toeplitz cone is singular only to the
        # solver's accuracy: treat eigenvalues below 1e-6 relative as zero
        if c.size > 1 and vals[0] <= 1e-6 * vals[-1]:
            lines = caratheodory_fejer(c, tol=1e-6)
            kf = lines.frequencies * n / (2 * np.pi)
            if np.max(np.abs(kf - np.rint(kf))) < 1e-6:  # on the grid (a DC level, say)
                return multisine(n, lines.frequencies, lines.powers, period=n)
            return realize_correlations(c, n, seed=seed, tol=1e-7)
        spectrum = max_entropy_spectrum(c)
    w, a = _periodic_lines(spectrum, n)
    if abs(a.sum() / c[0] - 1.0) > 1e-3:
        # a spectrum too peaked for an n-point grid (a pole next to the unit circle):
        # its samples do not integrate to the power; use the random realization
        return realize(spectrum, n, seed=seed) if family == "moving_average" else \
            realize_correlations(c, n, seed=seed, tol=1e-6)
    keep = a > 1e-14 * a.max()
    return multisine(n, w[keep], a[keep], period=n)


def realize_design(result, n: int, *, seed=None, period: int | None = None, method: str = "filter"):
    """A signal of length ``n`` with the spectrum of a :class:`DesignResult`.

    Parameters
    ----------
    result : DesignResult
        The design.
    n : int
        Samples.
    seed : seed, optional
        Of the random draw.
    period : int, optional
        Of a periodic realization.
    method : {"filter", "periodic"}
        See :func:`realize_parameters`.

    Returns
    -------
    Signal
    """
    return realize_parameters(result.family, result.parameters, n, frequencies=result.frequencies,
                              seed=seed, period=period, method=method)


def validated_signal(family: str, parameters, n: int, *, frequencies=None, period: int | None = None,
                     method: str = "periodic", root_seed=None):
    """The signal ``idmpc design`` validates, from the design and the run's root seed.

    The one place that says how a design's experiment signal is drawn: its random parts
    (``method="filter"``) come from the first of two children of
    ``SeedSequence(root_seed)`` (the second drives the Monte Carlo validation), a
    multisine's period defaults to ``n``. :func:`reproduce_signal` calls it with the values
    a result.json records, so the file a user puts on the rig is the signal that was proved.
    """
    rng = np.random.default_rng(np.random.SeedSequence(root_seed).spawn(2)[0])
    period = period or (n if family == "multisine" else None)
    return realize_parameters(family, parameters, n, frequencies=frequencies, seed=rng, period=period,
                              method=method)


def signal_digest(values) -> str:
    """SHA-256 of the samples as little-endian float64: equal digests, equal signals."""
    return hashlib.sha256(np.ascontiguousarray(values, dtype="<f8").tobytes()).hexdigest()


def _seed_json(root_seed):
    """A root seed as JSON that :func:`validated_signal` accepts back (None if it has none)."""
    if isinstance(root_seed, np.random.SeedSequence):
        return None if root_seed.spawn_key else _seed_json(root_seed.entropy)
    if isinstance(root_seed, list | tuple):
        return [int(v) for v in root_seed]
    return None if root_seed is None or isinstance(root_seed, np.random.Generator) else int(root_seed)


def signal_record(signal, *, method: str, root_seed, closed_loop: bool = False, Ts=None) -> dict:
    """What result.json records of the validated signal, enough to reproduce it exactly."""
    v = np.asarray(signal.values, dtype=float)
    return {
        "role": "reference" if closed_loop else "input",
        "kind": signal.kind, "N": int(v.size), "method": method, "period": signal.period,
        "seed": _seed_json(root_seed), "sha256": signal_digest(v),
        "power": float(np.mean(v**2)), "peak": float(np.max(np.abs(v))),
        "crest_factor": float(np.max(np.abs(v)) / np.sqrt(np.mean(v**2))) if np.any(v) else None,
        "Ts": Ts,
    }


def _read_csv_column(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    return np.array([float(line.split(",")[1]) for line in lines[1:] if line.strip()])


def reproduce_signal(path):
    """The exact signal a design result validated, and its record.

    Re-realizes the design from result.json's ``design`` and ``signal`` entries and checks
    the samples against the recorded SHA-256; where this machine's numerics give other
    last bits, the run's own ``input.csv`` beside the result (17 significant digits, exact)
    is used if its digest matches. Anything else is an error, never a different signal.

    Returns
    -------
    values : ndarray, shape (N,)
    record : dict
        The ``signal`` entry of result.json (role, N, method, period, seed, sha256, …).
    """
    path = Path(path)
    data = json.loads(path.read_text())
    d, rec = data.get("design", data), data.get("signal")
    if not isinstance(rec, dict) or "sha256" not in rec:
        raise InputError(f"{path}: no record of the validated signal (a result.json from an older "
                         "idmpc, or not one of idmpc design); re-run the design, or ask for a new "
                         "realization with --length N --seed S", field="--from")
    for key in ("family", "parameters"):
        if key not in d:
            raise InputError(f"{path}: no design found (missing {key!r}); expected a result.json "
                             "written by idmpc design", field="--from")
    sig = validated_signal(d["family"], d["parameters"], int(rec["N"]), frequencies=d.get("frequencies"),
                           period=rec.get("period"), method=rec["method"], root_seed=rec.get("seed"))
    if signal_digest(sig.values) == rec["sha256"]:
        return sig.values, rec
    beside = path.parent / "input.csv"
    if beside.exists():
        values = _read_csv_column(beside)
        if signal_digest(values) == rec["sha256"]:
            return values, rec
    raise InputError(f"{path}: the design re-realized here differs from the validated signal (SHA-256 "
                     f"{signal_digest(sig.values)[:12]}… ≠ {rec['sha256'][:12]}…) and no matching "
                     f"input.csv lies beside it; copy the run's input.csv next to result.json",
                     field="--from")


def load_design_spectrum(path) -> dict:
    """Read ``family``, ``parameters`` and ``frequencies`` from a design JSON file.

    Accepts a file whose top level is a design summary or one with a ``design`` entry
    (``idmpc design``'s result.json).

    Parameters
    ----------
    path : str or Path
        The JSON file.

    Returns
    -------
    dict
        ``family``, ``parameters``, ``frequencies`` (and ``period`` where recorded).
    """
    data = json.loads(Path(path).read_text())
    d = data.get("design", data)
    missing = [k for k in ("family", "parameters") if k not in d]
    if missing:
        raise InputError(f"{path}: no design found (missing {missing}); expected a result.json "
                         "written by idmpc design")
    return {"family": d["family"], "parameters": d["parameters"],
            "frequencies": d.get("frequencies"), "period": d.get("period")}
