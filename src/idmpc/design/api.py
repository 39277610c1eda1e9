"""Input design: the least-costly experiment, its duals, and the white-noise reference."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from idmpc.design.certify import certify_positive
from idmpc.design.constraints import AmplitudeBound, ApplicationEllipsoid, SpectrumBound
from idmpc.design.families import (
    FlatMultisine,
    MovingAverage,
    Multisine,
    affine_maps,
)
from idmpc.design.problem import (
    LARGE_PSD_ORDER,
    Experiment,
    InfeasibleDesignError,
    build,
    diagnose,
    solve_problem,
)
from idmpc.design.realization import realize_design
from idmpc.design.result import DesignResult
from idmpc.errors import InputError, SolverError, UnstableClosedLoopError
from idmpc.signals.realize import caratheodory_fejer, max_entropy_spectrum
from idmpc.spectra import LineSpectrum, MovingAverageSpectrum
from idmpc.status import Status

__all__ = ["best_accuracy", "design_input", "shortest_experiment", "white_noise_power"]

ACTIVE_TOL = 1e-5


def _spectrum(family, c):
    if isinstance(family, FlatMultisine):
        return LineSpectrum(family.frequencies, max(c[0], 0.0) * family.shares())
    if isinstance(family, Multisine):
        return LineSpectrum(family.frequencies, np.maximum(c, 0.0))
    if isinstance(family, MovingAverage):
        return MovingAverageSpectrum(c)     # (certified nonnegative by certify_positive)
    c = c.copy()
    vals = np.linalg.eigvalsh(np.array([[c[abs(i - j)] for j in range(c.size)] for i in range(c.size)]))
    if c.size == 1 or vals[0] > 1e-8 * vals[-1]:
        return max_entropy_spectrum(c)
    return caratheodory_fejer(c, tol=1e-7)


def constraint_slack(kind_tuple) -> float | None:
    """The slack of one constraint group at the solution (≥ 0 when it holds; small: active).

    Parameters
    ----------
    kind_tuple : tuple
        What the constraint's slack function returns: ``("lmi", lhs, rhs)`` (λ_min of
        lhs − rhs, relative), ``("vec", lhs, rhs)`` (min of lhs − rhs, relative),
        ``("power", P, lower, upper)`` or ``("variance", I, dG, scale)``.

    Returns
    -------
    float or None
        None where the solution has no value.
    """
    kind = kind_tuple[0]
    if kind == "lmi":
        _, lhs, rhs = kind_tuple
        rhs_v = rhs.value if hasattr(rhs, "value") else rhs
        M = lhs.value - rhs_v
        scale = max(np.max(np.abs(lhs.value)), 1e-300)
        return float(np.linalg.eigvalsh(0.5 * (M + M.T))[0] / scale)
    if kind == "vec":
        _, lhs, rhs = kind_tuple
        lv = lhs.value if hasattr(lhs, "value") else lhs
        rv = rhs.value if hasattr(rhs, "value") else rhs
        return float(np.min((np.asarray(lv) - np.asarray(rv)) / np.maximum(np.abs(rv), 1e-12)))
    if kind == "power":
        _, P, lo, hi = kind_tuple
        v = float(P.value)
        s = []
        if lo is not None:
            s.append((v - lo) / max(abs(lo), 1e-12))
        if hi is not None:
            s.append((hi - v) / max(abs(hi), 1e-12))
        return float(min(s))
    if kind == "variance":   # 1 − max_ω Var G(ω)/bound(ω), from the information at the optimum
        _, I_expr, dG, scale = kind_tuple
        Iv = np.asarray(I_expr.value, dtype=float)
        try:
            sol = np.linalg.solve(0.5 * (Iv + Iv.T), dG.T)
        except np.linalg.LinAlgError:
            return None
        ratio = np.real(np.einsum("ji,ij->j", dG.conj(), sol)) * scale
        return float(1.0 - np.max(ratio))
    return None


def _family_name(family) -> str:
    return family.name


def _design_core(model, experiment, family, constraints=(), *, objective="input_power",
                 weights=None, power_budget=None, white_reference=True, solver=None,
                 accept_inaccurate=False):
    return design_input(model, experiment, family, constraints, objective=objective,
                        weights=weights, power_budget=power_budget,
                        white_reference=white_reference, solver=solver,
                        accept_inaccurate=accept_inaccurate, _amplitude_loop=False)


def design_input(model, experiment: Experiment, family, constraints=(), *,
                 objective: str = "input_power", weights=None, power_budget: float | None = None,
                 white_reference: bool = True, solver: str | None = None,
                 accept_inaccurate: bool = False, _amplitude_loop: bool = True) -> DesignResult:
    """The optimal input (or reference) spectrum for ``model`` at its θ₀.

    Parameters
    ----------
    model : idmpc model at θ₀.
    experiment : Experiment
        N, λ₀ and (closed loop) the fixed controller.
    family : PartialCorrelation, MovingAverage or Multisine
    constraints : sequence
        Any of :mod:`idmpc.design.constraints`.
    objective : str
        "input_power" (default), "output_power", "reference_power", "weighted"
        (with ``weights``), or the classical "A", "E", "D" criteria (with a power budget).
    power_budget : float, optional
        Upper bound on the designed power (for A/E/D).
    white_reference : bool
        Also solve with a white input to report the power it needs and the ratio.
    accept_inaccurate : bool
        Return a result the solver flags 'optimal_inaccurate' instead of raising
        :class:`~idmpc.errors.SolverError`.

    Returns
    -------
    DesignResult
        The optimal spectrum, its powers and information, the active constraints and the
        white-noise reference.

    Raises
    ------
    InfeasibleDesignError
        The constraints contradict; the message names the groups at fault.
    SolverError
        The solvers failed or returned an inaccurate answer.

    Examples
    --------
    >>> model = idmpc.fir([0.5, 0.3, 0.2])
    >>> need = idmpc.ApplicationEllipsoid(np.ones((3, 3)), gamma=100.0, dof="rank")   # the static gain
    >>> experiment = idmpc.Experiment(N=500, lambda0=0.1)
    >>> d = idmpc.design_input(model, experiment, idmpc.PartialCorrelation(3), [need])
    >>> round(d.power_ratio, 4)   # a constant input needs a third of white noise's power (theory §9)
    3.0
    """
    t0 = time.perf_counter()
    amp = [x for x in constraints if isinstance(x, AmplitudeBound)]
    if amp and isinstance(family, Multisine) and _amplitude_loop:
        return _design_with_amplitude(model, experiment, family, constraints, amp[0], t0,
                                      objective=objective, weights=weights,
                                      power_budget=power_budget, white_reference=white_reference,
                                      solver=solver, accept_inaccurate=accept_inaccurate)
    if experiment.controller is not None and _amplitude_loop:
        check_experiment_loop(model, experiment.controller)
    maps = affine_maps(model, experiment.lambda0, family, controller=experiment.controller)
    built = build(model, experiment, family, constraints, objective=objective, weights=weights,
                  maps=maps, power_budget=power_budget)
    large = isinstance(family, MovingAverage) and family.order > LARGE_PSD_ORDER
    status, solver_used, _ = solve_problem(built, solver, large_cone=large)
    status, solver_used, confirmed_by, pre_notes = _second_opinion(built, status, solver_used, solver)
    _refuse(status, accept_inaccurate, confirmed_by, lambda: diagnose(model, experiment, family, constraints,
                                                                   maps))
    notes = list(pre_notes)
    c = certify_positive(family, np.asarray(built.c.value, dtype=float), notes)
    white = (None, None) if not white_reference else _white_reference(
        model, experiment, family, constraints, built, objective, weights, solver, notes)
    return _result(built, family, c, objective, white, solver_used, status, experiment, notes, t0)


def _result(built, family, c, objective, white, solver_used, status, experiment, notes, t0) -> DesignResult:
    """The DesignResult of a solved design SDP (``white``: the white reference's power and
    objective value)."""
    slacks = {name: constraint_slack(fn()) for name, _, fn in built.groups}
    active = [n for n, s in slacks.items() if s is not None and s <= ACTIVE_TOL]
    info = np.asarray(built.exprs["I"].value, dtype=float)
    per_power = objective.endswith("power") or objective == "weighted"   # objectives in power units
    return DesignResult(
        family=_family_name(family), order=family.order, parameters=c,
        frequencies=family.frequencies if isinstance(family, Multisine) else None,
        spectrum=_spectrum(family, c), objective=objective,
        objective_value=float(built.problem.value) * (built.sigma if per_power else 1.0),
        input_power=float(built.exprs["Pu"].value), output_power=float(built.exprs["Py"].value),
        reference_power=float(built.exprs["Pr"].value) if experiment.closed_loop else None,
        information=0.5 * (info + info.T), white_noise_power=white[0],
        white_objective_value=white[1] if per_power else None,
        active=active, slacks=slacks, solver=solver_used, status=status,
        seconds=time.perf_counter() - t0, N=experiment.N, lambda0=experiment.lambda0,
        closed_loop=experiment.closed_loop, notes=notes,
        period=family.period if isinstance(family, Multisine) else None,
    )


def _worst_slack(built) -> float:
    """The most violated constraint group's slack (≥ 0: every constraint holds)."""
    slacks = (constraint_slack(fn()) for _, _, fn in built.groups)
    return min((v for v in slacks if v is not None), default=0.0)


def _refuse(status, accept_inaccurate: bool, confirmed_by: str, culprits) -> None:
    """Raise for a design status that has no answer to give (``culprits()``: the constraint
    groups at fault in an infeasible one)."""
    if status == "infeasible":
        culprits = culprits()
        which = (" and ".join(culprits) + " conflict") if len(culprits) > 1 else (
            f"{culprits[0]} cannot hold with the others" if culprits else
            "no single constraint is at fault (several conflict, or the family is too restrictive)")
        raise InfeasibleDesignError(
            f"the design is infeasible (certified by {confirmed_by}): {which}. Relax one (a lower γ "
            "or α, a larger N, a looser power or spectrum bound, a richer spectrum family) or drop it")
    if status == "unbounded":
        raise SolverError("the design problem is unbounded: the objective needs a bound "
                          "(add a power budget)")
    if status == "optimal_inaccurate" and not accept_inaccurate:
        raise SolverError("the design SDP was solved only inaccurately; rescale the problem or "
                          "pass accept_inaccurate=True to see the inaccurate answer")


def _second_opinion(built, status, solver_used: str, solver: str | None):
    """(status, solver used, who certified it, notes) after a second solver is asked where
    the first one's answer cannot be trusted alone: an infeasibility certificate (an artefact
    of scaling, at times) and a first-order (SCS) solution that misses a constraint."""
    confirmed_by, pre_notes = solver_used, []
    if status == "infeasible" and solver is None:
        # an interior-point solver's infeasibility certificate can be an artefact of scaling
        # (seen: a zero application Hessian with an output-power floor on a 500-line grid);
        # a second, independent solver must agree before the user is told "infeasible"
        other = "SCS" if solver_used == "CLARABEL" else "CLARABEL"
        try:
            status2, _, _ = solve_problem(built, other)
        except SolverError:
            status2 = Status.FAILED
        if status2 == "optimal":
            worst = _worst_slack(built)
            if worst >= -1e-7:
                status, solver_used = Status.OPTIMAL, other
                pre_notes.append(f"{confirmed_by} reported the design infeasible; {other} solved it "
                                 "with every constraint met to 1e-7 (its solution is used)")
            else:
                raise SolverError(f"the design SDP is ambiguous: {confirmed_by} reports it infeasible, "
                                  f"{other} finds a point violating a constraint by {-worst:.2g}; "
                                  "rescale the problem (the constraints' units) and retry")
        elif status2 == "infeasible":
            confirmed_by = f"{confirmed_by} and {other}"
    if status == "optimal" and solver_used == "SCS" and solver is None:
        # a first-order solution: accept it only if every constraint holds to 1e-7
        worst = _worst_slack(built)
        if worst < -1e-7:
            status, solver_used, _ = solve_problem(built, "CLARABEL")
    return status, solver_used, confirmed_by, pre_notes


def _white_reference(model, experiment, family, constraints, built, objective, weights, solver, notes):
    """(power, objective value) of the white input (for a line family: equal power on its
    lines) that meets the same constraints; notes say what it leaves out."""
    flat_already = isinstance(family, FlatMultisine)
    if not (flat_already or (isinstance(family, MovingAverage) and family.order == 1)):
        kept = [x for x in constraints if not isinstance(x, AmplitudeBound | SpectrumBound)]
        if len(kept) < len(constraints):
            notes.append("the white-noise reference ignores amplitude and per-line spectrum bounds")
        # white noise, or, for a line family, equal power on its lines (white noise may be
        # impossible there: an integrating plant has infinite information from power at DC)
        flat = FlatMultisine(family.frequencies) if isinstance(family, Multisine) else MovingAverage(1)
        if isinstance(family, Multisine):
            notes.append("the white reference is a flat multisine on the design's grid")
        try:
            wres = design_input(model, experiment, flat, kept,
                                objective="input_power" if objective in ("A", "E", "D") else objective,
                                weights=weights, white_reference=False, solver=solver)
            white, white_obj = wres.designed_power, wres.objective_value
        except InfeasibleDesignError:
            white = white_obj = float("inf")
            notes.append("no white input meets the constraints")
    else:
        white = float(built.exprs["Pr" if experiment.closed_loop else "Pu"].value)
        white_obj = float(built.problem.value) * built.sigma
    return white, white_obj


def _design_with_amplitude(model, experiment, family, constraints, amp, t0, **kw):
    """Meet |u| ≤ A on the realized multisine.

    Solve with P ≤ (A/κ)², starting from κ = 1 (any signal with peak A has power
    ≤ A²) or ``amp.crest_factor``; realize one period, and while the realized peak
    exceeds A, re-solve with κ the crest factor realized so far. An infeasible SDP
    means the amplitude and the other constraints conflict.
    """
    P = family.period or 2 * int(np.ceil(np.pi / np.min(np.diff(np.sort(family.frequencies)))))
    others = [x for x in constraints if not isinstance(x, AmplitudeBound)]
    kappa = amp.crest_factor if amp.crest_factor_given else 1.0
    cons = [*others, dataclasses.replace(amp, crest_factor=kappa)]
    for attempt in range(8):
        res = _design_core(model, experiment, family, cons, **kw)
        sig = realize_design(res, P, period=P)
        peak = float(np.max(np.abs(sig.values)))
        if peak <= amp.amplitude * (1 + 1e-9):
            res.notes.append(f"amplitude: realized peak {peak:.6g} ≤ {amp.amplitude:g} (crest "
                             f"factor {sig.crest_factor:.4g}) after {attempt + 1} solve(s)")
            return dataclasses.replace(res, seconds=time.perf_counter() - t0)
        kappa = max(kappa * 1.002, sig.crest_factor * 1.002)
        cons = [*others, dataclasses.replace(amp, crest_factor=kappa)]
    raise InfeasibleDesignError(
        f"amplitude: the realized multisine still peaks at {peak:.4g} > {amp.amplitude:g}; allow a "
        "larger amplitude, a longer experiment or a lower γ")


def check_experiment_loop(model, controller) -> None:
    """Refuse a closed-loop experiment whose loop u = r − C y around G(θ₀) is unstable.

    The closed-loop poles are the roots of den_G den_C + num_G num_C (in q⁻¹); with an
    unstable loop the "designed" spectra describe signals that do not exist.
    """
    tf = getattr(model, "transfer_functions", None)
    if tf is None and hasattr(model, "discretize"):
        tf = model.discretize().transfer_functions
    if tf is None:
        return
    (num, den), _ = tf()
    from numpy.polynomial import polynomial as Pn

    char = Pn.polyadd(Pn.polymul(den, controller.den), Pn.polymul(num, controller.num))
    char = np.trim_zeros(np.asarray(char, float), "b")
    if char.size < 2:
        return
    # in q⁻¹: c0 + c1 q⁻¹ + … = 0  ⇔  c0 zⁿ + c1 zⁿ⁻¹ + … = 0
    poles = np.roots(char)
    r = float(np.max(np.abs(poles))) if poles.size else 0.0
    if not r < 1.0:
        raise UnstableClosedLoopError(
            f"experiment: the loop u = r − C(q) y with controller_num {controller.num.tolist()}, "
            f"controller_den {controller.den.tolist()} is unstable around the true system (largest "
            f"closed-loop pole |z| = {r:.4g} ≥ 1); choose a stabilizing controller", field="experiment")


def white_noise_power(model, experiment: Experiment, constraints=(), **kw) -> float:
    """Least white-input (reference) power meeting ``constraints``.

    Parameters
    ----------
    model : model
        At θ₀.
    experiment : Experiment
        N, λ₀, the feedback.
    constraints : sequence
        The constraints to meet.
    **kw
        Passed to :func:`design_input`.

    Returns
    -------
    float
        The least white power.
    """
    return design_input(model, experiment, MovingAverage(1), constraints, white_reference=False,
                        **kw).designed_power


def _dual(model, experiment, family, constraints, power, variable, solver):
    if not any(isinstance(c, ApplicationEllipsoid) for c in constraints):
        raise InputError("this dual needs an ApplicationEllipsoid constraint")
    maps = affine_maps(model, experiment.lambda0, family, controller=experiment.controller)
    built = build(model, experiment, family, constraints, maps=maps, scale_variable=variable,
                  power_budget=power)
    status, _, _ = solve_problem(built, solver)
    if status != "optimal":
        raise SolverError(f"the dual design problem ended with status {status}")
    return float(built.scale_var.value), built


def shortest_experiment(model, experiment: Experiment, family, constraints, *, power: float,
                        solver: str | None = None) -> tuple[int, DesignResult | None]:
    """The least N for which a spectrum of power ≤ ``power`` meets the application constraint.

    Maximizes t = 1/N with I ⪰ t (γ λ₀ χ²/2) V''; returns (⌈1/t⌉, None).

    Parameters
    ----------
    model : model
        At θ₀.
    experiment : Experiment
        λ₀ and the feedback (its N is ignored).
    family : object
        The spectrum family.
    constraints : sequence
        The design's constraints.
    power : float
        The power budget.
    solver : str, optional
        The cvxpy solver.

    Returns
    -------
    N : int
        The least number of samples.
    result : None
        (Reserved.)
    """
    t, _ = _dual(model, experiment, family, constraints, power, "inverse_N", solver)
    if t <= 0:
        raise SolverError("no experiment length meets the constraint with this power")
    return int(np.ceil(1.0 / t - 1e-9)), None


def best_accuracy(model, experiment: Experiment, family, constraints, *, power: float,
                  solver: str | None = None) -> float:
    """The largest γ that a spectrum of power ≤ ``power`` can guarantee with N samples.

    Parameters
    ----------
    model : model
        At θ₀.
    experiment : Experiment
        N, λ₀, the feedback.
    family : object
        The spectrum family.
    constraints : sequence
        The design's constraints (an ApplicationEllipsoid among them).
    power : float
        The power budget.
    solver : str, optional
        The cvxpy solver.

    Returns
    -------
    float
        The largest γ.
    """
    g, _ = _dual(model, experiment, family, constraints, power, "gamma", solver)
    return g

