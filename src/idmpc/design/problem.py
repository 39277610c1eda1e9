"""The least-costly experiment as an SDP (theory §5), with every constraint of
:mod:`idmpc.design.constraints`, solved by CVXPY (Clarabel, SCS as fallback).

Numerics: the spectrum parameters are scaled by σ, the input power a white input
would need (so the solver sees c̃ = c/σ of order one), and every information LMI
is multiplied on both sides by T = R^(−1/2), R the reference matrix (information of
that white input plus the requirement), a congruence that keeps the feasible set and
puts the LMIs near the identity even when the parameters are strongly correlated (the
coefficients of an OE model of an integrating plant: a diagonal scaling left that
design unsolvable); diag(R)^(−1/2) where R is singular.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.design.constraints import (
    AmplitudeBound,
    ApplicationEllipsoid,
    DesignContext,
    PowerBound,
)
from idmpc.design.families import (
    AffineMaps,
    affine_maps,
)
from idmpc.errors import InfeasibleDesignError, InputError, InputTypeError, NotFiniteError, SolverError
from idmpc.status import Status, from_cvxpy

__all__ = ["Experiment", "InfeasibleDesignError", "build", "solve_problem"]

from idmpc._vocabulary import OBJECTIVES
from idmpc.models.feedback import as_feedback


@dataclass(frozen=True, eq=False)
class Experiment:
    """The identification experiment.

    Parameters
    ----------
    N : int
        Number of samples.
    lambda0 : float
        Noise variance λ₀.
    controller : LinearFeedback, PController, unconstrained LinearMPC or LTI system, optional
        Closed-loop experiment u = r − C(q) y (the design is then the reference's
        spectrum); None for open loop. Converted by :func:`idmpc.models.feedback.as_feedback`.

    Examples
    --------
    >>> idmpc.Experiment(N=500, lambda0=0.1).closed_loop
    False
    """

    N: int
    lambda0: float
    controller: object | None = None

    def __post_init__(self):
        _checks.integer(self.N, "N", minimum=1)
        _checks.positive(self.lambda0, "lambda0")
        object.__setattr__(self, "controller", as_feedback(self.controller, what="controller"))

    @property
    def closed_loop(self) -> bool:
        return self.controller is not None


def generalized_eig_max(A: np.ndarray, B: np.ndarray) -> float:
    """max λ with A v = λ B v (B PSD, possibly singular): the least s with s B ⪰ A.

    Parameters
    ----------
    A : ndarray, shape (d, d)
        Symmetric.
    B : ndarray, shape (d, d)
        Symmetric PSD.

    Returns
    -------
    float
        ≥ 0; inf where A is positive outside the range of B.
    """

    w, V = np.linalg.eigh(0.5 * (B + B.T))
    keep = w > 1e-12 * max(w.max(), 1e-300)
    if not np.any(keep):
        return np.inf
    # restricted to range(B); A must vanish outside it for a finite answer
    Vr = V[:, keep] / np.sqrt(w[keep])
    Ar = Vr.T @ A @ Vr
    lam = float(np.linalg.eigvalsh(0.5 * (Ar + Ar.T))[-1])
    Vn = V[:, ~keep]
    if Vn.size and np.linalg.eigvalsh(Vn.T @ A @ Vn)[-1] > 1e-9 * max(np.abs(A).max(), 1e-300):
        return np.inf
    return max(lam, 0.0)


@dataclass
class _Built:
    problem: object
    c: object
    sigma: float
    T: np.ndarray
    groups: list  # (name, [constraints], slack function) for diagnosis/activity
    scale_var: object | None
    maps: AffineMaps
    exprs: dict


def _unit_direction(maps: AffineMaps) -> np.ndarray:
    """Information per unit power of a flat spectrum of the family (white / equal lines)."""
    if maps.kind in ("lines", "segments"):
        return maps.info.sum(axis=0) / maps.info.shape[0]
    return maps.info[0]


def build(model, experiment: Experiment, family, constraints=(), *, objective="input_power",
          weights=None, maps: AffineMaps | None = None, scale_variable: str | None = None,
          power_budget: float | None = None) -> _Built:
    """Assemble the cvxpy problem (see :func:`idmpc.design.design_input` for the meaning)."""
    import cvxpy as cp

    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    lam, N = experiment.lambda0, experiment.N
    maps = maps or affine_maps(model, lam, family, controller=experiment.controller)
    K, d = maps.info.shape[0], maps.info.shape[1]
    sigma, T, dg = _scaling(maps, constraints, N, lam, power_budget)

    ct = cp.Variable(K, name="c_scaled")
    c = sigma * ct
    F = maps.info.reshape(K, d * d).T
    I_flat = maps.info0.ravel() + F @ c
    I_expr = cp.reshape(I_flat, (d, d), order="C")
    I_expr = 0.5 * (I_expr + I_expr.T)
    TIT = T @ I_expr @ T
    Pu = maps.input0 + maps.input_k @ c
    Py = maps.output0 + maps.output_k @ c
    Pr = maps.reference_k @ c
    # a segment design's reference power is its excitation's (a plant's own feedback adds to it)
    power = {"input": Pu, "output": Py,
             "reference": Pr if experiment.closed_loop or maps.kind == "segments" else Pu}
    cons = family.sdp_positivity(ct, sigma) if hasattr(family, "sdp_positivity") else None
    if cons is None:
        raise InputTypeError(f"unknown spectrum family {type(family).__name__}: a family needs an "
                             "sdp_positivity(scaled, sigma) method")
    t_var = cp.Variable(nonneg=True, name=scale_variable) if scale_variable else None
    ctx = DesignContext(model, family, N, lam, experiment.closed_loop, T, TIT, I_expr, sigma, ct, c, power,
                        maps, scale_variable, t_var)
    groups = []   # (name, [constraints], slack function) for the diagnosis and the activity
    for con in constraints:
        if not hasattr(con, "sdp_constraints"):
            raise InputTypeError(f"unknown constraint {type(con).__name__}: a design constraint needs "
                                 "a name and an sdp_constraints(ctx) method")
        items, slack_fn = con.sdp_constraints(ctx)
        cons.extend(items)
        groups.append((con.name, items, slack_fn))
    if power_budget is not None:
        cons.append(power["reference" if experiment.closed_loop else "input"] / sigma <= power_budget / sigma)

    obj = _objective(objective, weights, power, sigma, T, TIT, I_expr, dg, t_var, power_budget, constraints)
    prob = cp.Problem(obj, cons)
    _check_finite_data(prob)
    return _Built(prob, c, sigma, T, groups, t_var, maps,
                  {"I": I_expr, "Pu": Pu, "Py": Py, "Pr": Pr})


def _check_finite_data(prob) -> None:
    """Refuse a problem whose data overflowed or is NaN before a solver sees it (cvxpy's own
    error names no setting): the settings that scale the data are the likely cause."""
    import scipy.sparse as sp

    for const in prob.constants():
        v = const.value
        data = v.data if sp.issparse(v) else np.asarray(v)
        if not np.all(np.isfinite(data)):
            raise NotFiniteError(
                "the design problem's data is not finite (a requirement or a power overflowed "
                "float64, or is NaN): a setting is out of range — check experiment.gamma, "
                "experiment.N, the noise variance and the constraints' bounds", field="experiment")


# Above this MA order an interior-point method on the M × M PSD cone of the trace
# parametrization is slow (its dense cone Hessian costs O(M⁶) per iteration: measured
# 7.7 s against SCS's 0.14 s at M = 80 on this machine, same optimum to 1e-10), so SCS
# goes first there and Clarabel is the fallback.
LARGE_PSD_ORDER = 30


def solve_problem(built: _Built, solver: str | None = None, *, large_cone: bool = False
                  ) -> tuple[str, str, float]:
    """Solve with Clarabel (or ``solver``), falling back to SCS; returns (status, solver, seconds)."""
    import cvxpy as cp

    if solver:
        order = [solver]
    else:
        order = ["SCS", "CLARABEL"] if large_cone else ["CLARABEL", "SCS"]
    last = None
    t0 = time.perf_counter()
    for name in order:
        try:
            kw = {"eps": 1e-9, "max_iters": 200_000} if name == "SCS" else {}
            with warnings.catch_warnings():
                # cvxpy warns on inaccurate solutions; the status is translated below instead
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                built.problem.solve(solver=name, **kw)
        except cp.error.SolverError as exc:
            last = f"{name}: {exc}"
            continue
        status = built.problem.status
        if status == cp.OPTIMAL_INACCURATE and name == "CLARABEL":
            # Clarabel 0.11 stops some designs as "almost solved" at its default 1e-8 gap and
            # feasibility tolerances after a step it cannot improve (seen: the OE variance
            # design at N = 100); at 1e-7 the same iterate is certified optimal
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                    built.problem.solve(solver=name, tol_gap_abs=1e-7, tol_gap_rel=1e-7, tol_feas=1e-7)
                status = built.problem.status
            except cp.error.SolverError as exc:
                last = f"{name}: {exc}"
                continue
        if status in (cp.OPTIMAL, cp.INFEASIBLE, cp.UNBOUNDED):
            return from_cvxpy(status), name, time.perf_counter() - t0
        last = f"{name}: status {status}"
    if built.problem.status == cp.OPTIMAL_INACCURATE:
        return Status.OPTIMAL_INACCURATE, order[-1], time.perf_counter() - t0
    raise SolverError(f"design SDP failed with every solver ({last})")


def diagnose(model, experiment, family, constraints, maps) -> list[str]:
    """The constraint groups at fault: those whose removal makes the design feasible.

    (An elastic re-solve would blame whichever constraint is cheapest to violate in
    its own units; removal tests name every member of a conflict instead.)
    """
    names = [getattr(c, "name", type(c).__name__) for c in constraints]
    culprits = []
    for i, name in enumerate(names):
        rest = [c for j, c in enumerate(constraints) if j != i]
        try:
            built = build(model, experiment, family, rest, maps=maps)
            status, _, _ = solve_problem(built)
        except (SolverError, ValueError):
            continue
        if status == "optimal":
            culprits.append(name)
    return culprits


def _scaling(maps: AffineMaps, constraints, N: int, lam: float, power_budget):
    """σ (the scale of the spectrum parameters), the congruence T of the LMIs, and diag R.

    σ is the white (flat) power that meets the application requirement, else the power
    bounds' scale; T = R^(−1/2) with R the information of that white input plus the
    requirement (diag(R)^(−1/2) where R is singular).
    """
    d = maps.info.shape[1]
    app = [c for c in constraints if isinstance(c, ApplicationEllipsoid)]
    # σ: white (flat) power for the application requirement, else from the power bounds
    unit = _unit_direction(maps)
    sigma = 0.0
    for a in app:
        sigma = max(sigma, generalized_eig_max(a.required(N, lam) - maps.info0, unit))
    if not np.isfinite(sigma) or sigma <= 0:
        bounds = [b.upper or b.lower for b in constraints if isinstance(b, PowerBound)]
        bounds = [abs(b) for b in bounds if b]
        sigma = max(bounds) if bounds else (power_budget or 1.0)
    ref = maps.info0 + sigma * unit + sum((a.required(N, lam) for a in app), np.zeros((d, d)))
    dg = np.diag(ref).copy()
    dg[dg <= 1e-300] = 1.0
    # congruence by ref^(-1/2): correlated parameters (the coefficients of a polynomial
    # model) leave a diagonal scaling with LMIs spanning many decades
    lam_ref, V = np.linalg.eigh(0.5 * (ref + ref.T))
    if np.all(np.isfinite(lam_ref)) and lam_ref.min() > 1e-12 * lam_ref.max() > 0:
        T = (V / np.sqrt(lam_ref)) @ V.T
    else:
        T = np.diag(1.0 / np.sqrt(dg))

    return sigma, T, dg


def _objective(objective, weights, power, sigma, T, TIT, I_expr, dg, t_var, power_budget, constraints):
    """The design's cvxpy objective: least (weighted) power, a dual's variable, or A/E/D-optimal."""
    import cvxpy as cp  # lazy: cvxpy loads only when a design is built

    if t_var is not None:
        obj = cp.Maximize(t_var)
    elif objective in ("input_power", "output_power", "reference_power"):
        obj = cp.Minimize(power[objective.split("_")[0]] / sigma)
    elif objective == "weighted":
        w = weights or {}
        unknown = set(w) - {"input", "output", "reference"}
        if unknown or not w:
            raise InputError("weights must map some of 'input', 'output', 'reference' to weights ≥ 0")
        obj = cp.Minimize(sum(float(v) * power[k] for k, v in w.items()) / sigma)
    else:
        has_budget = power_budget is not None or any(
            isinstance(x, AmplitudeBound) or (isinstance(x, PowerBound) and x.upper is not None)
            for x in constraints)
        if not has_budget:
            raise InputError(f"objective {objective!r} maximizes information: it needs a power "
                             "budget (PowerBound(upper=...) or power_budget=...)")
        if objective == "A":
            obj = cp.Minimize(cp.matrix_frac(T, TIT))  # tr(T (TIT)⁻¹ T) = tr(I⁻¹)
        elif objective == "E":
            obj = cp.Maximize(cp.lambda_min(I_expr / float(np.max(dg))))
        else:
            obj = cp.Maximize(cp.log_det(TIT))
    return obj
