"""Time-domain input design for a nonlinear plant over a dictionary of experiment segments.

The information of an experiment on a nonlinear plant is not affine in a spectrum: it
depends on the signal's amplitude and shape. It is, however, nearly additive over segments
that are long against the plant's transients: an experiment that spends the fraction w_k of
its N samples on candidate segment k (and the rest at the operating point, with no
excitation) has the per-sample information

    I(w) ≈ Σ_k w_k I_k,      input power P(w) ≈ Σ_k w_k P_k,      Σ_k w_k ≤ 1,  w ≥ 0,

with I_k the per-sample information of candidate k from the operating point (forward
sensitivities, :func:`~idmpc.identification.plant.plant_information`) and P_k its applied
input power. Both are affine in w, so the least-power experiment that meets the
application ellipsoid's LMI is a convex SDP — the design engine's own
(:func:`idmpc.design.problem.build`, with A/E/D objectives and power bounds as for
spectra). The candidates (multilevel PRBS with several clock periods, band-limited
multisines, chirps and random multilevel holds, each at several fractions of the input
bound, on each input channel alone and on all together) stay within the amplitude bounds by
construction; a candidate whose applied input leaves the plant's bounds (a closed-loop
experiment adds the stabilizing feedback to the excitation) is dropped.

Additivity is an approximation, so the realized experiment (the chosen segments laid end
to end for round(w_k N) samples each, then rest) is checked with its exact information;
where the LMI fails on it, the design is re-solved with the requirement raised by the
shortfall, until the realized experiment meets it (:func:`design_segments`). What the
Monte Carlo validation tests is therefore the realized experiment, not the approximation.

The reference experiment is a full-length PRBS (or Gaussian white noise) at the least
amplitude whose exact information meets the same LMI (:func:`least_reference_power`):
the power ratio of the design says what the design saves against the best such signal.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field

import numpy as np

from idmpc.design.api import ACTIVE_TOL, constraint_slack
from idmpc.design.calibration import least_amplitude
from idmpc.design.constraints import ApplicationEllipsoid, ApplicationScenarios, ExcitationFloor, PowerBound
from idmpc.design.problem import InfeasibleDesignError, build, diagnose, solve_problem
from idmpc.design.segment_dictionary import SegmentFamily
from idmpc.design.segment_reference import information_margin, least_reference_power
from idmpc.errors import InputError, NumericalError, SolverError
from idmpc.identification.plant import plant_information
from idmpc.status import Status

__all__ = ["SegmentDesign", "design_segments", "realize_segments", "stretch"]

@dataclass(frozen=True, eq=False)
class SegmentDesign:
    """A time-domain experiment designed over a segment dictionary.

    Attributes
    ----------
    weights : ndarray, shape (K,)
        Time fractions w_k of the candidates (the rest of the experiment is at rest).
    lengths : ndarray of int, shape (K,)
        Samples given to each candidate in the realized experiment.
    scales : ndarray, shape (K,)
        Amplitude scale of each candidate there (< 1 where a fraction shorter than one
        candidate was stretched to its whole length at equal energy, see :func:`stretch`).
    excitation : ndarray, shape (N, m)
        The realized experiment (the input, or with a feedback the reference r).
    information : ndarray, shape (d, d)
        Exact per-sample information of the realized experiment.
    approximate_information : ndarray, shape (d, d)
        Σ w_k I_k, the design's additive model.
    input_power, excitation_power : float
        Of the realized experiment (applied input; excitation).
    additive_power : float
        The mix's power in the additive model at the optimum (the applied input's, or the
        excitation's for objective "reference_power"); ``designed_power`` is the realized one.
    margin : float
        1/s − 1 with s the least factor such that s I ⪰ R (I the realized experiment's
        information, R the application requirement); ≥ 0: the realized experiment meets the LMI.
    iterations : int
        Solves until the realized experiment met the requirement.
    requirement_factor : float
        The factor by which the requirement was raised for that (1: the first solve sufficed).
    active, slacks, solver, status, seconds, notes
        As for :class:`~idmpc.design.DesignResult`.
    reference : dict
        "prbs" and "white": the least full-length signals meeting the same requirement
        (:func:`least_reference_power`).
    """

    family: SegmentFamily
    weights: np.ndarray
    lengths: np.ndarray
    scales: np.ndarray
    excitation: np.ndarray
    information: np.ndarray
    approximate_information: np.ndarray
    input_power: float
    excitation_power: float
    additive_power: float
    objective: str
    margin: float
    iterations: int
    requirement_factor: float
    active: list
    slacks: dict
    solver: str
    status: Status
    seconds: float
    N: int
    lambda0: float
    notes: list = field(default_factory=list)
    reference: dict = field(default_factory=dict)   # "prbs"/"white" → least_reference_power

    @property
    def power(self) -> float:
        """The designed power: the applied input's for objective "input_power", else the
        excitation's (powers are means over samples of the sum over input channels)."""
        return self.input_power if self.objective == "input_power" else self.excitation_power

    @property
    def designed_power(self) -> float:
        """The realized experiment's power (the same as :attr:`power`)."""
        return self.power

    @property
    def power_key(self) -> str:
        return "input_power" if self.objective == "input_power" else "excitation_power"

    @property
    def white_noise_power(self) -> float | None:
        """The least full-length white noise meeting the same requirement, in this design's power."""
        return self.reference.get("white", {}).get(self.power_key)

    @property
    def power_ratio(self) -> float | None:
        """Least full-length PRBS power meeting the same requirement / this design's (> 1: the
        design saves); powers of the same kind (excitation or applied input)."""
        p = self.reference.get("prbs", {}).get(self.power_key)
        if p is None or self.power <= 0:
            return None
        return float(p / self.power)

    def chosen(self) -> list[dict]:
        """The segments in use: label, fraction, samples."""
        return [{"label": s.label, "kind": s.kind, "level": s.level, "fraction": float(w),
                 "samples": int(n), "amplitude_scale": float(a), "input_power": s.input_power}
                for s, w, n, a in zip(self.family.segments, self.weights, self.lengths, self.scales,
                                      strict=True) if n > 0]

    def summary(self) -> dict:
        return {
            "family": "segments", "order": self.family.size, "objective": self.objective,
            "designed_power": self.power, "additive_power": self.additive_power,
            "input_power": self.input_power, "excitation_power": self.excitation_power,
            "white_noise_power": self.white_noise_power,
            "prbs_power": self.reference.get("prbs", {}).get(self.power_key),
            "power_ratio": self.power_ratio, "reference": self.reference,
            "segments": self.chosen(), "rest_fraction": float(1 - self.lengths.sum() / self.N),
            "realized_margin": self.margin, "realization_iterations": self.iterations,
            "requirement_factor": self.requirement_factor,
            "information": self.information, "approximate_information": self.approximate_information,
            "active_constraints": self.active, "slacks": self.slacks, "solver": self.solver,
            "status": self.status, "seconds": self.seconds, "N": self.N, "lambda0": self.lambda0,
            "closed_loop": False, "notes": self.notes,
        }


def _lengths(w: np.ndarray, N: int) -> np.ndarray:
    """round(w_k N) by largest remainders, Σ ≤ N; fractions below 1e-6 get nothing."""
    w = np.where(w > 1e-6, w, 0.0)
    raw = w * N
    n = np.floor(raw).astype(int)
    total = int(min(N, np.ceil(raw.sum() - 1e-9)))
    for i in np.argsort(-(raw - n)):
        if n.sum() >= total:
            break
        if w[i] > 0:
            n[i] += 1
    return n


def stretch(family: SegmentFamily, weights, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples and amplitude scales of each candidate in the realized experiment.

    A fraction w_k shorter than one candidate (w_k N < L) is realized as the whole candidate at
    the amplitude √(w_k N / L): the same energy, so the same information where it is quadratic
    in the amplitude (small excitations), and the candidate's whole pattern rather than its
    first few samples (whose information is not the candidate's average). Where the stretched
    segments would not fit in N samples, the shortest are left short.

    The energy is the designed w_k N samples' worth, not that of the whole samples they were
    rounded to: a piece rounded up (0.197 samples to 1) is played at the amplitude
    √(w_k N / n_k) < 1, so no segment spends more than designed. One rounded down keeps its
    amplitude (raising it could break the input bounds); the realized experiment's exact
    information is checked against the requirement either way.
    """
    L = family.segments[0].values.shape[0]
    w = np.asarray(weights, float)
    n = _lengths(w, N)
    designed = np.where(w > 1e-6, w, 0.0) * N           # the designed samples' worth of energy
    short = np.flatnonzero((n > 0) & (n < L))
    for k in short[np.argsort(-n[short])]:          # the longest short pieces first
        if n.sum() - n[k] + L > N:
            break
        n[k] = L
    scale = np.ones(n.size)
    on = n > 0
    scale[on] = np.sqrt(np.minimum(designed[on] / n[on], 1.0))
    return n, scale


def realize_segments(family: SegmentFamily, lengths, N: int, scale=None) -> np.ndarray:
    """The experiment (N, m): each candidate for its samples (its pattern repeated) at its
    amplitude scale (default 1), then rest."""
    m = family.segments[0].values.shape[1]
    out = np.zeros((N, m))
    scale = np.ones(len(family.segments)) if scale is None else np.asarray(scale, float)
    t = 0
    for s, n, a in zip(family.segments, lengths, scale, strict=True):
        if n > 0:
            v = np.resize(s.values, (n, m)) if n > s.values.shape[0] else s.values[:n]
            out[t:t + n] = a * v
            t += n
    return out


def _requirement(constraints, N, lam):
    apps = [c for c in constraints if isinstance(c, ApplicationEllipsoid)]
    if not apps:
        return None
    return sum(a.required(N, lam) for a in apps)


def design_segments(model, experiment, family: SegmentFamily, constraints=(), *,
                    objective: str = "input_power", power_budget: float | None = None,
                    reference: bool = True, max_iterations: int = 8, solver: str | None = None,
                    progress=None) -> SegmentDesign:
    """The least-power experiment over ``family`` that meets ``constraints`` when realized.

    Parameters
    ----------
    model : PlantModel
        At θ₀.
    experiment : Experiment
        N and λ₀ (open-loop form: a feedback is the PlantModel's own).
    family : SegmentFamily
        From :func:`segment_dictionary`.
    constraints : sequence
        ApplicationEllipsoid, ApplicationScenarios, PowerBound (signal "input" or "reference"
        = the excitation) and ExcitationFloor.
    objective : str
        "input_power" (default: the applied input's power, a plant feedback's reaction
        included: what the actuator delivers), "reference_power" (the excitation's; equal in
        open loop), or "A", "E", "D" with ``power_budget``.
    power_budget : float, optional
        Upper bound on the applied input power (A/E/D).
    reference : bool
        Also find the least full-length PRBS and white-noise powers meeting the same
        requirement (:func:`least_reference_power`).
    max_iterations : int
        Re-solves with a raised requirement while the realized experiment misses it.
    solver : str, optional
        The SDP solver (default Clarabel, then SCS).
    progress : callable, optional
        Called with a line of text as each phase starts.

    Returns
    -------
    SegmentDesign

    Raises
    ------
    InfeasibleDesignError
        No mix of the candidates meets the requirement within N samples.
    """
    t0 = time.perf_counter()
    _check_request(constraints, objective)
    N, lam = experiment.N, experiment.lambda0
    maps = family.maps()
    R = _requirement(constraints, N, lam)
    notes = list(family.notes)
    cons = list(constraints)
    raise_by = 1.0
    for it in range(1, max_iterations + 1):
        built = build(model, experiment, family, cons, objective=objective, maps=maps,
                      power_budget=power_budget)
        status, used, _ = solve_problem(built, solver)
        if status != "optimal":
            why = functools.partial(diagnose, model, experiment, family, cons, maps)
            _refuse(status, why, family.size, N, it, raise_by)
        w = np.clip(np.asarray(built.c.value, float), 0.0, None)
        lengths, scale = stretch(family, w, N)
        u = realize_segments(family, lengths, N, scale)
        info = plant_information(model, u)
        margin = information_margin(info, R)
        if margin >= -1e-9:
            break
        cons, raise_by = _raised(cons, margin, raise_by, it, max_iterations, progress)
    u, scale, info, margin = _settle(model, u, scale, info, R, margin, objective, it, raise_by, notes)
    res = _design(model, family, built, w, lengths, scale, u, info, raise_by, objective, margin, it, used,
                  status, experiment, notes, t0)
    if reference and R is not None:
        if progress:
            progress("the least full-length PRBS and white-noise powers meeting the same requirement …")
        ref = {kind: least_reference_power(model, N, lam, R, kind=kind, holds=_holds(family), seed=0,
                                           by=res.power_key) for kind in ("prbs", "white")}
        res = dataclasses.replace(res, reference=ref, seconds=time.perf_counter() - t0)
    return res


def _raised(cons, margin: float, raise_by: float, it: int, max_iterations: int, progress):
    """The constraints with the requirement raised by a realized experiment's shortfall
    1/(1 + margin) (and the total factor); NumericalError after the last re-solve."""
    if it == max_iterations:
        raise NumericalError(
            f"the realized experiment misses the application requirement by {-margin:.3g} (relative) "
            f"after {it} re-solves: the segments' information is far from additive here (transients "
            "as long as the segments); lengthen design.length")
    factor = 1.02 / (1.0 + margin)
    raise_by *= factor
    cons = [dataclasses.replace(c, gamma=c.gamma * factor) if isinstance(c, ApplicationEllipsoid) else c
            for c in cons]
    if progress:
        progress(f"realized experiment short by {-margin:.3g}: re-solving with the requirement "
                 f"×{raise_by:.3g}")
    return cons, raise_by


def _design(model, family, built, w, lengths, scale, u, info, raise_by, objective, margin, it, used, status,
            experiment, notes, t0) -> SegmentDesign:
    """The SegmentDesign of the realized experiment ``u`` (its applied input simulated)."""
    slacks = {name: constraint_slack(fn()) for name, _, fn in built.groups}
    active = [n for n, s in slacks.items() if s is not None and s <= ACTIVE_TOL]
    _, _, ua = model.simulate(u, jacobian=True)
    return SegmentDesign(
        family=family, weights=w, lengths=lengths, scales=scale, excitation=u, information=info,
        requirement_factor=raise_by, approximate_information=np.asarray(built.exprs["I"].value, float),
        input_power=float(np.mean(np.sum(ua**2, axis=1))),
        excitation_power=float(np.mean(np.sum(u**2, axis=1))),
        additive_power=float(built.exprs["Pu" if objective != "reference_power" else "Pr"].value),
        objective=objective, margin=margin, iterations=it, active=active, slacks=slacks, solver=used,
        status=status, seconds=time.perf_counter() - t0, N=experiment.N, lambda0=experiment.lambda0,
        notes=notes)


def _check_request(constraints, objective: str) -> None:
    """Refuse constraints and objectives a segment design has no meaning for."""
    allowed = (ApplicationEllipsoid, ApplicationScenarios, PowerBound, ExcitationFloor)
    for c in constraints:
        if not isinstance(c, allowed):
            raise InputError(f"a segment design takes application, power and excitation constraints, "
                             f"not {type(c).__name__} (its amplitude is bounded by the candidates)",
                             field="design.constraints")
    if objective == "output_power":
        raise InputError("objective 'output_power' is not available for a segment design; use "
                         "'input_power' or 'reference_power'", field="design.objective")


def _refuse(status, culprits, size: int, N: int, it: int, raise_by: float) -> None:
    """Raise for a segment SDP that did not solve (``culprits()``: the groups at fault)."""
    if status == "infeasible":
        found = culprits()
        which = " and ".join(found) if found else "the time budget"
        raised = "" if it == 1 else f", after raising it ×{raise_by:.3g} for the realization"
        raise InfeasibleDesignError(
            f"no mix of the {size} candidate segments meets the requirement in N = {N} samples ({which} at "
            f"fault{raised}): lengthen the experiment (experiment.N), allow larger levels, or relax γ or α")
    raise SolverError(f"the segment design SDP ended with status {status}")


#: A realized experiment this far above its requirement is scaled down to meet it (a power
#: objective pays for every excess; the re-solves above overshoot by the additive model's error).
_CALIBRATE_ABOVE = 0.02


def _settle(model, u, scale, info, R, margin, objective, it, raise_by, notes):
    """The realized experiment's notes, and its amplitude scaled down (never up) to the least
    that still meets R when it exceeds it by more than _CALIBRATE_ABOVE."""
    if it > 1:
        notes.append(f"the additive information model fell short on the realized experiment; the "
                     f"requirement was raised ×{raise_by:.4g} ({it} solves) until the realized "
                     f"experiment met it (margin {margin:.3g})")
    if R is None or margin <= _CALIBRATE_ABOVE or objective not in ("input_power", "reference_power"):
        return u, scale, info, margin
    c, info_c, m = least_amplitude(lambda a: plant_information(model, a * u), R, information_margin,
                                   guess=1.0 / np.sqrt(1.0 + margin))
    if c >= 1.0:
        return u, scale, info, margin
    notes.append(f"the realized experiment had margin {margin:.3g} over the requirement; its amplitude "
                 f"was scaled ×{c:.4g} to meet it (margin {m:.3g})")
    return c * u, c * scale, info_c, m


def _holds(family) -> tuple:
    hs = sorted({s.hold for s in family.segments if s.kind == "prbs"})
    return tuple(hs) or (1,)
