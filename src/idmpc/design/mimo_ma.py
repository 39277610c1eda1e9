"""The least-power moving-average matrix spectrum for several inputs, and its realization.

A spectrum Φu(ω) = Σ_{|k|≤M} R_k e^{−ikω} (R_{−k} = R_kᵀ) is nonnegative at every frequency
exactly when R_k = Σ_i Q[i, i + k] (blocks of nu × nu) for some Q ⪰ 0 of size (M + 1) nu —
the matrix form of the trace parametrization (Φ = Γᴴ Q Γ with Γ = [I; e^{−iω} I; …]), so
positivity is exact, not sampled on a grid. With Q as the variable,

    minimize  tr R_0   s.t.  N Ī(R) ⪰ R_req,   Q ⪰ 0,   (R_0)_cc ≤ p_c,

Ī affine in the R_k (:func:`~idmpc.identification.mimo_information.mimo_information_basis`).
The realization is exact too: with Q = L Lᵀ (L's blocks L_j, nu × r), the signal
u(t) = Σ_j L_j w(t + j) of white w (unit covariance) has correlations Σ_j L_j L_{j+k}ᵀ = R_k.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from idmpc import _checks
from idmpc.design.calibration import least_amplitude
from idmpc.design.mimo_multisine import channel_bounds, check_requirement, requirement_margin
from idmpc.design.mimo_output import output_power_coefficients
from idmpc.errors import DimensionError, InfeasibleDesignError, InputError, SolverError
from idmpc.identification.mimo_information import mimo_information_basis, sample_information
from idmpc.status import Status, from_cvxpy

__all__ = ["OBJECTIVES", "CalibratedSignal", "MIMOMADesign", "budget_realization", "calibrated_realization",
           "criterion", "design_mimo_ma", "realize_mimo_ma"]


@dataclass(frozen=True, eq=False)
class MIMOMADesign:
    """A designed moving-average matrix spectrum.

    Attributes
    ----------
    correlations : ndarray, shape (M + 1, nu, nu)
        R_0 … R_M (R_k = E u(t + k) u(t)ᵀ).
    gram : ndarray, shape ((M + 1) nu, (M + 1) nu)
        Q ⪰ 0 with R_k = Σ_i Q[i, i + k]: the positivity certificate.
    total_power : float
        tr R_0.
    information : ndarray, shape (d, d)
        N Ī of the design.
    requirement : ndarray, shape (d, d), or None
    margin : float or None
        Smallest eigenvalue of R_req^{-1/2} N Ī R_req^{-1/2} minus 1 (None without a requirement).
    status : Status
    """

    correlations: np.ndarray
    gram: np.ndarray
    total_power: float
    information: np.ndarray
    requirement: np.ndarray
    margin: float
    status: Status

    @property
    def order(self) -> int:
        """M, the largest lag."""
        return self.correlations.shape[0] - 1

    def spectrum(self, omega) -> np.ndarray:
        """Φu(e^{iω}), shape (n_ω, nu, nu), Hermitian PSD.

        Parameters
        ----------
        omega : array_like, shape (n_ω,)
            Frequencies [rad/sample] in [0, π].

        Returns
        -------
        ndarray, shape (n_ω, nu, nu)
            Φu(e^{iω}).
        """
        w = np.asarray(omega, dtype=float).reshape(-1)
        R = self.correlations
        out = np.broadcast_to(R[0].astype(complex), (w.size, *R[0].shape)).copy()
        for k in range(1, R.shape[0]):
            e = np.exp(-1j * k * w)[:, None, None]
            out += R[k] * e + R[k].T * e.conj()
        return out


def _gram_blocks(Q, M: int, nu: int):
    """R_k = Σ_i Q[i, i + k] (blocks) as cvxpy expressions."""
    def block(i, j):
        return Q[i * nu:(i + 1) * nu, j * nu:(j + 1) * nu]
    return [sum(block(i, i + k) for i in range(M + 1 - k)) for k in range(M + 1)]


#: The design objectives: the least total input power, or within a power budget the most
#: information by the A (least Σ var θ̂_i), D (largest det) or E (largest λ_min) criterion.
OBJECTIVES = ("input_power", "A", "D", "E")


def design_mimo_ma(structure, N: int, order: int, requirement, *, channel_power=None,
                   cross_spectrum: bool = True, noise_covariance=None, grid: int = 1024,
                   solver: str = "CLARABEL", objective: str = "input_power",
                   power_budget: float | None = None, output_power=None) -> MIMOMADesign:
    """The least total power moving-average spectrum whose information meets the requirement
    (or, with an A-, D- or E-optimal ``objective``, the most informative one within a budget).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀, with Λ (or pass ``noise_covariance``).
    N : int
        Experiment length [samples].
    order : int
        M, the largest correlation lag.
    requirement : array_like, shape (d, d), or None
        R_req, symmetric PSD: N Ī ⪰ R_req (None: no requirement, with an A/D/E objective).
    channel_power : array_like, shape (nu,), optional
        Bounds on each input's power (R_0)_cc.
    cross_spectrum : bool
        Let the inputs correlate (True), or keep every R_k diagonal (uncorrelated inputs at
        every lag: independent experiments run at once) — to see what the correlation buys.
    noise_covariance : array_like, shape (ny, ny), optional
    grid : int
        Quadrature frequencies of the information (see ``mimo_information_basis``).
    solver : str
    objective : {"input_power", "A", "D", "E"}
        What is optimized (:data:`OBJECTIVES`); A and E act on N Ī in θ's own units.
    power_budget : float, optional
        The total input power tr R_0 allowed (required by A, D and E).
    output_power : array_like, shape (ny,), optional
        Bounds on each output's power caused by the input, E y_i² [output units²]: how far
        the experiment may move the outputs from their operating point
        (:func:`~idmpc.design.mimo_output.output_power_coefficients`).

    Returns
    -------
    MIMOMADesign

    Raises
    ------
    SolverError
        Infeasible or failed, with the solver's status.
    """
    N = _checks.integer(N, "N", minimum=1)
    M = _checks.integer(order, "order", minimum=0)
    basis = mimo_information_basis(structure, M, grid=grid, noise_covariance=noise_covariance)
    C, noise = basis.coefficients, basis.noise
    nu, d = C.shape[1], C.shape[3]
    budget = _check_objective(objective, power_budget, requirement)
    R = None if requirement is None else check_requirement(requirement, d)
    # scaling as in the multisine design: θ by a flat unit-power input's information, power by s
    flat = N * np.einsum("aaij->ij", C[0])
    D = 1.0 / np.sqrt(np.maximum(np.diag(flat + N * noise), 1e-300))
    DD = np.outer(D, D)
    s = (budget if R is None else
         max(np.linalg.eigvalsh(R * DD)[-1], 1e-300) / max(np.linalg.eigvalsh(flat * DD)[-1], 1e-300))
    Q = cp.Variable(((M + 1) * nu, (M + 1) * nu), PSD=True)
    Rk = _gram_blocks(Q, M, nu)
    flatC = (C * DD).reshape(M + 1, nu * nu, d * d)
    terms = [cp.reshape(Rk[k], (nu * nu,), order="C") @ flatC[k] for k in range(M + 1)]
    info = cp.reshape(N * ((noise * DD).reshape(-1) + s * sum(terms)), (d, d), order="C")
    info = 0.5 * (info + info.T)
    cons = [] if R is None else [info >> R * DD]
    if not cross_spectrum and nu > 1:
        cons += [Rk[k][~np.eye(nu, dtype=bool)] == 0 for k in range(M + 1)]
    if channel_power is not None:
        cons.append(cp.diag(Rk[0]) <= channel_bounds(channel_power, nu) / s)
    if output_power is not None:
        cons += _output_bounds(structure, M, grid, Rk, output_power, s)
    white = None if budget is None else N * basis.information(budget / nu * np.eye(nu)[None] *
                                                             np.eye(M + 1)[:, :1, None])
    goal, extra = _goal(objective, info, D, cp.trace(Rk[0]), budget, s, white)
    prob = cp.Problem(goal, cons + extra)
    options = {"cross_spectrum": cross_spectrum, "noise_covariance": noise_covariance, "grid": grid,
               "solver": solver}
    status = _solve(prob, Q, solver, {"channel_power": channel_power, "output_power": output_power,
                                      "power_budget": power_budget if R is not None else None},
                    lambda: _needs(structure, N, M, R, options, output_power is not None))
    return _design(s * Q.value, M, nu, lambda corr: N * basis.information(corr), R, status)


def _design(gram, M: int, nu: int, information, R, status) -> MIMOMADesign:
    """The design from the solver's Gram matrix, made exactly PSD (its tiny negative
    eigenvalues set to zero), its correlations and their information."""
    vals, vecs = np.linalg.eigh(0.5 * (gram + gram.T))
    gram = (vecs * np.maximum(vals, 0.0)) @ vecs.T
    corr = np.array([sum(gram[i * nu:(i + 1) * nu, (i + k) * nu:(i + k + 1) * nu] for i in range(M + 1 - k))
                     for k in range(M + 1)])
    achieved = information(corr)
    return MIMOMADesign(corr, gram, float(np.trace(corr[0])), achieved, R,
                        None if R is None else requirement_margin(achieved, R), status)


def _output_bounds(structure, M: int, grid: int, Rk, output_power, s: float) -> list:
    """E y_i² ≤ p_i for each output, linear in the correlations (in units of s)."""
    c = output_power_coefficients(structure, M, grid=grid)
    ny = c.shape[3]
    bound = np.asarray(output_power, dtype=float).reshape(-1)
    if bound.shape != (ny,) or not np.all(bound > 0):
        raise DimensionError(f"output_power must be {ny} positive bounds, got {output_power!r}",
                             field="output_power")
    return [sum(cp.sum(cp.multiply(Rk[k], c[k, :, :, i])) for k in range(M + 1)) <= bound[i] / s
            for i in range(ny)]


def _check_objective(objective: str, power_budget, requirement) -> float | None:
    """The budget an objective needs (checked), or None for the least-power design."""
    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {', '.join(map(repr, OBJECTIVES))}, got {objective!r}",
                         field="objective")
    if objective == "input_power":
        if requirement is None:
            raise InputError("the least-power design needs a requirement (nothing asks for information "
                             "otherwise: the least power is zero)", field="requirement")
        if power_budget is not None:
            raise InputError("power_budget applies to the A, D and E objectives (the least-power design "
                             "finds its own power)", field="power_budget")
        return None
    if power_budget is None or not power_budget > 0:
        raise InputError(f"objective {objective!r} maximizes information: give power_budget > 0",
                         field="power_budget")
    return float(power_budget)


def _goal(objective: str, info, D, power, budget, s: float, white):
    """(cvxpy objective, extra constraints) in the SDP's scaled variables: ``info`` is N Ī in
    D-scaled θ (diag(D) N Ī diag(D)), powers are in units of s; A and E are normalized by their
    value for ``white`` (N Ī of white inputs at the budget, θ's units) so that the solver
    sees numbers near 1."""
    if objective == "input_power":
        return cp.Minimize(power), []
    cons = [power <= budget / s]
    if objective == "D":                 # det is scale-invariant up to a constant
        return cp.Maximize(cp.log_det(info)), cons
    if objective == "E":                 # λ_min of N Ī in θ's units: of info scaled back
        raw = cp.multiply(info, 1.0 / np.outer(D, D))
        return cp.Maximize(cp.lambda_min(0.5 * (raw + raw.T)) / np.linalg.eigvalsh(white)[0]), cons
    # A: tr (N Ī)⁻¹ = tr(diag(D) info⁻¹ diag(D))
    return cp.Minimize(cp.matrix_frac(np.diag(D), info) / np.trace(np.linalg.inv(white))), cons


def _needs(structure, N: int, M: int, R, options: dict, outputs: bool) -> str:
    """The total, channel (and output) powers of the least-power design without power bounds."""
    free = design_mimo_ma(structure, N, M, R, **options)
    out = f"total power {free.total_power:.6g}, channel powers {np.diag(free.correlations[0]).tolist()}"
    if outputs:
        c = output_power_coefficients(structure, M, grid=options["grid"])
        out += f" and output powers {np.einsum('kab,kabi->i', free.correlations, c).tolist()}"
    return out


def _solve(prob, Q, solver: str, bounds: dict, unbounded) -> Status:
    """Solve the design SDP; a failure is an error that says why (with power bounds given,
    what the design needs without them: ``unbounded()``)."""
    # Clarabel first; where its interior point stalls (a log-det objective beside a tight
    # information constraint), SCS's first-order method is tried before giving up
    failure = None
    for name in (solver, "SCS") if solver == "CLARABEL" else (solver,):
        failure = None
        try:
            with warnings.catch_warnings():   # "may be inaccurate": the status says so, callers note it
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=name, **({"eps": 1e-8, "max_iters": 200_000} if name == "SCS" else {}))
        except cp.error.SolverError as exc:
            failure = f"failed in {name} ({str(exc).split('.')[0]})"
            continue
        status = from_cvxpy(prob.status)
        if status in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE) and Q.value is not None:
            return status
        failure = f"is {prob.status} in {name}"
    given = {k: v for k, v in bounds.items() if v is not None}
    if given:                            # the likely cause: name what the requirement needs
        raise InfeasibleDesignError(
            f"the moving-average design {failure} with "
            + ", ".join(f"{k} = {np.ravel(v).tolist()}" for k, v in given.items())
            + f": without those bounds the least-power design meeting the requirement uses "
            f"{unbounded()} (a budget close above it leaves an optimal design almost no room); raise "
            "the bounds, lengthen the experiment or relax γ or α", field=next(iter(given)))
    raise SolverError(f"the moving-average design {failure}", field="requirement")


def realize_mimo_ma(design: MIMOMADesign, n: int, *, seed=None) -> np.ndarray:
    """A signal with the designed spectrum exactly (in expectation): u(t) = Σ_j L_j w(t + j).

    Parameters
    ----------
    design : MIMOMADesign
    n : int
        Samples.
    seed : int, optional
        Of the white noise w (reproducible).

    Returns
    -------
    ndarray, shape (n, nu)
    """
    n = _checks.integer(n, "n", minimum=1)
    M = design.order
    nu = design.correlations.shape[1]
    vals, vecs = np.linalg.eigh(design.gram)
    keep = vals > 1e-12 * max(vals.max(), 1e-300)
    L = vecs[:, keep] * np.sqrt(vals[keep])                      # Q = L Lᵀ, ((M+1) nu, r)
    w = _checks.rng(_checks.seed(seed)).standard_normal((n + M, L.shape[1]))
    return sum(w[j:j + n] @ L[j * nu:(j + 1) * nu].T for j in range(M + 1))


@dataclass(frozen=True, eq=False)
class CalibratedSignal:
    """A realized input scaled so that its own information meets the requirement exactly.

    Attributes
    ----------
    values : ndarray, shape (N, nu)
    information : ndarray, shape (d, d)
        Its finite-sample information (:func:`~idmpc.identification.mimo_information.
        sample_information`), ⪰ the requirement with margin 0.
    scale : float
        The amplitude factor applied to the drawn realization.
    total_power : float
        Mean of Σ_c u_c(t)² [input units²].
    seed : int
        The white-noise seed of the chosen realization.
    candidates : int
        Realizations drawn; the least power after calibration was kept.
    """

    values: np.ndarray
    information: np.ndarray
    scale: float
    total_power: float
    seed: int
    candidates: int


def calibrated_realization(design: MIMOMADesign, structure, N: int, *, seed=None, candidates: int = 16,
                           noise_covariance=None) -> CalibratedSignal:
    """The realization of ``design`` that meets its requirement with the least power.

    One draw of u(t) = Σ_j L_j w(t + j) has the designed spectrum only in expectation: over
    N samples of a slow plant its information scatters by tens of percent around N Ī (on
    the quadruple tank at N = 1000, margins −0.44 … +0.15 in five draws), so a signal used
    as drawn may promise what it does not give. Each candidate is scaled by
    c = 1/√λ_min(R^{-1/2} I_u R^{-1/2}) (the information of an output-error record is
    quadratic in u; a noise model's share is kept) and the least power kept.

    Parameters
    ----------
    design : MIMOMADesign
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀, with Λ (or pass ``noise_covariance``).
    N : int
        Samples.
    seed : int, optional
        Root of the candidates' seeds (reproducible).
    candidates : int
        Realizations drawn.
    noise_covariance : array_like, shape (ny, ny), optional

    Returns
    -------
    CalibratedSignal
    """
    N = _checks.integer(N, "N", minimum=1)
    candidates = _checks.integer(candidates, "candidates", minimum=1)
    seeds = [int(c.generate_state(1)[0]) for c in _checks.seed_sequence(seed, "seed").spawn(candidates)]
    R = design.requirement
    noise = N * mimo_information_basis(structure, 0, noise_covariance=noise_covariance).noise
    best = None
    for s in seeds:
        u = realize_mimo_ma(design, N, seed=s)
        part = sample_information(structure, u, noise_covariance=noise_covariance) - noise
        c, info, _ = least_amplitude(lambda a, part=part: a * a * part + noise, R, requirement_margin)
        power = c * c * float(np.mean(np.sum(u**2, axis=1)))
        if best is None or power < best[0]:
            best = (power, c, u, s, info)
    power, c, u, s, info = best
    return CalibratedSignal(c * u, info, float(c), power, s, candidates)


def criterion(objective: str, information: np.ndarray) -> float:
    """The value of an A, D or E criterion at an information matrix, larger is better
    (−tr I⁻¹, log det I, λ_min I).

    Parameters
    ----------
    objective : {"A", "D", "E"}
    information : ndarray, shape (d, d)

    Returns
    -------
    float
    """
    if objective == "A":
        return -float(np.trace(np.linalg.inv(information)))
    if objective == "D":
        return float(np.linalg.slogdet(information)[1])
    if objective == "E":
        return float(np.linalg.eigvalsh(information)[0])
    raise InputError(f"objective must be 'A', 'D' or 'E', got {objective!r}", field="objective")


def budget_realization(design: MIMOMADesign, structure, N: int, budget: float, objective: str, *,
                       seed=None, candidates: int = 16, noise_covariance=None) -> CalibratedSignal:
    """The realization of an A/D/E design that, scaled to the power budget exactly, is best
    in the design's own criterion by its finite-sample information.

    Parameters
    ----------
    design : MIMOMADesign
    structure : CanonicalStateSpace or MIMOGreyBox
    N : int
    budget : float
        Total input power of the signal [input units²].
    objective : {"A", "D", "E"}
    seed : int, optional
    candidates : int
    noise_covariance : array_like, shape (ny, ny), optional

    Returns
    -------
    CalibratedSignal
        Its ``information`` is the signal's own (it may miss a requirement the design met in
        expectation: compare with ``design.requirement``).
    """
    N = _checks.integer(N, "N", minimum=1)
    budget = _checks.positive(budget, "power_budget")
    candidates = _checks.integer(candidates, "candidates", minimum=1)
    seeds = [int(c.generate_state(1)[0]) for c in _checks.seed_sequence(seed, "seed").spawn(candidates)]
    best = None
    for s in seeds:
        u = realize_mimo_ma(design, N, seed=s)
        c = np.sqrt(budget / float(np.mean(np.sum(u**2, axis=1))))    # this draw to the budget
        info = sample_information(structure, c * u, noise_covariance=noise_covariance)
        value = criterion(objective, info)
        if best is None or value > best[0]:
            best = (value, c * u, s, info, c)
    _, u, s, info, c = best
    return CalibratedSignal(u, info, float(c), budget, s, candidates)
