"""The planner shared by the excitation MPCs: a tracking plan made to meet an information
requirement over a window, by cuts on the level set of the information between the
tracking plan and the shifted previous plan, solved as a small dense QP by Clarabel."""

from __future__ import annotations

import numpy as np

__all__ = ["plan_with_requirement", "solve_with_cuts", "whitened"]


def whitened(L, information) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and vectors of L⁻¹ I L⁻ᵀ for R = LLᵀ: the requirement I ⪰ R
    holds when the smallest is ≥ 1."""
    M = np.linalg.solve(L, np.linalg.solve(L, information).T)
    return np.linalg.eigh(0.5 * (M + M.T))


def _g_at(lin, U) -> float:
    """The linearized information c₀ + ‖r₀ + J (U − U0)‖² at U; lin = (c₀, r₀, J, U0)."""
    c0, r0, J, U0 = lin
    r = r0 + J @ (U - U0)
    return c0 + float(r @ r)


def _crossing(lin, base, step):
    """The smallest s ≥ 0 with g(base + s·step) = 1 for the linearized information (None if
    the line never reaches it)."""
    c0, r0, J, U0 = lin
    rb = r0 + J @ (base - U0)
    Js = J @ step
    a2, b1, c = float(Js @ Js), 2.0 * float(rb @ Js), c0 + float(rb @ rb) - 1.0
    if a2 <= 0:
        return None
    disc = b1 * b1 - 4 * a2 * c
    if disc < 0:
        return None
    roots = [t for t in ((-b1 - np.sqrt(disc)) / (2 * a2), (-b1 + np.sqrt(disc)) / (2 * a2)) if t >= 0]
    return min(roots) if roots else None


def _cuts(L, residual, U0, U_track, V, lo, hi):
    """Tangent cuts along the whitened directions V's columns: rows a, bounds b with a·U ≥ b.

    Along v = L⁻ᵀ V_i (vᵀRv = 1) the information is g(U) = c₀ + ‖r(U)‖², r ≈ r₀ + J (U − U0)
    linearized at U0: a convex quadratic, so a tangent plane lies below it and a plan on its
    far side meets the requirement along v. The tangent is taken on the level set g = 1, near
    the tracking plan U_track (a tangent at a point where g ≫ 1 forbids almost any decrease
    of information, and one where g ≪ 1 asks for far more than needed): where the segment
    from U_track to U0 crosses g = 1, at the crossing; where it does not (U0 falls short
    too), from U0 along the input direction of most gain onto v. Directions U_track already
    meets get no cut. Rows are scaled to unit length (a direction excited far beyond the
    requirement would otherwise ruin the QP's conditioning)."""
    rows, rhs = [], []
    for i in range(V.shape[1]):
        v = np.linalg.solve(L.T, V[:, i])
        c0, r0, J = residual(U0, v)
        lin = (c0, r0, J, U0)
        if _g_at(lin, U_track) >= 1.0:
            continue
        Ut = None
        if _g_at(lin, U0) >= 1.0:
            s = _crossing(lin, U_track, U0 - U_track)
            if s is not None and s <= 1.0 + 1e-12:
                Ut = U_track + s * (U0 - U_track)
        if Ut is None:
            _, _, Vt = np.linalg.svd(np.atleast_2d(J), full_matrices=False)
            z = Vt[0]
            cands = [(t, d) for d in (z, -z) if (t := _crossing(lin, U0, d)) is not None]
            if cands:
                t, d = min(cands, key=lambda c: c[0])
                Ut = np.clip(U0 + t * d, lo, hi)
            else:
                Ut = U0
        rt = r0 + J @ (Ut - U0)
        gt = c0 + float(rt @ rt)
        grad = 2 * J.T @ rt
        norm = float(np.linalg.norm(grad))
        if norm < 1e-300:
            continue
        rows.append(grad / norm)
        rhs.append((1.0 - gt + grad @ Ut) / norm)
    if not rows:
        return None
    return np.array(rows), np.array(rhs)


def solve_with_cuts(H, g, lo_u, hi_u, cuts):
    """min ½UᵀHU + gᵀU within lo_u ≤ U ≤ hi_u, with the cuts as soft constraints a·U + σ ≥ b
    (one slack σ ≥ 0 with an exact linear and a quadratic penalty): where the input bounds
    leave no input that meets them, the solution excites as much as the bounds allow.
    Returns (U, σ, status); U is None when the solver fails.

    The QP is small and dense but ill-conditioned (a condensed unstable plant over its horizon
    has cond H ~ 1e8), where OSQP's first-order iterations stall short of the accuracy the
    cuts need; Clarabel's interior point solves it in a few tens of iterations."""
    import clarabel
    from scipy import sparse

    T = H.shape[0]
    lo_u, hi_u = np.broadcast_to(lo_u, (T,)), np.broadcast_to(hi_u, (T,))
    a, b = (np.zeros((0, T)), np.zeros(0)) if cuts is None else cuts
    k = a.shape[0]
    nv = T + (1 if k else 0)
    P = np.zeros((nv, nv))
    P[:T, :T] = 0.5 * (H + H.T)
    q = np.zeros(nv)
    q[:T] = g
    rows, rhs = [], []
    up, dn = np.isfinite(hi_u), np.isfinite(lo_u)
    E = np.eye(T, nv)
    rows += [E[up], -E[dn]]                           # U ≤ hi, −U ≤ −lo
    rhs += [hi_u[up], -lo_u[dn]]
    if k:
        scale = max(float(np.max(np.abs(H))), 1.0)
        P[T, T] = 2 * 1e3 * scale
        q[T] = 1e4 * scale
        rows += [-np.hstack([a, np.ones((k, 1))]), -np.eye(1, nv, T)]   # a·U + σ ≥ b, σ ≥ 0
        rhs += [-b, np.zeros(1)]
    A = np.vstack(rows)
    bb = np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    try:
        sol = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(P)), q, sparse.csc_matrix(A), bb,
                                     [clarabel.NonnegativeConeT(bb.size)], settings).solve()
    except BaseException as exc:      # the Rust solver raises PanicException on bad data
        if isinstance(exc, KeyboardInterrupt):
            raise
        return None, None, f"clarabel: {exc}"
    status = str(sol.status)
    x = np.asarray(sol.x, float)
    if status not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(x)):
        return None, None, status
    return x[:T], (float(max(x[T], 0.0)) if k else 0.0), status


def _cutting_rounds(H, g, lo, hi, L, information, residual, cuts, U_track, short, last, rounds, tol,
                    overshoot):
    """The cutting-plane rounds of :func:`plan_with_requirement`: (the cheapest candidate that
    meets the requirement or None, the last candidate, rounds done); candidates are (U, λ_min,
    slack)."""
    best, done = None, 0

    def cost(U):
        return 0.5 * float(U @ H @ U) + float(g @ U)

    for k in range(rounds):
        if cuts is None:
            break
        U, slack, _ = solve_with_cuts(H, g, lo, hi, cuts)
        done = k + 1
        if U is None:
            break
        w, V = whitened(L, information(U))
        lam = float(w[0])
        last = (U, lam, slack)
        if lam >= 1 - tol:
            if best is None or cost(U) < cost(best[0]):
                best = (U, lam, slack)
            if lam <= 1 + overshoot:
                break
            cuts = _cuts(L, residual, U, U_track, short, lo, hi)
            continue
        if slack is not None and slack > 1e-7:    # as much as the bounds allow
            break
        new = _cuts(L, residual, U, U_track, V[:, w < 1 - tol], lo, hi)
        if new is not None:
            cuts = (np.vstack([cuts[0], new[0]]), np.concatenate([cuts[1], new[1]]))
    return best, last, done


def plan_with_requirement(H, g, lo, hi, shifted, L, information, residual, *, rounds: int = 4,
                          tol: float = 1e-6, overshoot: float = 0.05):
    """The plan U minimizing ½UᵀHU + gᵀU in the bounds whose window information meets the
    requirement R = LLᵀ, by tangent cuts on the level set of the information (see
    :func:`_cuts`) and cutting-plane rounds.

    The tracking plan U_track (no requirement) is solved first; where it meets R it is the
    plan. Otherwise cuts are placed along its deficient whitened eigen-directions, between it
    and the shifted previous plan. Each round re-evaluates the candidate's information exactly;
    a candidate short of R adds cuts along its own deficient directions, one that exceeds R
    by more than ``overshoot`` (a cut far from the level set) re-places the cuts between
    U_track and it. The cheapest candidate that meets R is returned.

    Parameters
    ----------
    H, g : ndarrays (p, p), (p,)
        The tracking QP in the planned inputs U (p of them).
    lo, hi : ndarrays (p,)
        Input bounds.
    shifted : ndarray (p,) or None
        The previous plan shifted by one sample (None at the first sample).
    L : ndarray (d, d)
        Cholesky factor of the requirement.
    information : callable
        U ↦ I_W(U), the window's information (d, d).
    residual : callable
        (U0, v) ↦ (c₀, r₀, J): along v the information is c₀ + ‖r(U)‖², r(U0) = r₀, ∂r/∂U = J.
    rounds : int
        Cutting-plane rounds.
    tol : float
        Met when the smallest whitened eigenvalue is ≥ 1 − tol.
    overshoot : float
        A candidate whose smallest whitened eigenvalue exceeds 1 + overshoot is refined.

    Returns
    -------
    (ndarray (p,) or None, dict)
        The plan (None: the solver failed) and the sample's record: ``excitation``,
        ``feasible``, ``lambda_min``, ``slack``, ``rounds``.
    """
    rec = {"excitation": True, "feasible": True, "lambda_min": None, "rounds": 0, "slack": 0.0}
    U_track = solve_with_cuts(H, g, lo, hi, None)[0]
    if U_track is None:
        rec.update(feasible=False)
        return None, rec
    wt, Vt = whitened(L, information(U_track))
    if wt[0] >= 1 - tol:                       # tracking alone meets the requirement
        rec["lambda_min"] = float(wt[0])
        return U_track, rec
    short = Vt[:, wt < 1 - tol]                # the tracking plan's deficient directions
    U0 = U_track if shifted is None else np.clip(shifted, lo, hi)
    cuts = _cuts(L, residual, U0, U_track, short, lo, hi)
    best, last, rec["rounds"] = _cutting_rounds(H, g, lo, hi, L, information, residual, cuts, U_track, short,
                                                (U_track, float(wt[0]), None), rounds, tol, overshoot)
    U, lam, slack = best if best is not None else last
    rec["lambda_min"] = lam
    rec["feasible"] = best is not None
    rec["slack"] = slack
    return U, rec
