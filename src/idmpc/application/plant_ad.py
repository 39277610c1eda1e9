"""V''_app of a plant's own MPC by automatic differentiation through the closed loop.

At θ = θ₀ the two closed loops of :class:`~idmpc.application.plant_cost.PlantApplicationCost`
coincide, so V_app(θ) = (1/K) Σ_k ‖D (x_k(θ) − x_k(θ₀))‖² (D the inverse state scales) has
the exact Hessian

    V''_app(θ₀) = (2/K) Σ_k J_kᵀ D² J_k,      J_k = ∂x_k/∂θ at θ₀

(the second-derivative terms multiply x_k(θ) − x_k(θ₀) = 0). J_k is the sensitivity of the
closed loop's states, propagated sample by sample (forward mode, d directions at once)
through everything the MPC of θ does at that sample, as the compiled engine does it
(successive linearization along the shifted plan, one QP per sample):

* the RK4 linearization A_t(θ), B_t(θ), c_t(θ) along the plan (x̄, ū), which itself depends on
  θ through the previous sample's solution;
* the DARE terminal weight P(θ), differentiated implicitly (its residual's Jacobians);
* the QP's solution, differentiated through its optimality conditions with the active
  set of the θ₀ loop held fixed: the free inputs solve H_FF U_F = −g_F − H_FA b_A, the
  active ones stay at their bounds. This is exact for the smooth piece of V_app that
  contains θ₀ (where no bound enters or leaves the active set).

The θ₀ loop is recomputed here with an exact box-QP solver (scipy's bounded-variable least
squares) and must reproduce the engine's trajectory (:attr:`PlantApplicationCost`'s base
run) to 1e-8 in the state scales; otherwise the replica is refused rather than trusted.
Supported: the trajectory linearization with one QP per sample, RK4 discretization, input
bounds, Q, R and S weights, terminal "dare"/"stage"/"none"/a matrix, wrapped angles; not an
output cost, rate weights or bounds, state bounds or SQP iterations (central differences
serve those).
"""

from __future__ import annotations

import time

import numpy as np

from idmpc.application.hessian import HessianEstimate
from idmpc.errors import NumericalError, UnsupportedError
from idmpc.nmpc.discretize import rk4_expression
from idmpc.nmpc.problem import beyond_condensed, mpc_problem

__all__ = ["ad_hessian"]


def _supported(settings) -> None:
    why = beyond_condensed(settings)
    if why:
        raise UnsupportedError("the automatic-differentiation V''_app does not cover " + ", ".join(why)
                               + "; use hessian.method = 'central' or 'richardson'", field="hessian.method")


def _terminal(plant, settings, problem, free, theta0):
    """(P at θ₀ as a flat n² vector, dP/dθ (n², d))."""
    import casadi as ca

    s = settings
    n, m, d = plant.n, plant.m, len(free)
    P0 = np.asarray(problem.P, float)
    if isinstance(s.terminal, np.ndarray) or s.terminal in ("stage", "none"):
        return P0.ravel(), np.zeros((n * n, d))
    ueq = plant.equilibrium_input(s.target)
    if np.max(np.abs(ueq)) > 1e-9:
        raise UnsupportedError("the automatic-differentiation V''_app needs a target held at zero input "
                               "(its DARE terminal weight's derivative through the equilibrium input "
                               "is not implemented); use central differences", field="hessian.method")
    th = ca.SX.sym("th", d)
    pars = dict(plant.parameters)
    for i, name in enumerate(free):
        pars[name] = th[i]
    x, u, xn = rk4_expression(plant, s.Ts, s.substeps, pars)
    A = ca.substitute(ca.jacobian(xn, x), ca.vertcat(x, u), ca.DM(np.r_[s.target, ueq]))
    B = ca.substitute(ca.jacobian(xn, u), ca.vertcat(x, u), ca.DM(np.r_[s.target, ueq]))
    # P symmetric, parametrized by its upper triangle: over all n² entries the residual's
    # Jacobian is singular (an antisymmetric perturbation leaves it unchanged to rounding)
    iu = np.triu_indices(n)
    p = ca.SX.sym("p", iu[0].size)
    P = ca.SX(n, n)
    for k, (i, j) in enumerate(zip(*iu, strict=True)):
        P[i, j] = p[k]
        P[j, i] = p[k]
    Q = ca.DM(problem.Q + 1e-9 * np.eye(n))
    R = ca.DM(problem.R + problem.R_rate + 1e-9 * np.eye(m))
    S = ca.DM(problem.S)
    M = B.T @ P @ A + S.T
    G = A.T @ P @ A - P - M.T @ ca.solve(R + B.T @ P @ B, M) + Q
    Gu = ca.vertcat(*[G[i, j] for i, j in zip(*iu, strict=True)])
    f = ca.Function("dare", [p, th], [Gu, ca.jacobian(Gu, p), ca.jacobian(Gu, th)])
    res, Jp, Jth = (np.asarray(v) for v in f(P0[iu], theta0))
    if np.max(np.abs(res)) > 1e-6 * max(1.0, np.max(np.abs(P0))):
        raise NumericalError("the engine's terminal weight does not solve the DARE of its linearization; "
                             "cannot differentiate it")
    dp = -np.linalg.solve(Jp, Jth)              # (n(n+1)/2, d)
    dP = np.zeros((n, n, d))
    dP[iu] = dp
    dP[(iu[1], iu[0])] = dp
    return P0.ravel(), dP.reshape(n * n, d)     # row-major vec


def _step_function(plant, settings, problem, free):
    """CasADi Function (z, mask, bound, ref, V) → (out, dout, H, g): the MPC's plan for
    z = [θ, x_meas, x̄ (T+1)n, ū Tm, P n²] with the inputs in ``mask`` free and the others at
    ``bound``, its directional derivatives along the columns of V, and the condensed QP's
    Hessian and gradient (½UᵀHU + gᵀU)."""
    import casadi as ca

    s = settings
    n, m, T, d = plant.n, plant.m, int(s.horizon), len(free)
    th_sx = ca.SX.sym("th", d)
    pars = dict(plant.parameters)
    for i, name in enumerate(free):
        pars[name] = th_sx[i]
    x, u, xn = rk4_expression(plant, s.Ts, s.substeps, pars)
    lin = ca.Function("lin", [x, u, th_sx], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
    nz = d + n + (T + 1) * n + T * m + n * n
    z = ca.MX.sym("z", nz)
    off = 0
    th = z[off:off + d]
    off += d
    xm = z[off:off + n]
    off += n
    xbar = ca.reshape(z[off:off + (T + 1) * n], n, T + 1)
    off += (T + 1) * n
    ubar = ca.reshape(z[off:off + T * m], m, T)
    off += T * m
    P = ca.reshape(z[off:off + n * n], n, n).T   # row-major vec
    mask = ca.MX.sym("mask", T * m)
    bnd = ca.MX.sym("bnd", T * m)
    refsym = ca.MX.sym("ref", (T + 1) * n)      # stage by stage
    ref = ca.reshape(refsym, n, T + 1)
    Q, R, S = ca.DM(problem.Q), ca.DM(problem.R), ca.DM(problem.S)
    nu = T * m
    G = ca.MX(n, nu)
    sx = xm
    H = ca.MX(nu, nu)
    g = ca.MX(nu, 1)
    Gs, ss = [G], [sx]
    xlin = xm                                   # the plan's first state is the measurement
    for t in range(T):
        Et = ca.DM.zeros(m, nu)
        Et[:, t * m:(t + 1) * m] = ca.DM.eye(m)
        xt_bar = xlin if t == 0 else xbar[:, t]
        F, A, B = lin(xt_bar, ubar[:, t], th)
        c = F - A @ xt_bar - B @ ubar[:, t]
        e = sx - ref[:, t]
        H += 2 * (G.T @ Q @ G + G.T @ S @ Et + Et.T @ S.T @ G + Et.T @ R @ Et)
        g += 2 * (G.T @ Q @ e + Et.T @ S.T @ e)
        G = A @ G + B @ Et
        sx = A @ sx + c
        Gs.append(G)
        ss.append(sx)
    eT = sx - ref[:, T]
    H += 2 * G.T @ P @ G
    g += 2 * G.T @ P @ eT
    H = 0.5 * (H + H.T)
    Md = ca.diag(mask)
    Id = ca.MX.eye(nu)
    fixed = Id - Md
    Ht = Md @ H @ Md + fixed
    rhs = -Md @ g - Md @ H @ fixed @ bnd + fixed @ bnd
    U = ca.solve(Ht, rhs)
    X = ca.vertcat(*[ss[t] + Gs[t] @ U for t in range(T + 1)])
    out = ca.vertcat(U, X)
    V = ca.MX.sym("V", nz, d)
    dout = ca.jtimes(out, z, V)
    return ca.Function("mpc_step", [z, mask, bnd, refsym, V], [out, dout, H, g])


def ad_hessian(cost) -> object:
    """V''_app(θ₀) of a :class:`~idmpc.application.plant_cost.PlantApplicationCost` by automatic
    differentiation through the closed loop (see the module docstring).

    Parameters
    ----------
    cost : PlantApplicationCost

    Returns
    -------
    HessianEstimate
        method "ad"; ``info`` holds the replica's largest deviation from the engine's θ₀ loop
        (in state scales) and the number of samples with an active input bound.

    Raises
    ------
    UnsupportedError
        The MPC uses a feature the differentiation does not cover (the message names it).
    NumericalError
        The replica of the θ₀ loop does not reproduce the engine's trajectory.
    """
    t0 = time.perf_counter()
    J, worst, n_active = closed_loop_sensitivity(cost)
    K = J.shape[0]
    Hm = 2.0 / K * np.einsum("kid,kie->de", J, J)
    return HessianEstimate(0.5 * (Hm + Hm.T), evaluations=1, seconds=time.perf_counter() - t0,
                           method="ad", info={"replica_deviation": worst, "samples_with_active_bound":
                                              n_active, "steps": K})


def _true_step(plant, Ts: float, substeps: int, free: tuple):
    """The true plant's sample (RK4 with ``substeps``) and its Jacobians in x, u and the free θ."""
    import casadi as ca

    th = ca.SX.sym("th", len(free))
    pars = dict(plant.parameters)
    for i, name in enumerate(free):
        pars[name] = th[i]
    x, u, xn = rk4_expression(plant, Ts, substeps, pars)
    return ca.Function("truth", [x, u, th], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u), ca.jacobian(xn, th)])


def _box_qp(H, g, lo, hi):
    """The exact box QP min ½UᵀHU + gᵀU, lo ≤ U ≤ hi (bounded-variable least squares): which
    inputs are free (mask 1) and the bound of those that are not."""
    from scipy.optimize import lsq_linear

    L = np.linalg.cholesky(H)
    U = lsq_linear(L.T, -np.linalg.solve(L, g), bounds=(lo, hi), method="bvls", tol=1e-15).x
    at_lo = U <= lo + 1e-10 * np.maximum(1.0, np.abs(lo))
    at_hi = U >= hi - 1e-10 * np.maximum(1.0, np.abs(hi))
    return (~(at_lo | at_hi)).astype(float), np.where(at_lo, lo, np.where(at_hi, hi, 0.0))


def closed_loop_sensitivity(cost):
    """(J (K, n, d) = ∂x_k/∂θ in state scales for k = 1…K, the replica's deviation from the
    engine's θ₀ loop, the number of samples with an active input bound)."""
    s = cost.settings
    _supported(s)
    model = cost.model
    plant = model.plant
    free = tuple(model.free)
    theta0 = np.asarray(model.theta, float)
    n, m, T, d = plant.n, plant.m, int(s.horizon), len(free)
    problem = mpc_problem(plant, s)
    lo_u, hi_u = problem.u_lower, problem.u_upper
    Pflat, dP = _terminal(plant, s, problem, free, theta0)
    step = _step_function(plant, s, problem, free)
    true_step = _true_step(plant, s.Ts, cost.substeps, free)
    controller = cost.semantics == "controller"
    K = int(cost.steps)
    xk = np.asarray(cost.x0, float).copy()
    xbar = np.tile(xk, (T + 1, 1))
    ubar = np.zeros((T, m))
    dx = np.zeros((n, d))
    dxbar = np.zeros((T + 1, n, d))
    dubar = np.zeros((T, m, d))
    scale = np.asarray(plant.x_scale, float)
    base = cost._cache["base"]
    J = []
    worst = 0.0
    n_active = 0
    lo_T, hi_T = np.tile(lo_u, T), np.tile(hi_u, T)
    for k in range(K):
        if k > 0:   # the shift of the engine: plan moved one stage, its last stage repeated
            xbar = np.vstack([xbar[1:], xbar[-1:]])
            ubar = np.vstack([ubar[1:], ubar[-1:]])
            dxbar = np.concatenate([dxbar[1:], dxbar[-1:]])
            dubar = np.concatenate([dubar[1:], dubar[-1:]])
        xbar[0] = xk
        dxbar[0] = dx
        ref = problem.references(xbar)
        zv = np.concatenate([theta0, xk, xbar.ravel(), ubar.ravel(), Pflat])
        Vz = np.concatenate([np.eye(d) if controller else np.zeros((d, d)), dx,
                             dxbar.reshape(-1, d), dubar.reshape(-1, d),
                             dP if controller else np.zeros((n * n, d))])
        free_all = np.ones(T * m)
        _, _, Hn, gn = step(zv, free_all, np.zeros(T * m), ref.ravel(), Vz)
        Hn, gn = np.asarray(Hn), np.asarray(gn).ravel()
        mask, bnd = _box_qp(Hn, gn, lo_T, hi_T)
        n_active += int(np.any(mask == 0))
        out, dout, _, _ = step(zv, mask, bnd, ref.ravel(), Vz)
        out, dout = np.asarray(out).ravel(), np.asarray(dout)
        U, X = out[:T * m], out[T * m:]
        dU, dX = dout[:T * m], dout[T * m:]
        ubar = U.reshape(T, m)
        xbar = X.reshape(T + 1, n)
        dubar = dU.reshape(T, m, d)
        dxbar = dX.reshape(T + 1, n, d)
        uk = np.clip(ubar[0], lo_u, hi_u)
        duk = dubar[0] * (mask[:m] > 0)[:, None]
        xn_, Ax, Bu, Bth = (np.asarray(v) for v in true_step(xk, uk, theta0))
        dx = Ax @ dx + Bu @ duk + (0.0 if controller else Bth)
        xk = xn_.ravel()
        worst = max(worst, float(np.max(np.abs((xk - base[k + 1]) / scale))))
        J.append(dx / scale[:, None])
    if worst > 1e-8:
        raise NumericalError(f"the differentiated replica of the MPC's closed loop departs from the "
                             f"engine's by {worst:.3g} (state scales); its V''_app would not be the "
                             "engine's: use central differences", field="hessian.method")
    return np.array(J), worst, n_active
