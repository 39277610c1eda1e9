"""The candidate segments of a nonlinear plant's experiment and their information: multilevel
PRBS with several clock periods, band-limited multisines, chirps and random multilevel holds,
each at several fractions of the input bound, on each input channel alone and on all
together, with the per-sample information of each from the operating point (forward
sensitivities). The least-power mix of them is :mod:`idmpc.design.segments`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.design.families import AffineMaps
from idmpc.errors import InputError
from idmpc.signals import multisine, prbs

__all__ = ["ExperimentSegment", "SegmentFamily", "segment_dictionary"]

_KINDS = ("prbs", "multisine", "chirp", "multilevel")


@dataclass(frozen=True, eq=False)
class ExperimentSegment:
    """One candidate segment and what it contributes per sample.

    Attributes
    ----------
    kind : str
        "prbs", "multisine", "chirp" or "multilevel".
    label : str
        E.g. "prbs hold 5 ×0.5 current".
    level : float
        Fraction of the input bound.
    values : ndarray, shape (L, m)
        The excitation (the input, or with a feedback the reference r) [the plant's input units].
    information : ndarray, shape (d, d)
        Per-sample information of the segment from the operating point.
    excitation_power, input_power : float
        Mean squared excitation and applied input (summed over channels).
    peak : ndarray, shape (m,)
        Largest applied |u| per channel.
    hold : int or None
        Samples per level of a PRBS or multilevel candidate.
    """

    kind: str
    label: str
    level: float
    values: np.ndarray
    information: np.ndarray
    excitation_power: float
    input_power: float
    peak: np.ndarray
    hold: int | None = None      # samples per level (PRBS, multilevel); None for sines and chirps


@dataclass(frozen=True, eq=False)
class SegmentFamily:
    """The design family of time fractions w_k over a dictionary of segments.

    Parameters
    ----------
    segments : tuple of ExperimentSegment
    notes : tuple of str
        How the dictionary was built (dropped candidates).
    """

    segments: tuple
    notes: tuple = ()
    name: str = "segments"

    def __post_init__(self):
        if not self.segments:
            raise InputError("the segment dictionary is empty: no candidate stays within the input "
                             "bounds (lower the levels or the feedback gain)", field="design.levels")

    @property
    def size(self) -> int:
        return len(self.segments)

    @property
    def order(self) -> int:
        return self.size

    def maps(self):
        """The affine maps of the design engine: c = w (time fractions)."""
        seg = self.segments
        d = seg[0].information.shape[0]
        info = np.array([s.information for s in seg])
        pu = np.array([s.input_power for s in seg])
        pr = np.array([s.excitation_power for s in seg])
        return AffineMaps(np.zeros((d, d)), info, 0.0, pu, 0.0, np.zeros(len(seg)), pr, "segments")

    def sdp_positivity(self, scaled, sigma: float) -> list:
        """Time fractions of the candidate segments: w ≥ 0, Σ w ≤ 1.

        Parameters
        ----------
        scaled : cvxpy Variable, shape (K,)
            The scaled fractions w/σ.
        sigma : float
            The scale σ.

        Returns
        -------
        list
            cvxpy constraints.
        """
        import cvxpy as cp  # lazy: cvxpy loads only when a design is built

        return [scaled >= 0, cp.sum(scaled) <= 1.0 / sigma]


def _unit_patterns(kind: str, L: int, rng, *, holds, bands):
    """(label, pattern (L,), hold) of unit peak for one kind."""
    out = []
    if kind == "prbs":
        for h in holds:
            order = max(2, int(np.ceil(np.log2(np.ceil(L / h) + 1))))
            v = prbs(L, order=min(order, 24), hold=h, seed=int(rng.integers(1, 2**31))).values
            out.append((f"prbs hold {h}", v, h))
    elif kind == "multilevel":
        for h in holds:
            v = np.repeat(rng.uniform(-1.0, 1.0, -(-L // h)), h)[:L]
            out.append((f"multilevel hold {h}", v / np.max(np.abs(v)), h))
    elif kind == "multisine":
        for lo, hi in bands:
            k = np.arange(1, L // 2 + 1)
            frac = k / (L / 2.0)
            k = k[(frac > lo) & (frac <= hi + 1e-12)]
            if k.size == 0:
                continue
            v = multisine(L, 2 * np.pi * k / L, np.ones(k.size), period=L).values
            out.append((f"multisine {lo:g}–{hi:g} Nyquist", v / np.max(np.abs(v)), None))
    elif kind == "chirp":
        t = np.arange(L)
        for lo, hi in bands:
            w0, w1 = np.pi * max(lo, 1.0 / L), np.pi * hi   # rad/sample
            phase = w0 * t + 0.5 * (w1 - w0) * t**2 / max(L - 1, 1)
            out.append((f"chirp {lo:g}–{hi:g} Nyquist", np.sin(phase), None))
    else:
        raise InputError(f"unknown segment kind {kind!r}; choose from {', '.join(_KINDS)}",
                         field="design.kinds")
    return out


def _check_holds_and_bands(holds, bands) -> None:
    for h in holds:
        _checks.integer(h, "design.holds", minimum=1)
    for b in bands:
        if len(b) != 2 or not 0 <= b[0] < b[1] <= 1:
            raise InputError(f"design.bands: each band is [lo, hi] with 0 ≤ lo < hi ≤ 1 (fractions of "
                             f"Nyquist), got {list(b)}", field="design.bands")


def _amplitude(plant, amplitude, lower, upper) -> np.ndarray:
    """Full-scale amplitude per input channel: the given one, else the input bound."""
    if amplitude is None:
        bound = np.minimum(np.abs(lower), np.abs(upper))
        if not np.all(np.isfinite(bound)):
            raise InputError(f"plant {plant.name!r} has unbounded inputs: give design.amplitude",
                             field="design.amplitude")
        return bound
    amp = _checks.vector(amplitude, "design.amplitude", length=plant.m)
    if np.any(amp <= 0):
        raise InputError("design.amplitude must be positive", field="design.amplitude")
    return amp


def segment_dictionary(model, *, length: int, levels=(0.02, 0.05, 0.1, 0.25, 0.5, 1.0), kinds=_KINDS,
                       holds=(1, 5, 25), bands=((0.0, 0.05), (0.05, 0.2), (0.2, 1.0)),
                       amplitude=None, tail: int | None = None, seed=0) -> SegmentFamily:
    """Candidate segments of ``length`` samples with their information (see the module docstring).

    Parameters
    ----------
    model : PlantModel
        At θ₀, with its operating point (``x0``) and any stabilizing feedback.
    length : int
        Samples L per candidate; long against the plant's transients.
    levels : sequence of float
        Fractions (0, 1] of ``amplitude``.
    kinds : sequence of str
        Any of "prbs", "multisine", "chirp", "multilevel".
    holds : sequence of int
        Clock periods [samples] of the PRBS and multilevel candidates.
    bands : sequence of (float, float)
        Frequency bands (fractions of Nyquist) of the multisine and chirp candidates.
    amplitude : array_like, shape (m,), optional
        Peak excitation per input channel (default: the plant's input bound, the smaller of
        |lower| and |upper|).
    tail : int, optional
        Samples at rest after each candidate whose information is attributed to it (the
        sensitivities' ringing; default ``length``).
    seed : seed
        Of the random patterns.

    Returns
    -------
    SegmentFamily
    """
    plant = model.plant
    L = _checks.integer(length, "design.length", minimum=8)
    lv = _checks.vector(levels, "design.levels", min_length=1)
    if np.any(lv <= 0) or np.any(lv > 1):
        raise InputError("design.levels must lie in (0, 1] (fractions of the input bound), got "
                         f"{lv.tolist()}",
                         field="design.levels")
    _check_holds_and_bands(holds, bands)
    lower, upper = model.excitation_bounds      # of the deviation from the operating input
    amp = _amplitude(plant, amplitude, lower, upper)
    tail = L if tail is None else _checks.integer(tail, "design.tail", minimum=0)
    rng = _checks.rng(seed)
    m = plant.m
    channel_sets = [(j,) for j in range(m)] + ([tuple(range(m))] if m > 1 else [])
    segs, dropped = [], []
    for kind in kinds:
        for chans in channel_sets:
            pats = [_unit_patterns(kind, L, rng, holds=holds, bands=bands) for _ in chans]
            for p in range(len(pats[0])):
                label = pats[0][p][0]
                for a in lv:
                    r = np.zeros((L, m))
                    for c, pat in zip(chans, pats, strict=True):
                        r[:, c] = a * amp[c] * pat[p][1]
                    cname = "+".join(plant.inputs[c] for c in chans)
                    text = f"{label} ×{a:g} {cname}"
                    # the information of the segment includes its after-effect: the sensitivities
                    # ring on after the excitation stops (a tail at rest, attributed to it)
                    _, psi, ua = model.simulate(np.vstack([r, np.zeros((tail, m))]), jacobian=True)
                    peak = np.max(np.abs(ua), axis=0)
                    if np.any(ua < lower - 1e-12) or np.any(ua > upper + 1e-12) or \
                            not np.all(np.isfinite(psi)):
                        dropped.append(text)
                        continue
                    W = model.weights
                    info = np.einsum("tjd,j,tje->de", psi, W, psi) / L
                    segs.append(ExperimentSegment(kind, text, float(a), r, 0.5 * (info + info.T),
                                                  float(np.mean(np.sum(r**2, axis=1))),
                                                  float(np.sum(ua**2) / L), peak, pats[0][p][2]))
    notes = ()
    if dropped:
        notes = (f"{len(dropped)} of {len(dropped) + len(segs)} candidates dropped: their applied input "
                 f"leaves the plant's bounds (e.g. {dropped[0]})",)
    return SegmentFamily(tuple(segs), notes)
