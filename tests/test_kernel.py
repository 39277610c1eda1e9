"""The compiled MPC engine: the Riccati active-set LQ solver and the fused step.

Independent truth: Clarabel (interior point, through cvxpy) and OSQP on the same QP
written out in sparse (x, u) form; KKT conditions assembled here from the problem
data; CasADi's own derivatives; and the OSQP engine's closed loops.
"""

from __future__ import annotations

import os
import subprocess
import sys

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import reference_solve
from idmpc.nmpc.ctarget.build import c_compiler
from idmpc.qp.active_set import solve_lq
from idmpc.qp.riccati import LQ_CAPPED, LQ_SOLVED, lq_cost, lq_workspace

# the compiled engines "auto" takes: the C one where a C compiler exists, numba's otherwise
COMPILED = ("c", "kernel")


def random_lq(rng, T, n, m, rate):
    """A random strictly convex LTV LQ problem with input and (optionally) rate bounds."""
    nx = n + m if rate else n
    A = np.zeros((T, nx, nx))
    B = np.zeros((T, nx, m))
    c = 0.1 * rng.normal(size=(T, nx))
    for k in range(T):
        A[k, :n, :n] = np.eye(n) + 0.2 * rng.normal(size=(n, n))
        B[k, :n] = rng.normal(size=(n, m))
        if rate:
            B[k, n:] = np.eye(m)
            c[k, n:] = 0.0
    Q = np.zeros((T + 1, nx, nx))
    for k in range(T + 1):
        G = rng.normal(size=(nx, nx))
        Q[k] = 0.1 * G @ G.T
    M = 0.05 * rng.normal(size=(T, nx, m))
    R = np.zeros((T, m, m))
    for k in range(T):
        G = rng.normal(size=(m, m))
        R[k] = G @ G.T + 0.5 * np.eye(m)
        # keep the stage Hessian [[Q, M], [Mᵀ, R]] positive semidefinite
        Q[k] += M[k] @ np.linalg.solve(R[k], M[k].T) + 1e-9 * np.eye(nx)
    q = rng.normal(size=(T + 1, nx))
    r = rng.normal(size=(T, m))
    lo = -rng.uniform(0.2, 1.0, size=(T, m))
    hi = rng.uniform(0.2, 1.0, size=(T, m))
    dlo = -rng.uniform(0.1, 0.5, size=m) if rate else np.full(m, -np.inf)
    dhi = rng.uniform(0.1, 0.5, size=m) if rate else np.full(m, np.inf)
    x0 = 2.0 * rng.normal(size=nx)
    if rate:
        x0[n:] = rng.uniform(-0.2, 0.2, size=m)
    return dict(x0=x0, A=A, B=B, c=c, Q=Q, M=M, R=R, q=q, r=r, lo=lo, hi=hi, dlo=dlo, dhi=dhi,
                iu=n if rate else -1)


def sparse_qp(p):
    """The LQ problem as min ½zᵀPz + qᵀz, E z = e, G z ≤ g over z = (x_0…x_T, u_0…u_{T−1})."""
    A, B = p["A"], p["B"]
    T, nx, m = B.shape
    nX = (T + 1) * nx
    nz = nX + T * m
    P = np.zeros((nz, nz))
    qv = np.zeros(nz)
    ix = lambda k: slice(k * nx, (k + 1) * nx)  # noqa: E731
    iu = lambda k: slice(nX + k * m, nX + (k + 1) * m)  # noqa: E731
    for k in range(T + 1):
        P[ix(k), ix(k)] = p["Q"][k]
        qv[ix(k)] = p["q"][k]
    for k in range(T):
        P[iu(k), iu(k)] = p["R"][k]
        P[ix(k), iu(k)] = p["M"][k]
        P[iu(k), ix(k)] = p["M"][k].T
        qv[iu(k)] = p["r"][k]
    E = np.zeros(((T + 1) * nx, nz))
    e = np.zeros((T + 1) * nx)
    E[:nx, :nx] = np.eye(nx)
    e[:nx] = p["x0"]
    for k in range(T):
        rows = slice((k + 1) * nx, (k + 2) * nx)
        E[rows, ix(k + 1)] = np.eye(nx)
        E[rows, ix(k)] = -A[k]
        E[rows, iu(k)] = -B[k]
        e[rows] = p["c"][k]
    G, g, kind = [], [], []
    for k in range(T):
        for j in range(m):
            row = np.zeros(nz)
            row[nX + k * m + j] = 1.0
            G += [row, -row]
            g += [p["hi"][k, j], -p["lo"][k, j]]
            kind += [("b", k, j, 1), ("b", k, j, -1)]
            if p["iu"] >= 0:
                rr = row.copy()
                rr[k * nx + p["iu"] + j] -= 1.0       # u_kj − x_k[iu + j]
                G += [rr, -rr]
                g += [p["dhi"][j], -p["dlo"][j]]
                kind += [("r", k, j, 1), ("r", k, j, -1)]
    return P, qv, E, e, np.array(G), np.array(g), kind


def solve(p, max_iter=500, pdas=6, u0=None):
    T, nx, m = p["B"].shape
    u = np.zeros((T, m)) if u0 is None else u0.copy()
    x = np.zeros((T + 1, nx))
    Wb, Wr = np.zeros((T, m), np.int64), np.zeros((T, m), np.int64)
    ws = lq_workspace(T, nx, m)
    status, it = solve_lq(p["x0"], p["A"], p["B"], p["c"], p["Q"], p["M"], p["R"], p["q"], p["r"],
                          p["lo"], p["hi"], p["dlo"], p["dhi"], p["iu"], u, x, Wb, Wr, ws, max_iter, pdas)
    return status, it, u, x, Wb, Wr, ws


def clarabel(p):
    import cvxpy as cp

    P, qv, E, e, G, g, _ = sparse_qp(p)
    z = cp.Variable(P.shape[0])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(P)) + qv @ z), [E @ z == e, G @ z <= g])
    reference_solve(prob)
    return prob.value, z.value


def kkt_residual(p, u, x, Wb, Wr, ws):
    """max |∇L| with the kernel's inequality multipliers and least-squares equality ones,
    plus the sign and complementarity violations."""
    P, qv, E, e, G, g, kind = sparse_qp(p)
    z = np.concatenate([x.ravel(), u.ravel()])
    mu = np.zeros(len(kind))
    mub, mur = ws[20], ws[21]
    for i, (typ, k, j, side) in enumerate(kind):
        W = Wb if typ == "b" else Wr
        if W[k, j] == side:
            mu[i] = (mub if typ == "b" else mur)[k, j]
    grad = P @ z + qv + G.T @ mu
    nu = np.linalg.lstsq(E.T, -grad, rcond=None)[0]
    scale = 1.0 + np.abs(P @ z + qv).max()
    return {"stationarity": np.abs(grad + E.T @ nu).max() / scale,
            "primal": max(np.max(G @ z - g), np.abs(E @ z - e).max(), 0.0),
            "sign": max(-mu.min(), 0.0) / scale,
            "complementarity": np.abs(mu * (G @ z - g)).max() / scale}


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), T=st.integers(1, 25), n=st.integers(1, 4), m=st.integers(1, 2),
       rate=st.booleans())
def test_lq_matches_clarabel_and_satisfies_kkt(seed, T, n, m, rate):
    rng = np.random.default_rng(seed)
    p = random_lq(rng, T, n, m, rate)
    status, _, u, x, Wb, Wr, ws = solve(p)
    assert status == LQ_SOLVED
    J = lq_cost(x, u, p["Q"], p["M"], p["R"], p["q"], p["r"])
    Jc, _ = clarabel(p)
    assert abs(J - Jc) <= 1e-8 * max(1.0, abs(Jc))
    res = kkt_residual(p, u, x, Wb, Wr, ws)
    assert res["primal"] <= 1e-9
    assert res["stationarity"] <= 1e-8 and res["sign"] <= 1e-9 and res["complementarity"] <= 1e-8, res


def clarabel_penalized(p, xlo, xhi, w):
    """The LQ problem plus Σ_{k≥1} Σ_i w_i dist(x_ki, [xlo_i, xhi_i])², by Clarabel (slacks)."""
    import cvxpy as cp

    P, qv, E, e, G, g, _ = sparse_qp(p)
    T, nx, _ = p["B"].shape
    n = xlo.size
    z = cp.Variable(P.shape[0])
    s = cp.Variable((T, n), nonneg=True)
    X = cp.reshape(z[:(T + 1) * nx], (T + 1, nx), order="C")[1:, :n]
    cons = [E @ z == e, G @ z <= g]
    for i in range(n):
        if np.isfinite(xhi[i]):
            cons.append(X[:, i] - s[:, i] <= xhi[i])
        if np.isfinite(xlo[i]):
            cons.append(X[:, i] + s[:, i] >= xlo[i])
    obj = 0.5 * cp.quad_form(z, cp.psd_wrap(P)) + qv @ z + cp.sum(cp.square(s) @ w)
    prob = cp.Problem(cp.Minimize(obj), cons)
    reference_solve(prob)
    return prob.value


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), T=st.integers(1, 20), n=st.integers(1, 3), m=st.integers(1, 2),
       rate=st.booleans(), weight=st.sampled_from([0.1, 10.0, 1e3]))
def test_soft_state_bounds_match_clarabel(seed, T, n, m, rate, weight):
    """The damped Newton method on the pieces of the quadratic state penalty (convex, C¹)
    reaches the penalized problem's optimum: cost = Clarabel's on the slack form."""
    from idmpc.qp.penalized import solve_lq_penalized

    rng = np.random.default_rng(seed)
    p = random_lq(rng, T, n, m, rate)
    Tn, nx, mm = p["B"].shape
    # bounds the unconstrained trajectory violates (half the state's range), some absent
    _, _, _, x_free, _, _, _ = solve(p)
    span = np.abs(x_free[1:, :n]).max(axis=0) + 1e-3
    xhi = np.where(rng.random(n) < 0.8, 0.5 * span, np.inf)
    xlo = np.where(rng.random(n) < 0.8, -0.5 * span, -np.inf)
    w = np.where(np.isfinite(xhi) | np.isfinite(xlo), weight, 0.0)
    u, x = np.zeros((Tn, mm)), np.zeros((Tn + 1, nx))
    Wb, Wr = np.zeros((Tn, mm), np.int64), np.zeros((Tn, mm), np.int64)
    ws = lq_workspace(Tn, nx, mm)
    Q0, q0 = p["Q"].copy(), p["q"].copy()
    scratch = [np.zeros((Tn + 1, n), np.int64), np.zeros((Tn + 1, n)), np.zeros((Tn + 1, n)),
               np.zeros((Tn, mm)), np.zeros((Tn + 1, nx))]
    status, _ = solve_lq_penalized(p["x0"], p["A"], p["B"], p["c"], p["Q"], p["M"], p["R"], p["q"], p["r"],
                                   p["lo"], p["hi"], p["dlo"], p["dhi"], p["iu"], u, x, Wb, Wr, ws, 2000, 6,
                                   xlo, xhi, w, *scratch, 50)
    assert status == LQ_SOLVED
    assert np.array_equal(p["Q"], Q0) and np.array_equal(p["q"], q0)   # handed back unchanged
    d = np.maximum(np.maximum(x[1:, :n] - xhi, xlo - x[1:, :n]), 0.0)
    J = lq_cost(x, u, p["Q"], p["M"], p["R"], p["q"], p["r"]) + np.sum(d**2 @ w)
    Jc = clarabel_penalized(p, xlo, xhi, w)
    assert abs(J - Jc) <= 1e-8 * max(1.0, abs(Jc)), (J, Jc)
    assert np.all(u >= p["lo"] - 1e-12) and np.all(u <= p["hi"] + 1e-12)


def test_iteration_cap_returns_the_best_feasible_point():
    rng = np.random.default_rng(3)
    p = random_lq(rng, 25, 3, 2, True)
    full = solve(p)
    assert full[0] == LQ_SOLVED and full[1] > 3   # a problem that needs several working-set changes
    J_opt = lq_cost(full[3], full[2], p["Q"], p["M"], p["R"], p["q"], p["r"])
    start = np.zeros_like(full[2])
    status, it, u, x, *_ = solve(p, max_iter=2, pdas=1, u0=start)
    assert status == LQ_CAPPED and it == 2
    _, _, E, e, G, g, _ = sparse_qp(p)
    z = np.concatenate([x.ravel(), u.ravel()])
    assert np.max(G @ z - g) <= 1e-12 and np.abs(E @ z - e).max() <= 1e-9   # feasible
    J = lq_cost(x, u, p["Q"], p["M"], p["R"], p["q"], p["r"])
    # no worse than the projected start (0 is feasible here), no better than the optimum
    x0 = np.zeros_like(x)
    from idmpc.qp.riccati import lq_simulate

    lq_simulate(p["x0"], p["A"], p["B"], p["c"], start, x0)
    assert J_opt - 1e-9 <= J <= lq_cost(x0, start, p["Q"], p["M"], p["R"], p["q"], p["r"]) + 1e-12


def test_infeasible_rate_bound_from_the_previous_input_is_reported():
    rng = np.random.default_rng(1)
    p = random_lq(rng, 5, 2, 1, True)
    p["x0"][2] = p["hi"][0, 0] + p["dhi"][0] + 0.5   # u_{−1} too far above the box
    status = solve(p)[0]
    assert status == 2


# ---------------------------------------------------------------- the compiled step
@pytest.fixture(scope="module")
def pendulum():
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.studies.mpc import build_controller as _controller

    return load_mpc_scenario, _controller


@pytest.mark.parametrize("plant_name", ["reaction_wheel_pendulum", "two_link_arm", "cart_pole"])
def test_generated_derivatives_equal_casadi(plant_name):
    from idmpc.nmpc.discretize import Linearizer
    from idmpc.nmpc.kernel_cache import load_kernel
    from idmpc.plants import get_plant

    plant = get_plant(plant_name)
    mod = load_kernel(plant, 2, plant.n)
    lin = Linearizer(plant, 0.03, substeps=2, horizon=1, jit=False)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.normal(size=plant.n), rng.normal(size=plant.m)
        # stage 1 of a 3-stage buffer, augmented by 2 (those entries must stay untouched)
        X, U = np.full((3, plant.n), np.nan), np.full((3, plant.m), np.nan)
        X[1], U[1] = x, u
        Ak = np.full((3, plant.n + 2, plant.n + 2), 7.0)
        Bk, ck = np.full((3, plant.n + 2, plant.m), 7.0), np.full((3, plant.n + 2), 7.0)
        P = np.array([float(plant.parameters[k]) for k in mod.PARAMETERS])
        mod.lin(X, U, 1, 0.03, Ak, Bk, ck, P)
        A, B, c = lin(x[None], u[None])
        n = plant.n
        assert np.allclose(Ak[1, :n, :n], A[0], rtol=1e-12, atol=1e-12)
        assert np.allclose(Bk[1, :n], B[0], rtol=1e-12, atol=1e-12)
        assert np.allclose(ck[1, :n], c[0], rtol=1e-12, atol=1e-10)
        assert np.all(Ak[[0, 2]] == 7.0) and np.all(Ak[1, n:] == 7.0) and np.all(Ak[1, :, n:] == 7.0)
        assert np.all(ck[1, n:] == 7.0) and np.all(Bk[1, n:] == 7.0)


def test_unsupported_operation_is_named():
    import casadi as ca

    from idmpc.nmpc.codegen import UnsupportedOperation, function_source

    x = ca.MX.sym("x", 2, 2)
    f = ca.Function("f", [x], [ca.inv(x)])
    with pytest.raises(UnsupportedOperation, match="cannot write CasADi operation"):
        function_source(f, "f", ["X", "Y"], ["X[{i}]"], ["Y[{r}, {c}]"])


@pytest.mark.parametrize("name, steps", [("pendulum-balance", 60), ("pendulum-swingup", 120),
                                         ("arm-reach", 60)])
def test_recorded_step_qps_match_osqp_and_clarabel(pendulum, name, steps):
    """Every 10th QP of a kernel closed loop, written out and solved by OSQP and Clarabel."""
    from idmpc.qp import OSQPSolver
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load(name)
    plant, ker = ctrl(sc, "slmpc", "kernel")
    x0 = np.asarray(sc.task.x0, float)
    checked = 0
    state = ker.initial_state(x0)
    run = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, steps)   # the states to visit
    for k in range(steps):
        _, state, rec = ker.step(state, run.x[k])
        if k % 10:
            continue
        assert rec.status == "solved"
        p = ker.last_problem()
        xs, us = p.pop("x"), p.pop("u")
        J = lq_cost(xs, us, p["Q"], p["M"], p["R"], p["q"], p["r"])
        Jc, _ = clarabel(p)
        P, qv, E, e, G, g, _ = sparse_qp(p)
        Aall = sp.csc_matrix(np.vstack([E, G]))
        s = OSQPSolver(sp.csc_matrix(np.triu(P)), qv, Aall, np.concatenate([e, np.full(g.size, -np.inf)]),
                       np.concatenate([e, g]), eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polish=True)
        z = s.solve().z
        Jo = 0.5 * z @ P @ z + qv @ z
        tol = 1e-8 * max(1.0, abs(Jc))
        assert abs(J - Jc) <= tol, (k, J, Jc)
        assert J <= Jo + tol, (k, J, Jo)          # OSQP (first order) is never better
        checked += 1
    assert checked == steps // 10


def test_kernel_closed_loop_equals_osqp_engine(pendulum):
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    for name in ("pendulum-balance", "arm-reach"):
        sc = load(name)
        x0 = np.asarray(sc.task.x0, float)
        K = round(sc.task.duration / sc.mpc.settings.Ts)
        plant, ker = ctrl(sc, "slmpc", "kernel")
        r_k = simulate_mpc(plant, ker, x0, K)
        r_o = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, K)
        # OSQP solves to eps 1e-5; the kernel exactly: the closed loops agree to that order
        assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-4
        # (relative: the pendulum's wheel angle is an unpenalized integral of ~260 rad)
        assert np.all(np.abs(r_k.x[-1] - r_o.x[-1]) <= 1e-4 * (1 + np.abs(r_o.x[-1])))
        assert ker.stats["fallbacks"] == 0 and r_k.max_constraint_violation <= 0.0


@pytest.mark.parametrize("engine", ["kernel", "osqp"])
def test_swingup_is_caught_for_perturbed_starts(pendulum, engine):
    """The swing-up is chaotic in the start; success, not cost, must be robust (k = 3…12)."""
    from idmpc.studies.mpc import run_mpc

    load, _ = pendulum
    caught = 0
    for k in range(3, 13):
        sc = load("pendulum-swingup", overrides={"task.x0": [10.0**-k, 0.0, 0.0, 0.0],
                                                  "mpc.engine": engine})
        res = run_mpc(sc)
        assert res.summary["engine"] == engine
        caught += bool(res.summary["goal_reached"])
    assert caught >= 9


def test_rate_bounds_and_weights_run_on_the_kernel(pendulum):
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load("pendulum-balance", overrides={"mpc.du_bounds": [1.5], "mpc.rate_weight": [0.05]})
    plant, ker = ctrl(sc, "slmpc", "kernel")
    assert ker.engine == "kernel"
    x0 = np.asarray(sc.task.x0, float)
    r_k = simulate_mpc(plant, ker, x0, 100)
    r_o = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, 100)
    assert np.max(np.abs(np.diff(r_k.u[:, 0]))) <= 1.5 + 1e-9
    assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-3


def test_step_converts_other_array_types_and_rejects_bad_input(pendulum):
    """The compiled step takes only float64 C arrays; lists, float32 and strided views
    take the converting path with the same result; NaN, a wrong size and a state of
    another controller are named errors, not garbage read from memory."""
    from idmpc.errors import DimensionError, NotFiniteError

    load, ctrl = pendulum
    sc = load("pendulum-balance")
    _, ker = ctrl(sc, "slmpc", "kernel")
    x0 = np.asarray(sc.task.x0, float)
    s0 = ker.initial_state(x0)
    u_ref, s1, _ = ker.step(s0, x0)
    u_ref2, _, _ = ker.step(s1, x0 + 0.01)
    strided = np.repeat(x0, 2)[::2]
    assert not strided.flags.c_contiguous
    for x in (list(x0), x0.astype(np.float32), strided):
        u, _, _ = ker.step(ker.initial_state(x0), x)
        assert np.allclose(u, u_ref, rtol=1e-6, atol=1e-6)
    u2, _, _ = ker.step(s1, list(x0 + 0.01))
    assert np.array_equal(u2, u_ref2)
    bad = x0.copy()
    bad[1] = np.nan
    with pytest.raises(NotFiniteError):
        ker.step(s0, bad)
    with pytest.raises(NotFiniteError):
        ker.step(s0, x0[:3])
    _, other = ctrl(load("pendulum-balance", overrides={"mpc.horizon": 20}), "slmpc", "kernel")
    with pytest.raises(DimensionError, match="initial_state"):
        ker.step(other.initial_state(x0), x0)


def test_quadratic_soft_state_bounds_run_on_the_kernel_as_on_osqp(pendulum):
    """|θ̇p| ≤ 1 rad/s (active: the free balance swings at 3.8 rad/s), quadratic penalty:
    the kernel's closed loop is the OSQP engine's (same penalized QPs)."""
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load("pendulum-balance", overrides={"mpc.x_upper": [np.inf, 1.0, np.inf, np.inf],
                                             "mpc.x_lower": [-np.inf, -1.0, -np.inf, -np.inf],
                                             "mpc.state_bound_penalty": "quadratic",
                                             "mpc.state_bound_weight": 1e3})
    plant, ker = ctrl(sc, "slmpc", "kernel")
    assert ker.engine == "kernel"
    x0 = np.asarray(sc.task.x0, float)
    r_k = simulate_mpc(plant, ker, x0, 200)
    r_o = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, 200)
    free = simulate_mpc(plant, ctrl(load("pendulum-balance"), "slmpc", "kernel")[1], x0, 200)
    assert free.x[:, 1].max() > 3.5 and r_k.x[:, 1].max() < free.x[:, 1].max() - 0.5   # it acts
    assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-4
    assert np.all(np.abs(r_k.x[:, :2] - r_o.x[:, :2]) <= 1e-3)
    assert ker.stats["fallbacks"] == 0 and ker.stats["capped"] == 0
    from idmpc.studies.mpc import run_mpc

    res = run_mpc(sc)                     # the result reports the excess over the soft bounds
    xr = res.run.x
    assert res.summary["max_state_bound_violation"][1] == pytest.approx(max(xr[:, 1].max() - 1.0, -1.0 - xr[:, 1].min()))
    assert res.summary["max_state_bound_violation"][1] > 0.5 and res.summary["max_state_bound_violation"][0] == 0.0


@pytest.mark.parametrize("name, steps", [("pendulum-swingup", 150), ("arm-track", 120)])
def test_sqp_iterations_run_on_the_kernel_as_on_osqp(pendulum, name, steps):
    """iterations = 3 (re-linearized along each iterate, trust region in the scaled
    variables): the kernel's closed loop is the OSQP engine's, and SQP changes it."""
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load(name, overrides={"mpc.iterations": 3})
    plant, ker = ctrl(sc, "slmpc", "kernel")
    assert ker.engine == "kernel"
    x0 = np.asarray(sc.task.x0, float)
    r_k = simulate_mpc(plant, ker, x0, steps, keep_records=True)
    r_o = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, steps)
    assert all(r.iterations == 3 for r in r_k.records)
    assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-4
    assert ker.stats["fallbacks"] == 0
    # SQP did something: the first plan moves off the single linearization's
    one = ctrl(load(name), "slmpc", "kernel")[1]
    _, _, rec1 = one.step(one.initial_state(x0), x0)
    _, _, rec3 = ker.step(ker.initial_state(x0), x0)
    assert np.max(np.abs(rec3.u_plan - rec1.u_plan)) > 1e-3


def test_compiled_expm_equals_scipy():
    """Padé [13/13] with scaling and squaring, as scipy's, on ‖Z‖₁ up to ~30 (the ZOH sees
    J·Ts, ‖·‖ of order 1; far beyond, both results carry the exponential's conditioning)."""
    import scipy.linalg as sl

    from idmpc.nmpc._zoh_template import expm_pade13

    rng = np.random.default_rng(0)
    for N in (1, 2, 3, 6, 8):
        for scale in (1e-6, 1e-2, 1.0, 5.0, 10.0):    # 10: up to three squarings
            Z = rng.standard_normal((N, N)) * scale / np.sqrt(N)
            E, W = np.zeros((N, N)), np.zeros((6, N, N))
            expm_pade13(Z, E, W)
            R = sl.expm(Z)
            assert np.linalg.norm(E - R, 1) <= 1e-13 * np.linalg.norm(R, 1), (N, scale)


def test_zoh_runs_on_the_kernel_as_on_osqp(pendulum):
    """discretization = "zoh": the kernel's linearization is the exact ZOH of the OSQP
    engine (Linearizer, scipy's expm) and the closed loops agree."""
    from idmpc.nmpc.discretize import Linearizer
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load("pendulum-balance", overrides={"mpc.discretization": "zoh"})
    plant, ker = ctrl(sc, "slmpc", "kernel")
    assert ker.engine == "kernel"
    x0 = np.asarray(sc.task.x0, float)
    _, state, _ = ker.step(ker.initial_state(x0), x0)
    # the second step linearizes along the first step's shifted plan
    x1 = state.x_plan[1]
    ker.step(state, x1)
    p = ker.last_problem()
    T, n = ker.T, plant.n
    xbar = np.vstack([x1, state.x_plan[2:], state.x_plan[-1:]])[:T]
    ubar = np.vstack([state.u_plan[1:], state.u_plan[-1:]])
    A, B, c = Linearizer(plant, sc.mpc.settings.Ts, method="zoh", horizon=T, jit=False)(xbar, ubar)
    assert np.allclose(p["A"][:, :n, :n], A, rtol=1e-11, atol=1e-12)
    assert np.allclose(p["B"][:, :n], B, rtol=1e-11, atol=1e-12)
    assert np.allclose(p["c"][:, :n], c, rtol=1e-11, atol=1e-11)
    r_k = simulate_mpc(plant, ctrl(sc, "slmpc", "kernel")[1], x0, 200)
    r_o = simulate_mpc(plant, ctrl(sc, "slmpc", "osqp")[1], x0, 200)
    assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-4


def test_auto_runs_every_state_bound_on_the_kernel_and_says_how(pendulum, cart):
    """Hard and exact-penalty state bounds select the compiled engine (its interior
    point); the quadratic penalty its active set; the controller says which. (The cart's
    and the pendulum's compiled modules of the other tests: no compile here.)"""
    from idmpc.bench.cart import cart_on_track, cart_settings
    from idmpc.nmpc.engines import make_controller

    for pen in ("exact", "hard"):
        c = make_controller(cart_on_track(), cart_settings(pen))
        assert c.engine in COMPILED and c.solver == "ipm" and pen in c.engine_note
    load, ctrl = pendulum
    sc = load("pendulum-balance", overrides={"mpc.x_lower": [-10, -100, -1e9, -1e9],
                                             "mpc.state_bound_penalty": "quadratic"})
    _, c = ctrl(sc, "slmpc")
    assert c.engine in COMPILED and c.solver == "active_set" and "quadratic" in c.engine_note


def test_without_numba_the_osqp_engine_runs_with_one_warning(tmp_path):
    code = (
        "import warnings, numpy as np\n"
        "from idmpc.scenario.kinds import load_mpc_scenario\nfrom idmpc.studies.mpc import build_controller as _controller\n"
        "from idmpc.qp.active_set import solve_lq\n"
        "assert not hasattr(solve_lq, 'py_func')   # plain Python\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    p, c = _controller(load_mpc_scenario('pendulum-balance'), 'slmpc')\n"
        "msgs = [str(x.message) for x in w if 'compiled MPC engine' in str(x.message)]\n"
        "assert c.engine == 'osqp' and len(msgs) == 1 and '\\n' not in msgs[0], msgs\n"
        "print('ok')\n")
    # neither compiled engine: no numba and no C compiler
    env = {**os.environ, "IDMPC_DISABLE_NUMBA": "1", "IDMPC_CACHE_DIR": str(tmp_path), "CC": "no-such-cc"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
    # no numba but a C compiler: the compiled engine in C runs, without a warning
    if c_compiler() is not None:
        code_c = code.replace("assert c.engine == 'osqp' and len(msgs) == 1 and '\\n' not in msgs[0], msgs",
                              "assert c.engine == 'c' and not msgs, msgs")
        assert code_c != code
        env = {**os.environ, "IDMPC_DISABLE_NUMBA": "1", "IDMPC_CACHE_DIR": str(tmp_path)}
        env.pop("CC", None)
        r = subprocess.run([sys.executable, "-c", code_c], env=env, capture_output=True, text=True)
        assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_parameter_sets_of_one_plant_share_one_compiled_kernel():
    """Plant parameters are run-time values: a second parameter set loads no new module,
    and its closed loop is the OSQP engine's with those parameters (the same problem)."""
    from idmpc.nmpc import SLMPC, KernelMPC, NMPCSettings
    from idmpc.nmpc import kernel_cache as K
    from idmpc.plants import get_plant

    plant = get_plant("reaction_wheel_pendulum")
    s = NMPCSettings(Ts=0.02, horizon=30, state_weight=[10, 1, 0, 0.01], input_weight=[0.1],
                     target=[np.pi, 0, 0, 0], wrap=(0,))
    a = KernelMPC(plant, s)
    before = dict(K._MODULES)
    heavier = plant.with_parameters(m=0.35, J=5.0e-3)
    b = a.with_parameters(m=0.35, J=5.0e-3)
    assert K._MODULES == before and b._mod is a._mod          # no new module, no compile
    src = a.source_path.read_text()                            # inspectable, parameters not literals
    assert "PARAMETERS = ('J', 'Jr', 'm', 'l', 'g', 'k')" in src and "def lin(X, U, k, dt, A, B, c, P):" in src
    assert repr(plant.parameters["Jr"]) not in src
    assert b.plant.parameters["m"] == 0.35 and a.plant.parameters["m"] == plant.parameters["m"]
    x0 = np.array([np.pi - 0.3, 0.0, 0.0, 0.0])
    from idmpc.sim.nonlinear import simulate_mpc

    rk = simulate_mpc(heavier, b, x0, 60)
    ro = simulate_mpc(heavier, SLMPC(heavier, s), x0, 60)
    ra = simulate_mpc(heavier, a, x0, 60)                      # the controller with the old model
    assert abs(rk.closed_loop_cost / ro.closed_loop_cost - 1) < 1e-4
    assert abs(ra.closed_loop_cost / ro.closed_loop_cost - 1) > 1e-3   # the parameters matter
    with pytest.raises(ValueError, match="unknown parameters"):
        a.with_parameters(mass=1.0)


# ------------------------------------------- hard state bounds (the interior point)
@pytest.fixture(scope="module")
def cart():
    """The cart on a ±0.5 m track written as a user writes a plant, and its kernel."""
    from idmpc.bench.cart import cart_on_track, cart_settings
    from idmpc.nmpc.engines import make_controller

    plant, s = cart_on_track(), cart_settings()
    ctrl = make_controller(plant, s)
    assert ctrl.engine in COMPILED and ctrl.solver == "ipm" and "hard" in ctrl.engine_note
    return plant, s, ctrl


def test_cart_swing_up_rides_the_hard_track_bound(cart):
    """From perturbed hanging starts the compiled engine swings the pole up with the cart
    inside the track to 1e-6 m at every sample, and the bound is active (the cart
    reaches the track's end); unconstrained the same swing-up leaves the track."""
    from idmpc.bench.cart import TRACK, _starts, swung_up
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, ctrl = cart
    for x0 in _starts(3, 0):
        run = simulate_mpc(plant, ctrl, x0, 160)
        assert swung_up(plant, s, run)
        assert np.max(np.abs(run.x[:, 0])) <= TRACK + 1e-6
        assert np.max(np.abs(run.x[:, 0])) >= TRACK - 1e-4        # it rides the bound
    assert ctrl.stats["qp_failures"] == 0 and ctrl.stats["capped"] == 0
    wide = dict(s.__dict__, x_bounds=([-100.0, -np.inf, -np.inf, -np.inf], [100.0, np.inf, np.inf, np.inf]))
    free = simulate_mpc(plant, ctrl.__class__(plant, s.__class__(**wide)), _starts(3, 0)[0], 160)
    assert np.max(np.abs(free.x[:, 0])) > TRACK + 0.2


def test_recorded_qps_with_active_state_bounds_match_clarabel(cart):
    """The kernel's QPs where the track bound binds, written out and solved by Clarabel:
    the same cost to 1e-8 relative, and the kernel's solution meets the rows."""
    from tests.test_ipm import clarabel, objective, rows_at

    from idmpc.bench.cart import TRACK, _starts

    plant, s2, _ = cart
    # one QP per sample: the stored plan is the QP's solution (SQP steps may be shortened)
    s = s2.__class__(**dict(s2.__dict__, iterations=1))
    ctrl = KernelMPC_(plant, s)
    state = ctrl.initial_state(_starts(1, 1)[0])
    from idmpc.nmpc.discretize import rk4_function

    F = rk4_function(plant, s.Ts, 20)
    x = _starts(1, 1)[0]
    checked = 0
    for _ in range(120):
        u, state, rec = ctrl.step(state, x)
        p = ctrl.last_problem()
        G = rows_at(p, p["x"], p["u"])
        active = np.any(np.abs(np.abs(G[1:, -1]) - TRACK) < 1e-7)   # the position row
        if active and not rec.softened and s.iterations == 1:
            Jc, _, _, _, status = clarabel(p)
            assert status == "optimal"
            assert abs(objective(p, p["x"], p["u"]) - Jc) <= 1e-8 * (1 + abs(Jc))
            assert np.all(G[1:, -1] <= TRACK + 1e-8) and np.all(G[1:, -1] >= -TRACK - 1e-8)
            checked += 1
        x = np.asarray(F(x, u)).ravel()
    assert checked >= 5


def test_hard_bounds_no_input_can_meet_are_softened_and_said(cart):
    """At 0.45 m, 3 m/s towards the track's end the cart cannot stop in time (|F| ≤ 10):
    the first steps solve the soft version (records say softened), the run goes on and
    the excess is that of braking at full force."""
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, ctrl = cart
    run = simulate_mpc(plant, ctrl, [0.45, 3.0, 0.0, 0.0], 40, keep_records=True)
    assert run.records[0].softened and run.status == "completed"
    assert ctrl.stats["softened"] >= 1
    # independent truth: braking at full force (−10 N) from the same state, integrated
    # finely, goes furthest past the end by the least any input can; the soft step
    # brakes (nearly) that hard
    from idmpc.nmpc.discretize import rk4_function

    F = rk4_function(plant, s.Ts, 50)
    x, brake = np.array([0.45, 3.0, 0.0, 0.0]), 0.45
    while x[1] > 0:
        x = np.asarray(F(x, [-10.0])).ravel()
        brake = max(brake, x[0])
    assert brake > 0.8                       # (the bound is far out of reach)
    assert brake - 1e-3 <= np.max(run.x[:, 0]) <= brake + 0.02


# ------------------------------------------------ one problem: Q, R and P as matrices
def test_cost_matrices_are_the_residual_weights_squared_and_reach_every_engine(pendulum):
    """Q = diag(w_x²), R = diag(w_u²) and P = the DARE's matrix given explicitly run the
    same closed loop as the residual weights; a full Q (coupling two states) runs the
    same closed loop on the kernel and the OSQP engine, differs from the diagonal one,
    and the simulator's cost is the quadratic form in that Q."""
    from idmpc.nmpc import SLMPC, KernelMPC, NMPCSettings
    from idmpc.nmpc.problem import mpc_problem
    from idmpc.plants import get_plant
    from idmpc.sim.nonlinear import simulate_mpc

    plant = get_plant("reaction_wheel_pendulum")
    w, wu = np.array([10.0, 1.0, 0.0, 0.01]), np.array([0.1])
    base = dict(Ts=0.02, horizon=30, target=[np.pi, 0, 0, 0], wrap=(0,))
    s_res = NMPCSettings(state_weight=w, input_weight=wu, **base)
    P = mpc_problem(plant, s_res).P
    s_mat = NMPCSettings(Q=np.diag(w**2), R=np.diag(wu**2), terminal=P, **base)
    x0 = np.array([np.pi - 0.3, 0.0, 0.0, 0.0])
    r_res = simulate_mpc(plant, KernelMPC(plant, s_res), x0, 60)
    r_mat = simulate_mpc(plant, KernelMPC(plant, s_mat), x0, 60)
    assert np.array_equal(r_res.u, r_mat.u) and r_res.closed_loop_cost == r_mat.closed_loop_cost
    v = np.array([3.0, 0.0, 0.0, 0.3])     # couples the angle and the wheel speed (a θ–θ̇
    Q = np.diag(w**2) + np.outer(v, v)     # coupling would nearly telescope: Σ θθ̇ ≈ Δθ²/2Ts)
    s_full = NMPCSettings(Q=Q, R=[0.01], **base)
    r_k = simulate_mpc(plant, KernelMPC(plant, s_full), x0, 60)
    r_o = simulate_mpc(plant, SLMPC(plant, s_full), x0, 60)
    assert abs(r_k.closed_loop_cost / r_o.closed_loop_cost - 1) < 1e-4
    assert np.max(np.abs(r_k.u - r_o.u)) < 1e-3 * np.max(np.abs(r_o.u))   # (OSQP: eps 1e-5)
    assert np.max(np.abs(r_k.u - r_res.u)) > 0.5             # the coupling changes the loop
    e = r_k.x[:-1].copy()
    e[:, 0] = (e[:, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi
    J = float(np.sum(np.einsum("ki,ij,kj->k", e, Q, e)) + 0.01 * np.sum(r_k.u**2))
    assert r_k.closed_loop_cost == pytest.approx(J, rel=1e-12)


def test_cross_weight_gives_the_lqr_input_on_every_engine_and_enters_the_cost():
    """With the cross weight S, an unconstrained MPC whose terminal weight is the DARE's
    (with S) is the infinite-horizon LQR for any horizon: near the upright equilibrium
    u₀ = −K (x₀ − x_ref), K = (R + BᵀPB)⁻¹(BᵀPA + Sᵀ) from scipy's DARE (independent of
    idmpc's QP), up to the plant's curvature over the 1e-5 offset. The kernel and IPOPT
    meet it to 1e-5, and so does the OSQP engine's QP solved exactly (Clarabel; OSQP's
    own cold first solve is accurate to about 1e-3 here). The closed-loop cost is the quadratic form with 2 eᵀ S u, on both simulators."""
    from scipy.linalg import solve_discrete_are

    from idmpc.nmpc import SLMPC, IpoptMPC, KernelMPC, NMPCSettings
    from idmpc.nmpc.discretize import Linearizer
    from idmpc.nmpc.problem import mpc_problem
    from idmpc.plants import get_plant
    from idmpc.sim.nonlinear import simulate_mpc

    plant = get_plant("reaction_wheel_pendulum")
    Q, R = np.diag([100.0, 1.0, 1e-2, 1e-2]), np.array([[1.0]])   # (detectable: a DARE)
    S = np.array([[0.0], [0.0], [0.0], [0.09]])       # [[Q, S], [Sᵀ, R]] ⪰ 0 (wheel speed × u)
    tgt = np.array([np.pi, 0.0, 0.0, 0.0])
    base = dict(Ts=0.02, horizon=30, target=tgt, wrap=(0,), Q=Q, R=R, eps=1e-9)
    lin = Linearizer(plant, 0.02, method="rk4", substeps=2, horizon=1, jit=False)
    A, B, _ = lin(tgt[None, :], np.zeros((1, 1)))
    A, B = A[0], B[0]
    P = solve_discrete_are(A, B, Q, R, s=S)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)
    s = NMPCSettings(S=S, **base)
    np.testing.assert_allclose(mpc_problem(plant, s).P, P, rtol=1e-6)
    direction = np.array([1.0, -2.0, 0.5, 3.0])
    dx = 1e-5 * direction
    want = float(-(K @ dx)[0])
    kernel = KernelMPC(plant, s)
    for ctrl in (kernel, IpoptMPC(plant, s)):
        u, _, _ = ctrl.step(ctrl.initial_state(tgt + dx), tgt + dx)
        assert float(u[0]) == pytest.approx(want, rel=1e-5)
    osqp = SLMPC(plant, s)
    osqp.step(osqp.initial_state(tgt + dx), tgt + dx)
    Pv, q, Av, lo, hi, _ = osqp.last_qp
    Pm, Am = osqp.qp_matrices(Pv, Av)
    z = cp.Variable(Pm.shape[0])
    fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(Pm)) + q @ z),
               [Am[fin_lo] @ z >= lo[fin_lo], Am[fin_hi] @ z <= hi[fin_hi]]).solve(
        solver=cp.CLARABEL, tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-14)
    nx = (s.horizon + 1) * plant.n
    assert float(z.value[nx] * osqp.pat.scale[nx]) == pytest.approx(want, rel=1e-5)
    no_cross = NMPCSettings(**base)
    u_n, _, _ = KernelMPC(plant, no_cross).step(kernel.initial_state(tgt + dx), tgt + dx)
    assert abs(float(u_n[0]) - want) > 0.3 * abs(want)           # S changes the law
    # the cost of a closed loop: eᵀQe + 2eᵀSu + uᵀRu per sample, on both simulators
    x0 = tgt + np.array([-0.2, 0.0, 0.0, 0.0])
    run = simulate_mpc(plant, kernel, x0, 40)
    e = run.x[:-1] - tgt
    J = float(np.einsum("ki,ij,kj->", e, Q, e) + 2 * np.einsum("ki,ia,ka->", e, S, run.u)
               + np.einsum("ka,ab,kb->", run.u, R, run.u))
    assert run.closed_loop_cost == pytest.approx(J, rel=1e-12)
    fast = kernel.closed_loop(x0, 40)
    assert fast.closed_loop_cost == pytest.approx(run.closed_loop_cost, rel=1e-9)


def test_output_bounds_hold_on_every_engine():
    """A floor under the arm's tip (y ≥ −0.3 m; the free reach dips to −0.49): the QP
    engines hold it through the tip's linearization along the plan, IPOPT through the
    tip itself. Over the whole reach the kernel keeps the true tip above the floor to
    1e-6 and rides it; from the state where the floor becomes active, the kernel's and
    IPOPT's closed loops agree to 1e-6 in cost (the OSQP engine to 1e-3, its bound to
    its tolerance)."""
    from idmpc.nmpc import SLMPC, IpoptMPC, KernelMPC, NMPCSettings
    from idmpc.plants import get_plant
    from idmpc.sim.nonlinear import simulate_mpc

    plant = get_plant("two_link_arm")
    base = dict(Ts=0.1, horizon=30, state_weight=[1.0, 0.3, 1.0, 0.3], input_weight=[0.3, 0.3],
                target=[3.0, 0.0, 2.9, 0.0])
    x0 = np.array([0.0, 0.0, -2.9, 0.0])

    def tip_height(X):
        return np.array([float(plant.output(x, plant.parameters)[1]) for x in X])

    free = simulate_mpc(plant, KernelMPC(plant, NMPCSettings(**base)), x0, 90)
    assert tip_height(free.x).min() < -0.45
    s = NMPCSettings(output_bounds=([-np.inf, -0.3], [np.inf, np.inf]), state_bound_penalty="hard",
                     iterations=2, **base)
    kernel = KernelMPC(plant, s)
    assert kernel.solver == "ipm" and "output bounds" in kernel.engine_note
    run = simulate_mpc(plant, kernel, x0, 90)
    h = tip_height(run.x)
    assert h.min() >= -0.3 - 1e-6 and h.min() <= -0.3 + 1e-5      # held, and active
    assert not any(rec.softened for rec in run.records)
    start = run.x[62]                                               # the floor becomes active
    runs = {C.__name__: simulate_mpc(plant, C(plant, s), start, 18) for C in (KernelMPC, IpoptMPC, SLMPC)}
    k, i, o = runs["KernelMPC"], runs["IpoptMPC"], runs["SLMPC"]
    assert tip_height(k.x).min() <= -0.3 + 1e-5
    assert tip_height(i.x).min() >= -0.3 - 1e-6 and tip_height(o.x).min() >= -0.3 - 1e-4
    assert k.closed_loop_cost == pytest.approx(i.closed_loop_cost, rel=1e-6)
    assert o.closed_loop_cost == pytest.approx(k.closed_loop_cost, rel=1e-3)


def test_a_cross_weight_that_makes_the_cost_nonconvex_is_refused():
    from idmpc.errors import InputError
    from idmpc.nmpc import NMPCSettings
    from idmpc.nmpc.problem import mpc_problem
    from idmpc.plants import get_plant

    kw = dict(Ts=0.02, horizon=10, Q=np.eye(4), R=[0.1], target=[0, 0, 0, 0])
    with pytest.raises(InputError, match="positive semidefinite") as info:
        mpc_problem(get_plant("reaction_wheel_pendulum"), NMPCSettings(S=[[1.0], [0], [0], [0]], **kw))
    assert info.value.field == "S"
    with pytest.raises(InputError, match=r"\(4, 1\)") as info:
        mpc_problem(get_plant("reaction_wheel_pendulum"), NMPCSettings(S=np.zeros((1, 4)), **kw))
    assert info.value.field == "S"


@pytest.mark.parametrize("change, field, match", [
    (dict(Q=[[1.0, 2.0], [0.0, 1.0]]), "Q", "symmetric"),
    (dict(Q=[[1.0, 2.0], [2.0, 1.0]]), "Q", "positive semidefinite"),
    (dict(Q=np.eye(3)), "Q", r"\(4, 4\)"),
    (dict(Q=np.eye(4), state_weight=[1, 1, 1, 1]), "Q", "not both"),
    (dict(state_weight=None), "Q", "neither"),
    (dict(terminal=np.eye(2)), "terminal", r"\(4, 4\)"),
    (dict(terminal=[1.0, 1.0, 1.0, 1.0]), "terminal", "matrix"),
    (dict(R=[-1.0]), "R", "≥ 0"),
])
def test_bad_cost_matrices_name_the_field(change, field, match):
    from idmpc.errors import InputError
    from idmpc.nmpc import NMPCSettings
    from idmpc.nmpc.problem import mpc_problem
    from idmpc.plants import get_plant

    kw = dict(Ts=0.02, horizon=10, state_weight=[1.0, 1.0, 1.0, 1.0], input_weight=[0.1], target=[0, 0, 0, 0])
    if "R" in change:
        kw.pop("input_weight")
    if "Q" in change and "state_weight" not in change:
        kw.pop("state_weight")
    kw.update(change)
    if kw.get("state_weight") is None:
        kw.pop("state_weight", None)
    with pytest.raises(InputError, match=match) as info:
        mpc_problem(get_plant("reaction_wheel_pendulum"), NMPCSettings(**kw))
    assert info.value.field == field


def test_mixed_constraints_and_terminal_bounds_on_every_engine(cart):
    """lower ≤ C x + D u ≤ upper on the cart (|F + 5 ṗ| ≤ 8 N, hard) and terminal bounds:
    the kernel keeps the row to 1e-6 at every sample with the row active; its QPs with
    the row active equal Clarabel's cost to 1e-8; IPOPT on the same problem keeps it too
    and reaches the same closed-loop cost within 1 %."""
    from tests.test_ipm import clarabel, objective, rows_at

    from idmpc.bench.cart import TRACK, _starts, cart_settings, swung_up
    from idmpc.nmpc.ipopt import IpoptMPC
    from idmpc.sim.nonlinear import simulate_mpc

    plant, _, _ = cart
    s = cart_settings(constraints=(np.array([[0.0, 5.0, 0.0, 0.0]]), np.array([[1.0]]), [-8.0], [8.0]),
                      terminal_bounds=([-TRACK, -1.0, -np.inf, -np.inf], [TRACK, 1.0, np.inf, np.inf]))
    ker = KernelMPC_(plant, s)
    assert ker.solver == "ipm" and "linear constraints" in ker.engine_note
    x0 = _starts(1, 0)[0]
    r = simulate_mpc(plant, ker, x0, 160)
    mixed = r.u[:, 0] + 5.0 * r.x[:-1, 1]
    assert swung_up(plant, s, r) and np.max(np.abs(mixed)) <= 8.0 + 1e-6
    assert np.max(np.abs(mixed)) >= 8.0 - 1e-6                       # active
    assert np.max(np.abs(r.x[:, 0])) <= TRACK + 1e-6
    # the recorded QPs of one-QP samples (with SQP iterations the stored plan may be the
    # trust region's shortened step, not the QP's solution)
    one = KernelMPC_(plant, s.__class__(**dict(s.__dict__, iterations=1)))
    state, x, checked = one.initial_state(x0), x0.copy(), 0
    from idmpc.nmpc.discretize import rk4_function

    F = rk4_function(plant, s.Ts, 20)
    for _ in range(60):
        u, state, rec = one.step(state, x)
        p = one.last_problem()
        G = rows_at(p, p["x"], p["u"])
        if np.any(np.abs(np.abs(G[:-1, 2]) - 8.0) < 1e-7) and not rec.softened:   # the mixed row
            Jc, _, _, _, status = clarabel(p)
            assert status == "optimal"
            assert abs(objective(p, p["x"], p["u"]) - Jc) <= 1e-8 * (1 + abs(Jc))
            checked += 1
        x = np.asarray(F(x, u)).ravel()
    assert checked >= 3
    # IPOPT over the first 2 s (the swing-up's pumping, where the row binds): ~70 ms a step
    ri = simulate_mpc(plant, IpoptMPC(plant, s), x0, 40)
    rk = simulate_mpc(plant, ker, x0, 40)
    assert np.max(np.abs(ri.u[:, 0] + 5.0 * ri.x[:-1, 1])) <= 8.0 + 1e-6
    assert np.max(np.abs(rk.u[:, 0] + 5.0 * rk.x[:-1, 1])) >= 8.0 - 1e-6
    assert abs(ri.closed_loop_cost / rk.closed_loop_cost - 1) < 0.01


def KernelMPC_(plant, s):
    from idmpc.nmpc.kernel import KernelMPC

    return KernelMPC(plant, s)


# ------------------------------------------------------------- the compiled closed loop
def test_compiled_closed_loop_is_simulate_mpc(pendulum, cart):
    """KernelMPC.closed_loop (step, plant integration and cost in one compiled call) runs
    the trajectory of simulate_mpc — on the active set (pendulum, with a true plant of
    other parameters) and on the interior point (the cart on its track) — to rounding."""
    from idmpc.bench.cart import _starts
    from idmpc.sim.nonlinear import simulate_mpc

    load, ctrl = pendulum
    sc = load("pendulum-balance")
    plant, ker = ctrl(sc, "slmpc", "kernel")
    x0 = np.asarray(sc.task.x0, float)
    truth = plant.with_parameters(m=plant.parameters["m"] * 1.1)
    a = ker.closed_loop(x0, 150, true_plant=truth)
    b = simulate_mpc(plant, ker, x0, 150, true_plant=truth)
    assert a.status == "completed" and a.x.shape == b.x.shape
    assert np.max(np.abs(a.x - b.x)) <= 1e-9 and np.max(np.abs(a.u - b.u)) <= 1e-9
    assert a.closed_loop_cost == pytest.approx(b.closed_loop_cost, rel=1e-10)
    cplant, _, cker = cart
    x0 = _starts(1, 2)[0]
    a = cker.closed_loop(x0, 120)
    b = simulate_mpc(cplant, cker, x0, 120)
    assert np.max(np.abs(a.x - b.x)) <= 1e-7 and a.closed_loop_cost == pytest.approx(b.closed_loop_cost, rel=1e-8)
    with pytest.raises(InputError_, match="true plant"):
        cker.closed_loop(x0, 5, true_plant=plant)


from idmpc.errors import InputError as InputError_  # noqa: E402
