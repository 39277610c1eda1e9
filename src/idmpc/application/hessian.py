"""Estimators of V''_app(θ₀) for any number of parameters d (theory §6).

1. :func:`central_difference_hessian` — 2d² + 1 evaluations, a step per
   coordinate found from the curvature so that V(θ₀ ± h e_i) sits at a chosen
   level well above round-off and well inside V ≤ 1/γ; optional Richardson
   extrapolation (O(h⁴)).
2. :func:`quadratic_fit_hessian` — least squares of ½ΔᵀQΔ + qᵀΔ on sampled
   points, Q projected onto the PSD cone.
3. :func:`ellipsoid_hessian` — the minimum-volume (Löwner–John) ellipsoid
   {θ : ‖A(θ − θ₀) + b‖ ≤ 1} of points on the boundary V = 1/γ (cvxpy, log det),
   V'' ≈ 2AᵀA/γ.

``cost`` is an :class:`~idmpc.application.ApplicationCost` (batches go through its
``evaluate_many``, i.e. the one parallel map) or any picklable θ ↦ V callable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from idmpc import _checks
from idmpc.errors import InputError, SolverError
from idmpc.parallel import parallel_map

__all__ = [
    "HessianEstimate",
    "central_difference_hessian",
    "choose_steps",
    "ellipsoid_hessian",
    "quadratic_fit_hessian",
]


@dataclass(frozen=True, eq=False)
class HessianEstimate:
    """An estimate of V''_app(θ₀).

    Attributes
    ----------
    matrix : ndarray, shape (d, d)
        Symmetric estimate (PSD for the fit and ellipsoid methods).
    eigenvalues, eigenvectors : ndarray
        Its eigen-decomposition (ascending).
    evaluations : int
        Number of V_app evaluations used.
    seconds : float
        Wall time.
    method : str
    info : dict
        Method details (steps, points, solver status, …).
    """

    matrix: np.ndarray
    evaluations: int
    seconds: float
    method: str
    info: dict = field(default_factory=dict)

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvalsh(self.matrix)

    @property
    def eigenvectors(self) -> np.ndarray:
        return np.linalg.eigh(self.matrix)[1]

    def summary(self) -> dict:
        """The estimate as JSON-ready data.

        Returns
        -------
        dict
            ``method``, ``matrix`` (d, d), ``eigenvalues``, ``evaluations`` (closed-loop runs)
            and ``seconds``.
        """
        return {"method": self.method, "matrix": self.matrix, "eigenvalues": self.eigenvalues,
                "evaluations": self.evaluations, "seconds": self.seconds}


def evaluate_batch(cost, points: np.ndarray, jobs: int) -> np.ndarray:
    """V_app at each row of ``points``: the cost's own batch evaluation where it has one, else
    the parallel map.

    Parameters
    ----------
    cost : callable
        θ ↦ V_app(θ) (an ApplicationCost, or any picklable function).
    points : ndarray, shape (n, d)
        Parameter vectors.
    jobs : int or dask client
        Workers of the parallel map.

    Returns
    -------
    ndarray, shape (n,)
    """
    if hasattr(cost, "evaluate_many"):
        return cost.evaluate_many(points, jobs=jobs)
    return np.array(parallel_map(cost, list(points), jobs=jobs), dtype=float)


def _theta0(cost, theta0):
    if theta0 is None:
        if not hasattr(cost, "theta0"):
            raise InputError("theta0 is required when cost is a plain callable")
        theta0 = cost.theta0
    return _checks.vector(theta0, "theta0", min_length=1)


def choose_steps(cost, theta0=None, *, target: float, h0=None, jobs: int = 1,
                 max_rounds: int = 8) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-coordinate steps h_i with max V(θ₀ ± h_i e_i) ≈ ``target``.

    Quadratic scaling h ← h √(target / V), with a tenfold shrink whenever V is
    infinite (the probe destabilized the loop) and a tenfold growth when V is
    at round-off level. Returns (h, V at the final probes, evaluations).

    Parameters
    ----------
    cost : callable
        θ ↦ V_app(θ).
    theta0 : array_like, optional
        The centre (default: the cost's θ₀).
    target : float
        The V_app the probes should reach.
    h0 : array_like, optional
        Starting steps.
    jobs : int
        Workers of the evaluations.
    max_rounds : int
        Rescaling rounds.

    Returns
    -------
    h : ndarray, shape (d,)
        The steps.
    values : ndarray
        V at the final probes.
    evaluations : int
        V_app evaluations spent.
    """
    th0 = _theta0(cost, theta0)
    d = th0.size
    h = (np.maximum(1e-3 * np.abs(th0), 1e-3 * max(np.max(np.abs(th0)), 1e-3))
         if h0 is None else np.array(h0, dtype=float))
    done = np.zeros(d, dtype=bool)
    evals = 0
    vals = np.full(d, np.nan)
    for _ in range(max_rounds):
        idx = np.nonzero(~done)[0]
        if idx.size == 0:
            break
        pts = np.vstack([th0 + np.diag(h)[idx], th0 - np.diag(h)[idx]])
        v = evaluate_batch(cost, pts, jobs)
        evals += pts.shape[0]
        vmax = np.maximum(v[: idx.size], v[idx.size :])
        for j, i in enumerate(idx):
            val = vmax[j]
            vals[i] = val
            if not np.isfinite(val):
                h[i] /= 10.0
            elif val <= 1e-13 * max(target, 1e-300) * 1e6:
                h[i] *= 10.0
            elif target / 3.0 <= val <= 3.0 * target:
                done[i] = True
            else:
                h[i] *= float(np.clip(np.sqrt(target / val), 0.1, 10.0))
    if not np.all(np.isfinite(vals)):
        bad = np.nonzero(~np.isfinite(vals))[0].tolist()
        raise SolverError(
            f"central differences: every probe of coordinates {bad} destabilized the closed loop "
            f"(V_app = inf) down to steps {h[bad]}; V_app is not smooth at θ₀ there"
        )
    return h, vals, evals


def _central(cost, th0, h, jobs):
    d = th0.size
    pts = [th0]
    for i in range(d):
        pts += [th0 + h[i] * np.eye(d)[i], th0 - h[i] * np.eye(d)[i]]
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    for i, j in pairs:
        ei, ej = h[i] * np.eye(d)[i], h[j] * np.eye(d)[j]
        pts += [th0 + ei + ej, th0 + ei - ej, th0 - ei + ej, th0 - ei - ej]
    v = evaluate_batch(cost, np.array(pts), jobs)
    if not np.all(np.isfinite(v)):
        raise SolverError("central differences: a probe point gave V_app = inf; use smaller steps")
    H = np.zeros((d, d))
    f0 = v[0]
    for i in range(d):
        H[i, i] = (v[1 + 2 * i] - 2 * f0 + v[2 + 2 * i]) / h[i] ** 2
    base = 1 + 2 * d
    for k, (i, j) in enumerate(pairs):
        fpp, fpm, fmp, fmm = v[base + 4 * k : base + 4 * k + 4]
        H[i, j] = H[j, i] = (fpp - fpm - fmp + fmm) / (4 * h[i] * h[j])
    return H, len(pts)


def central_difference_hessian(cost, theta0=None, *, steps=None, gamma: float | None = None,
                               level: float = 0.01, richardson: bool = False,
                               jobs: int = 1) -> HessianEstimate:
    """Central-difference Hessian, 2d² + 1 evaluations (twice that with Richardson).

    Parameters
    ----------
    cost : ApplicationCost or callable
    theta0 : array_like, optional
        Defaults to ``cost.theta0``.
    steps : array_like, optional
        Fixed steps h_i; by default chosen by :func:`choose_steps` so that
        V(θ₀ ± h_i e_i) ≈ level/γ (or ≈ level·1e-4 without γ).
    gamma : float, optional
        Accuracy γ of the design: probes stay well inside V ≤ 1/γ.
    level : float
        Fraction of 1/γ that the probes reach.
    richardson : bool
        Combine steps h and h/2: H = (4 H(h/2) − H(h)) / 3.
    jobs : int
        Processes for the parallel map.

    Returns
    -------
    HessianEstimate
        The symmetric estimate, its evaluations and timing (method "central" or "richardson").
    """
    t0 = time.perf_counter()
    th0 = _theta0(cost, theta0)
    evals = 0
    if steps is None:
        if gamma is not None:
            gamma = _checks.positive(gamma, "gamma")
        level = _checks.positive(level, "level")
        target = level / gamma if gamma else level * 1e-4
        h, _, evals = choose_steps(cost, th0, target=target, jobs=jobs)
    else:
        h = _checks.vector(steps, "steps", length=th0.size)
    H, n = _central(cost, th0, h, jobs)
    evals += n
    if richardson:
        H2, n2 = _central(cost, th0, h / 2, jobs)
        H = (4 * H2 - H) / 3
        evals += n2
    H = 0.5 * (H + H.T)
    return HessianEstimate(H, evals, time.perf_counter() - t0,
                           "central-richardson" if richardson else "central", {"steps": h})


def _features(D: np.ndarray) -> np.ndarray:
    """Columns Δ_iΔ_j (i ≤ j; ½Δ_i² on the diagonal) and Δ_i."""
    d = D.shape[1]
    cols = []
    for i in range(d):
        for j in range(i, d):
            cols.append(0.5 * D[:, i] ** 2 if i == j else D[:, i] * D[:, j])
    return np.column_stack(cols + [D[:, i] for i in range(d)])


def _psd(Q: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return (V * np.maximum(w, 0.0)) @ V.T


def quadratic_fit_hessian(cost, theta0=None, *, scale=None, gamma: float | None = None,
                          n_points: int | None = None, seed=None, jobs: int = 1) -> HessianEstimate:
    """Least-squares fit of f(θ) = ½ΔᵀQΔ + qᵀΔ on sampled points; Q projected PSD.

    Points Δ = scale ⊙ ξ, ξ uniform in the unit ball. ``scale`` defaults to the
    radii where V reaches ~0.25/γ along each axis (from :func:`choose_steps`).

    Parameters
    ----------
    cost : ApplicationCost
    theta0 : array_like, optional
        Centre (default ``cost.theta0``).
    scale : array_like, optional
        Per-coordinate radii of the sampled ball.
    gamma : float, optional
        Accuracy γ (sets the default radii).
    n_points : int, optional
        Sampled points (default 3 × the fit's unknowns + 10; at least the unknowns).
    seed : seed
    jobs : int

    Returns
    -------
    HessianEstimate
        The estimate (method "fit") with the fit's residual.
    """
    t0 = time.perf_counter()
    th0 = _theta0(cost, theta0)
    d = th0.size
    evals = 0
    if scale is None:
        if gamma is not None:
            gamma = _checks.positive(gamma, "gamma")
        target = 0.25 / gamma if gamma else 1e-4
        scale, _, evals = choose_steps(cost, th0, target=target, jobs=jobs)
    scale = _checks.vector(scale, "scale", length=d)
    n_unknown = d * (d + 1) // 2 + d
    K = n_points or 3 * n_unknown + 10
    if K < n_unknown:
        raise InputError(f"n_points must be ≥ {n_unknown} for d = {d}, got {K}")
    rng = _checks.rng(seed)
    xi = rng.standard_normal((K, d))
    xi *= (rng.uniform(size=(K, 1)) ** (1.0 / d)) / np.linalg.norm(xi, axis=1, keepdims=True)
    D = xi * scale
    v = evaluate_batch(cost, th0 + D, jobs)
    evals += K
    ok = np.isfinite(v)
    if ok.sum() < n_unknown:
        raise SolverError(f"quadratic fit: only {ok.sum()} of {K} points are finite (< {n_unknown}); "
                          "reduce scale")
    F = _features(D[ok])
    # scale columns for conditioning
    norms = np.linalg.norm(F, axis=0)
    coef, *_ = np.linalg.lstsq(F / norms, v[ok], rcond=None)
    coef /= norms
    Q = np.zeros((d, d))
    k = 0
    for i in range(d):
        for j in range(i, d):
            Q[i, j] = Q[j, i] = coef[k]
            k += 1
    g = coef[k:]
    resid = v[ok] - F @ coef
    return HessianEstimate(_psd(Q), evals, time.perf_counter() - t0, "quadratic-fit",
                           {"gradient": g, "points": int(ok.sum()), "scale": scale,
                            "rms_residual": float(np.sqrt(np.mean(resid**2))),
                            "raw_min_eigenvalue": float(np.linalg.eigvalsh(Q)[0])})


@dataclass(frozen=True)
class Ray:
    """Find s > 0 with V(θ₀ + s·direction) = level (picklable task)."""

    cost: object
    theta0: np.ndarray
    level: float
    s0: float

    def __call__(self, direction):
        # far out on a ray the model can be unstable: its simulation overflows and V_app is
        # inf, the right answer there (the bracket stops) — not worth a warning per θ
        def f(s):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                return min(self.cost(self.theta0 + s * direction), 1e300) - self.level

        lo, hi, n = 0.0, self.s0, 0
        fhi = f(hi)
        n += 1
        while fhi < 0 and n < 60:
            lo, hi = hi, hi * 2.0
            fhi = f(hi)
            n += 1
        if fhi < 0:
            return np.nan, n
        calls = [0]

        def g(s):
            calls[0] += 1
            return f(s)

        s = brentq(g, lo, hi, xtol=1e-10 * hi, rtol=1e-10)
        return s, n + calls[0]


def _min_volume_ellipsoid(points, solver):
    """The Löwner–John ellipsoid {‖A p + b‖ ≤ 1} of the rows of ``points`` (max log det A):
    A, b and the solver's status (Clarabel, SCS on its failure)."""
    import cvxpy as cp  # lazy: cvxpy loads only when an ellipsoid is fitted

    d = points.shape[1]
    A = cp.Variable((d, d), PSD=True)
    b = cp.Variable(d)
    cons = [cp.norm(A @ p + b, 2) <= 1 for p in points]
    prob = cp.Problem(cp.Maximize(cp.log_det(A)), cons)
    try:
        prob.solve(solver=solver or cp.CLARABEL)
    except cp.error.SolverError:
        prob.solve(solver=cp.SCS, eps=1e-9)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SolverError(f"minimum-volume ellipsoid: solver status {prob.status}")
    return A.value, b.value, prob.status


def ellipsoid_hessian(cost, theta0=None, *, gamma: float, n_directions: int | None = None,
                      scale=None, seed=None, jobs: int = 1, solver: str | None = None) -> HessianEstimate:
    """Minimum-volume ellipsoid of boundary points of {V ≤ 1/γ}; V'' ≈ 2AᵀA/γ.

    Directions are random (± pairs), uniform in the coordinates whitened by a
    central-difference pilot (or scaled by ``scale``); along each, the boundary is
    found by bracketing and Brent's method.

    Parameters
    ----------
    cost : ApplicationCost
        V_app.
    theta0 : array_like, optional
        Centre (default ``cost.theta0``).
    gamma : float
        Accuracy γ: the boundary is V_app = 1/γ.
    n_directions : int, optional
        Number of ± direction pairs (default 4 · d(d+3)/2 + 8: four per unknown of the
        ellipsoid, plus eight).
    scale : array_like, optional
        Per-coordinate scale of the directions (default: a central-difference pilot).
    seed : seed
    jobs : int
        Processes for the boundary searches.
    solver : str, optional
        cvxpy solver of the log-det problem (default Clarabel, SCS as fallback).

    Returns
    -------
    HessianEstimate
        The estimate (method "ellipsoid") and the boundary points used.
    """

    t0 = time.perf_counter()
    th0 = _theta0(cost, theta0)
    gamma = _checks.positive(gamma, "gamma")
    d = th0.size
    evals = 0
    level = 1.0 / gamma
    if scale is None:
        # Pilot: the central-difference Hessian. Directions uniform in its whitened
        # coordinates put the boundary points evenly around the set, which the
        # Löwner–John ellipsoid needs to be pinned down (John's condition).
        pilot = central_difference_hessian(cost, th0, gamma=gamma, jobs=jobs)
        evals += pilot.evaluations
        w, U = np.linalg.eigh(pilot.matrix)
        w = np.maximum(w, 1e-6 * max(w.max(), 1e-300))
        whiten = U @ np.diag(np.sqrt(2.0 / (gamma * w))) @ U.T  # maps the unit ball onto the pilot E_app
        scale = np.sqrt(np.diag(whiten @ whiten.T))
    else:
        scale = _checks.vector(scale, "scale", length=d)
        whiten = np.diag(scale)
    m = n_directions or 4 * (d * (d + 3) // 2) + 8
    rng = _checks.rng(seed)
    dirs = rng.standard_normal((m, d))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = np.vstack([dirs, -dirs]) @ whiten.T
    out = parallel_map(Ray(cost, th0, level, 0.8), list(dirs), jobs=jobs)
    s = np.array([o[0] for o in out])
    evals += int(sum(o[1] for o in out))
    ok = np.isfinite(s)
    if ok.sum() < d * (d + 3) // 2:
        raise SolverError(f"ellipsoid: only {ok.sum()} boundary points found (need ≥ {d * (d + 3) // 2}); "
                          "the set V ≤ 1/γ may be unbounded in some direction")
    pts = s[ok, None] * dirs[ok]  # Δ on the boundary
    A_value, b_value, status = _min_volume_ellipsoid(pts / scale, solver)   # (scaled to order one)
    As = A_value / scale[None, :]  # ‖A_s Δ/scale + b‖ = ‖(A_s diag(1/scale)) Δ + b‖
    # The set {½ΔᵀV''Δ ≤ 1/γ} = {Δᵀ(γV''/2)Δ ≤ 1} = {‖AΔ‖ ≤ 1} ⇒ V'' = 2AᵀA/γ.
    H = 2.0 * As.T @ As / gamma
    return HessianEstimate(0.5 * (H + H.T), evals, time.perf_counter() - t0, "ellipsoid",
                           {"boundary_points": int(ok.sum()), "center_offset": b_value * scale,
                            "solver_status": status})
