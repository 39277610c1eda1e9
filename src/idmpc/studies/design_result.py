"""The result of a linear design study: every stage's output, and result.json's content."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.design.realization import signal_record
from idmpc.studies.common import as_ran

__all__ = ["ExperimentDesign"]


@dataclass(frozen=True, eq=False)
class ExperimentDesign:
    """Every stage's output of :func:`design_experiment`.

    Attributes
    ----------
    scenario : Scenario
        The scenario that ran.
    model : object
        The true model (θ₀).
    cost : ApplicationCost or None
        The application cost (None when the Hessian was given).
    hessian : HessianEstimate or None
        How V''_app was estimated (None when given).
    hessian_matrix : ndarray, shape (d, d)
        V''_app.
    design : DesignResult
        The solved SDP.
    signal : Signal
        The realized input, N samples.
    validation : DesignValidation or None
        The Monte Carlo proof (None without one).
    quantile : float
        χ²_α of the degrees of freedom used.
    dof_used : int
        Those degrees of freedom.
    timing : dict
        Seconds per stage.
    notes : list of str
        What the user should know about this run.
    seed : int, optional
        The root seed that ran.
    runs : int, optional
        The Monte Carlo size that ran.
    constraint_checks : dict
        The design's promises checked by Monte Carlo.
    empirical_power : dict
        "white", "prbs", "design" → the least power meeting α by Monte Carlo.
    coverage_sweep : dict, optional
        The N that restores a short identification coverage, when it fell short.
    boundary_points : ndarray, optional
        θ − θ₀ on V_app = 1/γ that the design used.
    """

    scenario: object
    model: object
    cost: object | None
    hessian: object           # HessianEstimate, or None (a matrix given by the scenario, or none)
    hessian_matrix: np.ndarray
    design: object            # DesignResult
    signal: object            # Signal of length N
    validation: object | None
    quantile: float
    dof_used: int
    timing: dict
    notes: list = field(default_factory=list)
    seed: int | None = None    # the root seed that ran (the scenario's unless overridden)
    runs: int | None = None    # the Monte Carlo size that ran
    constraint_checks: dict = field(default_factory=dict)   # design promises checked by Monte Carlo
    empirical_power: dict = field(default_factory=dict)     # "white"/"prbs"/"design" → EmpiricalPower
    coverage_sweep: dict | None = None    # the N that restores a short E_SI coverage (when it fell short)
    boundary_points: np.ndarray | None = None   # θ − θ₀ on V_app = 1/γ that the design used (if any)

    def to_dict(self) -> dict:
        """result.json's content.

        Returns
        -------
        dict
            The scenario as ran, the model, the Hessian, the design, the signal's statistics, the
            validation, timing and notes, JSON-ready.
        """
        s = self.scenario
        h = self.hessian
        d = self.design
        out = {
            "scenario": as_ran(s.to_dict(used_only=True), self.seed, self.runs),
            "model": {"structure": getattr(self.model, "structure", type(self.model).__name__),
                      "names": list(self.model.names), "theta0": np.asarray(self.model.theta)},
            "spec": {"N": s.experiment.N, "lambda0": s.model.lambda0, "alpha": s.experiment.alpha,
                     "gamma": s.experiment.gamma, "dof": s.experiment.dof,
                     "chi2_quantile": self.quantile, "chi2_dof": self.dof_used,
                     "loop": s.experiment.loop},
            "hessian": {"method": getattr(h, "method", "given"), "matrix": self.hessian_matrix,
                        "eigenvalues": np.linalg.eigvalsh(self.hessian_matrix),
                        "evaluations": getattr(h, "evaluations", 0),
                        "seconds": getattr(h, "seconds", 0.0)},
            "design": {**d.summary(), "signal_power": self.signal.sample_power,
                       "signal_crest_factor": self.signal.crest_factor, "signal_kind": self.signal.kind},
            "signal": signal_record(self.signal, method=s.design.realization, root_seed=self.seed,
                                    closed_loop=s.experiment.loop == "closed",
                                    Ts=getattr(self.model, "Ts", None)),
            "timing": self.timing,
            "notes": self.notes,
        }
        if self.validation is not None:
            out["validation"] = self.validation.summary()
            if self.constraint_checks:
                out["validation"]["constraints"] = self.constraint_checks
            for kind, res in self.empirical_power.items():
                out["validation"][f"{kind}_power_for_alpha"] = res.summary()
            if self.coverage_sweep is not None:
                out["validation"]["coverage_sweep"] = self.coverage_sweep
            white, cal = self.empirical_power.get("white"), self.empirical_power.get("design")
            if white is not None and white.value is not None and d.designed_power > 0:
                out["design"]["empirical_power_ratio"] = white.value / d.designed_power
            if cal is not None and cal.value is not None:
                out["design"]["calibrated_power"] = cal.value
                if white is not None and white.value is not None:
                    # shape against shape at equal evidence (> 1: the design's shape is cheaper)
                    out["design"]["calibrated_power_ratio"] = white.value / cal.value
            if s.application.controller == "none":   # no application set to be inside
                for key in ("fraction_in_app_ellipsoid", "white_fraction_in_app_ellipsoid"):
                    out["validation"][key] = None
        if s.application.controller == "none":
            out["hessian"] = None
        return out
