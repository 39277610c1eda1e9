"""A multivariable design scenario end to end: V''_app of the MPC on the identified model →
the least-power matrix MA spectrum meeting the application ellipsoid (and the uncorrelated
one beside it) → the realized signal → the Monte Carlo proof → the least white and PRBS
powers that meet α (see :mod:`idmpc.scenario.mimo_design` for the scenario's tables)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc import mimo_plots
from idmpc.application.mimo_cost import MIMOApplicationCost
from idmpc.design.mimo_ma import (
    CalibratedSignal,
    MIMOMADesign,
    budget_realization,
    calibrated_realization,
    criterion,
    design_mimo_ma,
)
from idmpc.design.mimo_multisine import requirement_margin
from idmpc.design.realization import signal_digest
from idmpc.errors import InfeasibleDesignError
from idmpc.identification.confidence import chi2_quantile
from idmpc.identification.mimo_information import mimo_information_basis
from idmpc.io import write_signal
from idmpc.scenario.kinds import load_scenario
from idmpc.scenario.mimo_design import MIMODesignScenario
from idmpc.status import Status
from idmpc.studies.common import (
    as_ran,
    checkpoint_log,
    meets_alpha,
    phase,
    psd_part,
    search_log,
    search_note,
    search_runs,
    seed_and_runs,
    validation_bar,
    write_result,
)
from idmpc.validation import validate_design
from idmpc.validation.power import least_power_for_alpha

__all__ = ["MIMODesignResult", "design_mimo_experiment", "least_white_power", "write_mimo_outputs"]


@dataclass(frozen=True, eq=False)
class MIMODesignResult:
    """Every stage's output of :func:`design_mimo_experiment`.

    Attributes
    ----------
    scenario : MIMODesignScenario
    structure : MIMOGreyBox or CanonicalStateSpace
        The true system θ₀, carrying Λ.
    noise_covariance : ndarray, shape (ny, ny)
        Λ.
    hessian : HessianEstimate
        How V''_app was estimated (evaluations, seconds).
    hessian_matrix : ndarray, shape (d, d)
        Its PSD part, used by the design.
    quantile : float
        χ²_α of the application ellipsoid.
    dof_used : int
        Its degrees of freedom.
    requirement : ndarray, shape (d, d)
        R = γ χ²_α / 2 · V''_app: the information the experiment must give.
    design : MIMOMADesign
        The least-power design (correlated inputs unless the scenario says otherwise).
    diagonal : MIMOMADesign or None
        The least-power design with uncorrelated inputs (``design.compare_diagonal``).
    white_power : float
        The least total power of independent white inputs (equal power per channel) that meets
        the same sufficient condition N Ī ⪰ R [input units²].
    signal : CalibratedSignal
        The realized input, scaled so that its own information meets the requirement.
    validation : DesignValidation or None
    empirical_power : dict
        "white", "prbs", "design": the least power meeting α in the Monte Carlo (EmpiricalPower:
        white and PRBS per channel, the calibrated design — the realized signal's own shape — in
        total; :meth:`to_dict` reports totals).
    seed, runs : int
        The root seed and the Monte Carlo size that ran.
    timing : dict
        Seconds per stage.
    notes : list of str
    """

    scenario: MIMODesignScenario
    structure: object
    noise_covariance: np.ndarray
    hessian: object
    hessian_matrix: np.ndarray
    quantile: float
    dof_used: int
    requirement: np.ndarray
    design: MIMOMADesign
    diagonal: MIMOMADesign | None
    white_power: float
    signal: CalibratedSignal
    validation: object | None
    seed: int
    runs: int
    timing: dict
    notes: list
    empirical_power: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """result.json's content.

        Returns
        -------
        dict
            The scenario as ran, the model, the design, the signal and the validation, JSON-ready.
        """
        s, d, ex = self.scenario, self.design, self.scenario.experiment
        nu, u = d.correlations.shape[1], self.signal.values
        y_exp = self.structure.matrices().simulate(u)    # what the experiment does to the outputs
        out = {
            "scenario": as_ran(s.to_dict(used_only=True), self.seed, self.runs),
            "model": {"structure": s.model.structure, "point": s.model.point,
                      "names": list(self.structure.names), "theta0": self.structure.theta,
                      "Ts": s.model.Ts, "noise_covariance": self.noise_covariance,
                      "zeros": _complex_list(self.structure.matrices().zeros())},
            "spec": {"N": ex.N, "alpha": ex.alpha, "gamma": ex.gamma, "dof": ex.dof,
                     "chi2_quantile": self.quantile, "chi2_dof": self.dof_used, "loop": "open"},
            "hessian": {"method": s.hessian.method, "matrix": self.hessian_matrix,
                        "eigenvalues": np.linalg.eigvalsh(self.hessian_matrix),
                        "evaluations": getattr(self.hessian, "evaluations", 0),
                        "seconds": getattr(self.hessian, "seconds", 0.0)},
            "design": {**_design_dict(d), "objective": s.design.objective,
                       "power_budget": s.design.power_budget,
                       "criterion": None if s.design.objective == "input_power" else
                       {"design": criterion(s.design.objective, d.information),
                        "realized": criterion(s.design.objective, self.signal.information),
                        "white_at_budget": criterion(s.design.objective, _white_information(
                            self.structure, ex.N, s.design.power_budget))}},
            "diagonal_design": None if self.diagonal is None else {
                **_design_dict(self.diagonal),
                "criterion": None if s.design.objective == "input_power" else
                criterion(s.design.objective, self.diagonal.information)},
            # what correlated inputs save: power at equal information (the power objective); at a
            # power budget (A, D, E) the gain is in the criterion, compared in the two designs
            "cross_spectrum_saving": None if self.diagonal is None or s.design.objective != "input_power"
            else self.diagonal.total_power / d.total_power,
            "white": {"total_power": self.white_power, "per_channel": self.white_power / nu,
                      "ratio": self.white_power / d.total_power,
                      "ratio_realized": self.white_power / self.signal.total_power},
            "signal": {"kind": "moving_average", "N": int(u.shape[0]), "channels": nu, "Ts": s.model.Ts,
                       "power": np.mean(u**2, axis=0), "total_power": self.signal.total_power,
                       "designed_total_power": d.total_power,
                       "calibration_scale": self.signal.scale, "candidates": self.signal.candidates,
                       "realization_seed": self.signal.seed,
                       "realized_margin": requirement_margin(self.signal.information, self.requirement),
                       "peak": np.max(np.abs(u), axis=0),
                       "output_power": np.mean(y_exp**2, axis=0),
                       "output_peak": np.max(np.abs(y_exp), axis=0),
                       "cross_correlation": float(np.corrcoef(u.T)[0, 1]),
                       "sha256": signal_digest(u)},
            "validation": None,
            "empirical_power": {k: _empirical_dict(e, 1 if k == "design" else nu, self.signal.total_power)
                                for k, e in self.empirical_power.items()},
            "timing": self.timing,
            "notes": list(self.notes),
        }
        cal, white = (out["empirical_power"].get(k, {}).get("value") for k in ("design", "white"))
        if cal is not None:
            # shape against shape at equal evidence (> 1: the design's shape is cheaper)
            out["design"]["calibrated_power"] = cal
            out["design"]["calibrated_power_ratio"] = None if white is None or not cal > 0 else white / cal
        if self.validation is not None:
            v = self.validation.summary()
            v["meets_alpha"] = None if v["fraction_app_ok"] is None else \
                meets_alpha(v["fraction_app_ok"], ex.alpha, v["runs"])
            out["validation"] = v
        return out


def _white_information(structure, N: int, total_power: float) -> np.ndarray:
    """N Ī of independent white inputs of equal power and this total."""
    basis = mimo_information_basis(structure, 0)
    nu = basis.coefficients.shape[1]
    return N * basis.information(total_power / nu * np.eye(nu)[None])


def _complex_list(z) -> list:
    """Transmission zeros as [real, imaginary] pairs (JSON has no complex numbers)."""
    return [[float(v.real), float(v.imag)] for v in np.asarray(z, dtype=complex)]


def _total(value, nu: int):
    return None if value is None else nu * value


def _empirical_dict(e, nu: int, realized_power: float) -> dict:
    """A search's summary in total power: a white or PRBS run has ``nu`` channels of unit power
    (nu = 1 for the design's shape, whose unit power is already the total)."""
    return {**e.summary(), "value": _total(e.value, nu), "lower": _total(e.lower, nu),
            "upper": _total(e.upper, nu), "per_channel": e.value if nu > 1 else None,
            "ratio": None if e.value is None else nu * e.value / realized_power}


def _design_dict(d: MIMOMADesign) -> dict:
    R0 = d.correlations[0]
    return {"family": "moving_average", "order": d.order, "total_power": d.total_power,
            "channel_powers": np.diag(R0).copy(),
            "input_correlation": float(R0[0, 1] / np.sqrt(R0[0, 0] * R0[1, 1]))
            if R0[0, 0] > 0 and R0[1, 1] > 0 else 0.0,
            "correlations": d.correlations, "margin": d.margin, "status": str(d.status),
            "information": d.information}


def least_white_power(structure, N: int, requirement, noise_covariance) -> float:
    """The least total power of independent, equal-power white inputs whose information meets
    the requirement: N Ī(p I) ⪰ R with Ī affine in the per-channel power p (bisection on log p).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
    N : int
    requirement : ndarray, shape (d, d)
    noise_covariance : ndarray, shape (ny, ny)

    Returns
    -------
    float
        nu · p (inf when no power reaches the requirement).
    """
    basis = mimo_information_basis(structure, 0, noise_covariance=noise_covariance)
    nu = basis.coefficients.shape[1]

    def margin(p):
        return requirement_margin(N * basis.information(p * np.eye(nu)[None]), requirement)

    lo, hi = 1e-12, 1.0
    while margin(hi) < 0:
        lo, hi = hi, hi * 10
        if hi > 1e12:
            return float("inf")
    while margin(lo) >= 0 and lo > 1e-300:
        lo /= 10
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        lo, hi = (lo, mid) if margin(mid) >= 0 else (mid, hi)
    return float(nu * hi)


def design_mimo_experiment(scenario, *, runs: int | None = None, seed: int | None = None, jobs: int = 1,
                           progress: bool = False, checkpoint_dir=None,
                           resume: bool = False) -> MIMODesignResult:
    """Run a multivariable design scenario (see the module docstring).

    Parameters
    ----------
    scenario : MIMODesignScenario, str or path
    runs : int, optional
        Monte Carlo experiments (0: no validation; default: the scenario's).
    seed : int, optional
        Root seed of the realization and the Monte Carlo (default: the scenario's).
    jobs : int
        Parallel workers of the Hessian and the Monte Carlo (the numbers do not depend on it).
    progress : bool
        Phase lines and bars on stderr.
    checkpoint_dir : path, optional
        Where finished Monte Carlo chunks are logged (``validation.jsonl``), and the least-power
        searches' outcomes (``power_search.jsonl``).
    resume : bool
        Reuse what is logged there by the same scenario, runs and seed.

    Returns
    -------
    MIMODesignResult
    """
    s = scenario if isinstance(scenario, MIMODesignScenario) else load_scenario(scenario)
    seed, runs = seed_and_runs(s, seed, runs)
    ex, app, ds = s.experiment, s.application, s.design
    timing, notes = {}, []
    per_power = search_runs(s, runs, notes) if runs else 0
    structure = s.model.build()
    Lam = structure.noise_covariance
    cost = MIMOApplicationCost(structure, app.reference(), app.rule)
    t = time.perf_counter()
    phase(progress, f"V''_app by {s.hessian.method} differences of closed-loop simulations")
    hess = s.hessian.estimate(cost, gamma=s.experiment.gamma, jobs=jobs)
    H, low = psd_part(hess.matrix)
    timing["hessian"] = time.perf_counter() - t
    if low < -1e-6 * max(np.abs(hess.matrix).max(), 1e-300):
        notes.append(f"V''_app estimate had a negative eigenvalue {low:.3g}; its PSD part is used")
    q, k = chi2_quantile(ex.alpha, ex.dof, H)
    R = ex.gamma * q / 2 * H
    t = time.perf_counter()
    phase(progress, f"the {'least-power' if ds.objective == 'input_power' else ds.objective + '-optimal'} "
                    f"MA({ds.order}) matrix spectrum")
    how = {"channel_power": ds.channel_power, "noise_covariance": Lam, "objective": ds.objective,
           "power_budget": ds.power_budget, "output_power": ds.output_power}
    design = design_mimo_ma(structure, ex.N, ds.order, R, cross_spectrum=ds.cross_spectrum, **how)
    diagonal = None
    if ds.compare_diagonal:
        try:
            diagonal = design_mimo_ma(structure, ex.N, ds.order, R, cross_spectrum=False, **how)
        except InfeasibleDesignError as exc:   # a finding, not a failure: correlation is necessary
            notes.append(f"uncorrelated inputs cannot meet the requirement under these bounds: {exc}")
    notes += _status_notes(design, diagonal)
    white = least_white_power(structure, ex.N, R, Lam)
    timing["design"] = time.perf_counter() - t
    root = np.random.SeedSequence(seed)
    ss_signal, ss_mc, ss_white, ss_prbs, ss_cal = root.spawn(5)
    phase(progress, "the realization whose own information meets the requirement")
    signal = _realize(ds, design, structure, ex.N, R, ss_signal, notes)
    validation = None
    if runs:
        t = time.perf_counter()
        validation = _monte_carlo(s, structure, signal, H, q, cost, runs, ss_mc, jobs, progress,
                                  checkpoint_log(checkpoint_dir, s, runs, seed, resume))
        timing["validation"] = time.perf_counter() - t
    empirical = {}
    if per_power:
        t = time.perf_counter()
        empirical = _empirical_powers(s, structure, cost, H, signal, per_power, (ss_white, ss_prbs, ss_cal),
                                      jobs, progress, search_log(checkpoint_dir, s, runs, seed, resume))
        timing["empirical_power"] = time.perf_counter() - t
        search_note(empirical, timing["empirical_power"], sum(timing.values()), notes)
    return MIMODesignResult(s, structure, Lam, hess, H, q, k, R, design, diagonal, white, signal, validation,
                            seed, runs, timing, notes, empirical)


def _empirical_powers(s, structure, cost, H, signal, runs, seeds, jobs, progress, log) -> dict:
    """The least total powers meeting α by Monte Carlo (``runs`` per power): independent white
    and PRBS inputs, and the realized signal's own shape (the calibrated design)."""
    ex, nu = s.experiment, signal.values.shape[1]
    out = {}
    for kind, ss in zip(("white", "prbs", "design"), seeds, strict=True):
        what = "calibrated design's (its shape scaled)" if kind == "design" else f"least {kind}"
        phase(progress, f"the {what} power meeting α ({runs} runs per power)")
        out[kind] = least_power_for_alpha(
            structure, 1.0, ex.N, alpha=ex.alpha, gamma=ex.gamma, cost=cost, hessian=H, kind=kind,
            runs=runs, start=signal.total_power / (1 if kind == "design" else nu), seed=ss, jobs=jobs,
            signal=signal.values if kind == "design" else None,
            progress=(lambda line: phase(True, line)) if progress else None, checkpoint=log)
    return out


def _status_notes(design, diagonal) -> list:
    """What an inaccurate SDP means for each design."""
    notes = []
    if design.status is not Status.OPTIMAL:
        notes.append(f"the design's SDP ended {design.status} (solver tolerance not reached); the realized "
                     "signal is calibrated by its own information, not by the design's")
    if diagonal is not None and diagonal.status is not Status.OPTIMAL:
        notes.append(f"the uncorrelated design's SDP ended {diagonal.status}: its power, a comparison "
                     "only, holds to the solver's tolerance")
    return notes


def _realize(ds, design, structure, N: int, R, seed, notes) -> CalibratedSignal:
    """The signal played: the least-power draw meeting R (the power objective), or the draw
    best in the design's criterion at the power budget (A, D, E)."""
    if ds.objective == "input_power":
        return calibrated_realization(design, structure, N, seed=seed)
    signal = budget_realization(design, structure, N, ds.power_budget, ds.objective, seed=seed)
    margin = requirement_margin(signal.information, R)
    if margin < 0:
        notes.append(f"the realized signal at the power budget misses the requirement (margin {margin:.3g}): "
                     "the budget buys less than the application asks; the Monte Carlo shows what it gives")
    return signal


def _monte_carlo(s, structure, signal, H, q, cost, runs, seed, jobs, progress, checkpoint):
    """The Monte Carlo proof of the realized signal (white inputs of its power beside it)."""
    ex = s.experiment
    phase(progress, f"Monte Carlo proof: {runs} identifications with the design and white noise")
    bar = validation_bar(progress, runs)
    try:
        return validate_design(
            structure, 1.0, signal.values, hessian=H, information=signal.information / ex.N,
            gamma=ex.gamma, r2=q, runs=runs, cost=cost, white=s.validation.white, seed=seed, jobs=jobs,
            progress=None if bar is None else (lambda n: bar.update(n)), checkpoint=checkpoint)
    finally:
        if bar is not None:
            bar.close()


def write_mimo_outputs(result: MIMODesignResult, out, *, figures: bool = True,
                       provenance: dict | None = None) -> list:
    """input.csv (the realized channels u1, u2), the figures, result.json and report.html.

    Parameters
    ----------
    result : MIMODesignResult
    out : path
        The results folder.
    figures : bool
    provenance : dict, optional

    Returns
    -------
    list of Path
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_signal(out / "input.csv", result.signal.values, Ts=result.scenario.model.Ts)]
    if figures:
        paths.append(mimo_plots.mimo_spectrum_figure(out / "spectrum.png", result))
        if result.validation is not None:
            paths.append(mimo_plots.mimo_estimates_figure(out / "estimates.png", result))
    return write_result(result, out, paths, provenance)
