"""Multiple shooting: a wider basin for a nonlinear plant's output-error fit.

A simulation over a whole record is a long chain of compositions: a parameter a few percent
off drifts the phase of an oscillation until the residual no longer points back to the truth,
and the output-error criterion has local minima around its global one (on the reaction-wheel
pendulum the basin spans about ±10 % per parameter). Multiple shooting cuts the record into
segments of ``L`` samples, each simulated from its own initial state s_j (a node), and asks
for continuity, x(end of segment j) = s_{j+1}, as equality constraints:

    min_{θ, s}  Σ_j Σ_{t ∈ j} ‖W^{½}(y(t) − h(x_j(t; θ, s_j)))‖²   s.t.  F_L(s_j; θ) = s_{j+1}.

The nodes start at the data (measured states) or at a simulation of the start (the others),
so no segment drifts far, and continuity is reached only at the solution (IPOPT with exact
derivatives from CasADi, an infeasible-path method). The shooting minimum is then polished by
the plain output-error fit (:mod:`idmpc.identification.plant_fit`), which is what θ̂'s
covariance is computed for: continuity holds there exactly.
"""

from __future__ import annotations

import numpy as np

from idmpc.identification.plant import PlantModel

__all__ = ["shooting_nodes", "shooting_start"]


def shooting_nodes(N: int, length: int) -> list[tuple[int, int]]:
    """(start, stop) of the segments of a record of N samples, each ``length`` long; a
    remainder shorter than half a segment joins the last one."""
    if length >= N:
        return [(0, N)]
    starts = list(range(0, N, length))
    if N - starts[-1] < max(length // 2, 1) and len(starts) > 1:
        starts.pop()
    return [(a, b) for a, b in zip(starts, [*starts[1:], N], strict=True)]


def shooting_start(model: PlantModel, segs, free, theta, x0s, lo, hi, *, length: int,
                   max_iterations: int = 300):
    """θ and the experiments' initial states at the multiple-shooting minimum from one start.

    Parameters
    ----------
    model : PlantModel
    segs : list of (U (N, m), Y (N, ny))
        The experiments.
    free : ndarray of int
        The estimated initial states (the others held at ``x0s``).
    theta : ndarray, shape (d,)
        The start.
    x0s : list of ndarray, shape (n,)
        Each experiment's initial state (its start).
    lo, hi : ndarray, shape (d,)
        Bounds of θ.
    length : int
        Samples per segment.
    max_iterations : int
        IPOPT's iteration cap.

    Returns
    -------
    (ndarray (d,), list of ndarray (n,), bool)
        θ, each experiment's initial state, and whether IPOPT reported success; non-finite
        results return the start unchanged (and False).
    """
    n, d = model.plant.n, model.n_params
    th_scale = np.where(theta != 0, np.abs(theta), 1.0)
    x_scale = np.asarray(model.plant.x_scale, dtype=float)
    # each output counted by its own spread in the data: the start is then moved by every
    # measured quantity (a wheel angle hundreds of times the pendulum's would otherwise mute it,
    # and a θ that silences the pendulum looks like a minimum); the polish uses the model's weights
    Yall = np.vstack([Yk for _, Yk in segs])
    sw = 1.0 / np.maximum(np.std(Yall, axis=0), 1e-12 * (1 + np.abs(Yall).max(axis=0)))
    layout = tuple(tuple(shooting_nodes(Uk.shape[0], length)) for Uk, _ in segs)
    solver = _solver(model, layout, max_iterations)
    # a box of ×/÷ 10 around the start keeps the search in the physics' range
    box_lo = np.maximum(lo, np.where(theta > 0, theta / 10, np.where(theta < 0, theta * 10, -np.inf)))
    box_hi = np.minimum(hi, np.where(theta > 0, theta * 10, np.where(theta < 0, theta / 10, np.inf)))
    w0, wlo, whi = [theta / th_scale], [box_lo / th_scale], [box_hi / th_scale]
    for k, ((Uk, Yk), nodes) in enumerate(zip(segs, layout, strict=True)):
        guess = _node_guess(model, Uk, Yk, theta, x0s[k], [a for a, _ in nodes]) / x_scale
        held = ~np.isin(np.arange(n), free)          # the first node holds the given initial states
        w0.append(guess.ravel())
        rest = np.full(n * (len(nodes) - 1), np.inf)
        wlo.append(np.concatenate([np.where(held, guess[0], -np.inf), -rest]))
        whi.append(np.concatenate([np.where(held, guess[0], np.inf), rest]))
    data = np.concatenate([np.concatenate([Uk.ravel(), Yk.ravel()]) for Uk, Yk in segs])
    ng = sum(n * (len(nodes) - 1) for nodes in layout)
    with np.errstate(all="ignore"):
        sol = solver(x0=np.concatenate(w0), lbx=np.concatenate(wlo), ubx=np.concatenate(whi),
                     lbg=np.zeros(ng), ubg=np.zeros(ng), p=np.concatenate([data, sw, th_scale]))
    z = np.asarray(sol["x"]).ravel()
    if not np.all(np.isfinite(z)):
        return theta, x0s, False
    starts, pos = [], d
    for nodes in layout:
        starts.append(z[pos:pos + n] * x_scale)
        pos += n * len(nodes)
    return np.clip(z[:d] * th_scale, lo, hi), starts, bool(solver.stats()["success"])


def _solver(model: PlantModel, layout, max_iterations: int):
    """The multiple-shooting NLP for experiments of this layout, built once per structure: the
    data, the outputs' weights and θ's scale are its parameters."""
    key = ("shooting", layout, max_iterations, model._compiled_in())
    if key in model._cache:
        return model._cache[key]
    import casadi as ca

    n, m, d, ny = model.plant.n, model.plant.m, model.n_params, model.n_outputs
    x_scale = ca.DM(np.asarray(model.plant.x_scale, dtype=float))
    sizes = [nodes[-1][1] for nodes in layout]
    P = ca.MX.sym("p", sum(N * (m + ny) for N in sizes) + ny + d)
    sw, th_scale = P[P.shape[0] - ny - d:P.shape[0] - d], P[P.shape[0] - d:]
    TH = ca.MX.sym("th", d)
    w, residuals, defects, pos = [TH], [], [], 0
    for k, (nodes, N) in enumerate(zip(layout, sizes, strict=True)):
        U = ca.reshape(P[pos:pos + N * m], m, N)        # row-major (N, m) data read as m × N
        Y = ca.reshape(P[pos + N * m:pos + N * (m + ny)], ny, N)
        pos += N * (m + ny)
        previous = None
        for j, (a, b) in enumerate(nodes):
            S = ca.MX.sym(f"s{k}_{j}", n)
            w.append(S)
            Yj, x_end = model._rollout(b - a, jacobian="end")(U[:, a:b], TH * th_scale, S * x_scale)
            residuals.append(ca.vec((Y[:, a:b] - Yj) * ca.repmat(sw, 1, b - a)))
            if previous is not None:
                defects.append((previous - S * x_scale) / x_scale)
            previous = x_end
    x = ca.vertcat(*w)
    r = ca.vertcat(*residuals) / np.sqrt(sum(sizes) * ny)
    g = ca.vertcat(*defects) if defects else ca.MX(0, 1)
    # the Gauss–Newton Hessian JᵀJ (the generalized Gauss–Newton method of multiple shooting):
    # positive semidefinite, so no step is driven by a far-off minimum's negative curvature
    Jr = ca.jacobian(r, x)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    hess = ca.Function("nlp_hess_l", [x, P, lam_f, lam_g], [ca.triu(lam_f * (Jr.T @ Jr))],
                       ["x", "p", "lam_f", "lam_g"], ["H"])
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": max_iterations,
            "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-8, "hess_lag": hess, "expand": True,
            # a start whose segments reach a singular point (√h at h = 0) fails and falls back to
            # the plain fit from the start: reported by the result, not by CasADi on stderr
            "show_eval_warnings": False, "calc_lam_p": False}
    solver = ca.nlpsol("shooting", "ipopt", {"x": x, "p": P, "f": 0.5 * ca.sumsqr(r), "g": g}, opts)
    model._cache[key] = solver
    return solver


def _node_guess(model: PlantModel, U, Y, theta, x0, starts) -> np.ndarray:
    """The nodes' first guesses (K, n): the start's simulation, with the measured states
    replaced by their measurements (the data pin each segment's start where they can)."""
    import casadi as ca

    N = U.shape[0]
    roll = model._step().mapaccum("states", N, [0], [0])
    with np.errstate(all="ignore"):
        Xsim = np.asarray(roll(ca.DM(x0), ca.DM(U.T), ca.repmat(ca.DM(theta), 1, N))[0]).T
    path = np.vstack([np.asarray(x0, dtype=float)[None, :], Xsim[:-1]])     # x(0 … N−1)
    guess = path[starts].copy()
    bad = ~np.all(np.isfinite(guess), axis=1)
    guess[bad] = np.asarray(x0, dtype=float)
    guess[0] = x0
    if model.measured != "output":
        for i, name in enumerate(model.measured):
            guess[1:, model.plant.states.index(name)] = Y[starts[1:], i]
    # each later node's state fitted to its own segment's data at the start's θ: a short
    # segment is fitted well even by a θ whose long simulation has drifted away
    bounds = [*starts[1:], N]
    for j in range(1, len(starts)):
        guess[j] = _fit_node(model, U[starts[j]:bounds[j]], Y[starts[j]:bounds[j]], theta, guess[j])
    return guess


def _fit_node(model: PlantModel, U, Y, theta, s0) -> np.ndarray:
    """The initial state that best fits one segment at θ (scipy's least squares from s0)."""
    from scipy.optimize import least_squares

    F = model._rollout(U.shape[0], jacobian="x0")
    sw = np.sqrt(model.weights)
    scale = np.asarray(model.plant.x_scale, dtype=float)
    L, ny = Y.shape

    def fun(z):
        Yh = np.asarray(F(U.T, theta, z * scale)[0]).T
        r = ((Y - Yh) * sw).ravel()
        return r if np.all(np.isfinite(r)) else np.full(r.size, 1e6)

    def jac(z):
        J = np.asarray(F(U.T, theta, z * scale)[2]).reshape(L, ny, -1)
        return (-J * sw[None, :, None] * scale[None, None, :]).reshape(L * ny, -1)

    with np.errstate(all="ignore"):
        res = least_squares(fun, s0 / scale, jac=jac, method="lm", max_nfev=50)
    return res.x * scale if np.all(np.isfinite(res.x)) else s0
