"""The Riccati interior point for LQ problems with state and mixed constraints.

Independent truth: Clarabel (through cvxpy) on the same problem written stage by stage
with explicit slack variables; the KKT conditions assembled here from the problem data
and multipliers recovered by Clarabel's own solution; and the exact-penalty property
(the soft problem's solution is the hard one when ρ1 exceeds the multipliers).
"""

from __future__ import annotations

import ast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.test_kernel import random_lq

from conftest import reference_solve
from idmpc.qp.ipm import ipm_workspace, solve_lq_ipm
from idmpc.qp.riccati import LQ_CAPPED, LQ_INFEASIBLE, LQ_SOLVED, lq_cost, lq_workspace


def constrained_lq(rng, T, n, m, rate, *, n_state=1, n_mixed=1, soft=False, terminal=False):
    """A random LTV LQ problem with input (and rate) rows, state rows on stages 1…T and
    mixed rows c x + d u ≤ e, built around a feasible trajectory so that it is feasible
    and (the rows placed just outside that trajectory) some rows bind at the optimum."""
    p = random_lq(rng, T, n, m, rate)
    nx = p["B"].shape[1]
    nc = m * (2 if rate else 1) + n_state + n_mixed + (n if terminal else 0)
    Gx, Gu = np.zeros((T + 1, nc, nx)), np.zeros((T + 1, nc, m))
    lg, ug = np.full((T + 1, nc), -np.inf), np.full((T + 1, nc), np.inf)
    sf = np.zeros((T + 1, nc), np.int64)
    uf = np.zeros((T, m))
    prev = p["x0"][n:] if rate else np.zeros(m)
    for k in range(T):
        # (a box that the rate bound from the previous input cannot reach is widened to
        # meet it: the problem must be feasible by construction)
        p["lo"][k] = np.minimum(p["lo"][k], prev + p["dhi"] - 0.05)
        p["hi"][k] = np.maximum(p["hi"][k], prev + p["dlo"] + 0.05)
        a = np.maximum(p["lo"][k], prev + p["dlo"])
        b = np.minimum(p["hi"][k], prev + p["dhi"])
        uf[k] = a + rng.uniform(0.3, 0.7, size=m) * (b - a)
        prev = uf[k]
    xf = np.zeros((T + 1, nx))
    xf[0] = p["x0"]
    for k in range(T):
        xf[k + 1] = p["A"][k] @ xf[k] + p["B"][k] @ uf[k] + p["c"][k]
    r = 0
    for j in range(m):
        Gu[:T, r, j] = 1.0
        lg[:T, r], ug[:T, r] = p["lo"][:, j], p["hi"][:, j]
        r += 1
    if rate:
        for j in range(m):
            Gu[:T, r, j], Gx[:T, r, n + j] = 1.0, -1.0
            lg[:T, r], ug[:T, r] = p["dlo"][j], p["dhi"][j]
            r += 1
    for i in range(n_state):
        Gx[1:, r, i % n] = 1.0
        lg[1:, r], ug[1:, r] = xf[1:, i % n].min() - 0.05, xf[1:, i % n].max() + 0.05
        sf[1:, r] = int(soft)
        r += 1
    for _ in range(n_mixed):
        cx, du = rng.normal(size=n), rng.normal(size=m)
        Gx[:T, r, :n], Gu[:T, r] = cx, du
        ug[:T, r] = xf[:T, :n] @ cx + uf @ du + 0.05
        r += 1
    if terminal:
        for i in range(n):
            Gx[T, r, i] = 1.0
            lg[T, r], ug[T, r] = xf[T, i] - 0.02, xf[T, i] + 0.02
            r += 1
    p.update(Gx=Gx, Gu=Gu, lg=lg, ug=ug, soft=sf, rho1=np.full((T + 1, nc), 50.0),
             rho2=np.full((T + 1, nc), 1.0))
    return p


def ipm(p, u0=None, max_iter=60, tol=1e-9):
    T, nx, m = p["B"].shape
    nc = p["lg"].shape[1]
    u = np.zeros((T, m)) if u0 is None else u0.copy()
    x = np.zeros((T + 1, nx))
    iw = ipm_workspace(T, nx, m, nc)
    status, it = solve_lq_ipm(p["x0"], p["A"], p["B"], p["c"], p["Q"], p["M"], p["R"], p["q"], p["r"],
                              p["Gx"], p["Gu"], p["lg"], p["ug"], p["soft"], p["rho1"], p["rho2"], x, u,
                              lq_workspace(T, nx, m), iw, max_iter, tol)
    return status, it, x, u, iw


def rows_at(p, x, u):
    T = u.shape[0]
    return np.array([p["Gx"][k] @ x[k] + (p["Gu"][k] @ u[k] if k < T else 0.0) for k in range(T + 1)])


def objective(p, x, u):
    """The LQ cost plus the soft rows' penalty at (x, u)."""
    J = lq_cost(x, u, p["Q"], p["M"], p["R"], p["q"], p["r"])
    G = rows_at(p, x, u)
    viol = np.maximum(np.maximum(p["lg"] - G, 0.0), np.maximum(G - p["ug"], 0.0))
    viol = np.where(np.isfinite(viol), viol, 0.0) * (p["soft"] != 0)
    return J + float(np.sum(p["rho1"] * viol + p["rho2"] * viol**2))


def clarabel(p):
    """(cost, x, u, multipliers of the rows (T+1, nc), status) from Clarabel."""
    import cvxpy as cp

    A, B = p["A"], p["B"]
    T, nx, m = B.shape
    nc = p["lg"].shape[1]
    X, U = cp.Variable((T + 1, nx)), cp.Variable((T, m))
    cons = [X[0] == p["x0"]]
    cons += [X[k + 1] == A[k] @ X[k] + B[k] @ U[k] + p["c"][k] for k in range(T)]
    J = 0
    rows = []       # (k, i, side, constraint)
    for k in range(T + 1):
        if k < T:
            H = np.block([[p["Q"][k], p["M"][k]], [p["M"][k].T, p["R"][k]]])
            z, g = cp.hstack([X[k], U[k]]), np.concatenate([p["q"][k], p["r"][k]])
        else:
            H, z, g = p["Q"][k], X[k], p["q"][k]
        J += 0.5 * cp.quad_form(z, cp.psd_wrap(0.5 * (H + H.T))) + g @ z
        Gz = p["Gx"][k] @ X[k] + (p["Gu"][k] @ U[k] if k < T else 0)
        for i in range(nc):
            for side, b in ((0, p["lg"][k, i]), (1, p["ug"][k, i])):
                if not np.isfinite(b):
                    continue
                gi = (b - Gz[i]) if side == 0 else (Gz[i] - b)
                if p["soft"][k, i]:
                    s = cp.Variable(nonneg=True)
                    c = gi <= s
                    J += p["rho1"][k, i] * s + p["rho2"][k, i] * cp.square(s)
                else:
                    c = gi <= 0
                cons.append(c)
                rows.append((k, i, side, c))
    prob = cp.Problem(cp.Minimize(J), cons)
    reference_solve(prob)
    lam = np.zeros((2, T + 1, nc))
    if prob.status == "optimal":
        for k, i, side, c in rows:
            lam[side, k, i] = float(c.dual_value)
    return prob.value, X.value, U.value, lam, prob.status


def kkt(p, x, u, lam):
    """Stationarity (reduced by the adjoint of the dynamics), primal feasibility of the hard
    rows, sign and complementarity at (x, u) with row multipliers lam (lower, upper)."""
    A, B = p["A"], p["B"]
    T, _nx, _m = B.shape
    G = rows_at(p, x, u)
    y = lam[1] - lam[0]
    pi = p["Q"][T] @ x[T] + p["q"][T] + p["Gx"][T].T @ y[T]
    stat = 0.0
    for k in range(T - 1, -1, -1):
        gu = p["R"][k] @ u[k] + p["M"][k].T @ x[k] + p["r"][k] + p["Gu"][k].T @ y[k] + B[k].T @ pi
        stat = max(stat, float(np.max(np.abs(gu))))
        pi = p["Q"][k] @ x[k] + p["M"][k] @ u[k] + p["q"][k] + p["Gx"][k].T @ y[k] + A[k].T @ pi
    hard = p["soft"] == 0
    lo_gap = np.where(np.isfinite(p["lg"]), G - p["lg"], np.inf)
    hi_gap = np.where(np.isfinite(p["ug"]), p["ug"] - G, np.inf)
    primal = float(np.max(np.maximum(-np.where(hard, np.minimum(lo_gap, hi_gap), np.inf), 0.0)))
    lo_c = np.where(hard & np.isfinite(lo_gap), lam[0] * np.where(np.isfinite(lo_gap), lo_gap, 0.0), 0.0)
    hi_c = np.where(hard & np.isfinite(hi_gap), lam[1] * np.where(np.isfinite(hi_gap), hi_gap, 0.0), 0.0)
    comp = float(np.max(np.abs(lo_c) + np.abs(hi_c)))
    return {"stationarity": stat, "primal": primal, "sign": float(max(0.0, -lam.min())),
            "complementarity": comp}


@pytest.mark.parametrize("seed, T, n, m, rate, soft, terminal", [
    (0, 25, 3, 2, False, False, False), (1, 15, 3, 2, True, False, True), (2, 40, 4, 1, True, False, False),
    (3, 24, 1, 1, True, True, False), (4, 22, 4, 2, False, True, True), (5, 30, 2, 1, True, False, True)])
def test_matches_clarabel_and_satisfies_kkt(seed, T, n, m, rate, soft, terminal):
    """State, mixed, rate and terminal rows, hard or soft: the cost equals Clarabel's to
    1e-8 relative, and the solution with the interior point's own multipliers satisfies
    the KKT conditions (stationarity through the dynamics' adjoint, feasibility,
    complementarity) to 1e-6."""
    rng = np.random.default_rng(seed)
    p = constrained_lq(rng, T, n, m, rate, n_state=2, n_mixed=1, soft=soft, terminal=terminal)
    status, it, x, u, iw = ipm(p)
    Jc, xc, uc, lam_c, cst = clarabel(p)
    assert cst == "optimal"
    assert status == LQ_SOLVED and it <= 30
    assert abs(objective(p, x, u) - Jc) <= 1e-8 * (1 + abs(Jc))
    lam = iw[12]
    res = kkt(p, x, u, lam)
    assert all(v <= 1e-6 for v in res.values()), res
    # some rows beyond the input boxes bind: the test exercises the state/mixed rows
    G = rows_at(p, x, u)
    n_box = m * (2 if rate else 1)
    near = np.minimum(np.abs(G - p["lg"]), np.abs(p["ug"] - G))[:, n_box:]
    assert np.any(near < 1e-6)
    # the multipliers are Clarabel's (unique here up to degeneracy: compared in the cost
    # gradient they produce, i.e. through the KKT residual at Clarabel's point)
    assert kkt(p, xc, uc, lam_c)["stationarity"] <= 1e-5


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), T=st.integers(2, 30), n=st.integers(1, 4), m=st.integers(1, 2),
       rate=st.booleans(), soft=st.booleans())
def test_random_ltv_problems_reach_clarabels_cost(seed, T, n, m, rate, soft):
    """Property: on random feasible LTV problems with state and mixed rows the interior
    point solves (SOLVED, or CAPPED within 1e-6 of optimal), its iterate satisfies the
    hard rows to 1e-7 and its cost is Clarabel's to 1e-7 relative."""
    rng = np.random.default_rng(seed)
    p = constrained_lq(rng, T, n, m, rate, n_state=1, n_mixed=1, soft=soft)
    status, _it, x, u, _ = ipm(p)
    Jc, _, _, _, cst = clarabel(p)
    assert cst == "optimal"
    assert status in (LQ_SOLVED, LQ_CAPPED)
    G = rows_at(p, x, u)
    hard = p["soft"] == 0
    assert np.all(np.where(hard, G - p["lg"], 0.0) >= -1e-7)
    assert np.all(np.where(hard, p["ug"] - G, 0.0) >= -1e-7)
    assert abs(objective(p, x, u) - Jc) <= 1e-7 * (1 + abs(Jc))


def test_the_exact_penalty_gives_the_hard_solution():
    """Soft rows with ρ1 above the hard problem's largest multiplier: the same solution
    (no violation); with ρ1 below it the soft solution violates the binding rows."""
    rng = np.random.default_rng(7)
    p = constrained_lq(rng, 20, 3, 1, True, n_state=2, n_mixed=0)
    st_h, _, xh, uh, iw = ipm(p)
    assert st_h == LQ_SOLVED
    lam_max = float(iw[12].max())
    assert lam_max > 1e-3          # a state row binds
    soft = dict(p, soft=np.where(np.any(p["Gx"] != 0, axis=2) & (np.sum(p["Gu"] != 0, axis=2) == 0), 1, 0))
    st_s, _, xs, us, _ = ipm(dict(soft, rho1=np.full_like(p["rho1"], 2 * lam_max)))
    assert st_s == LQ_SOLVED
    assert np.max(np.abs(us - uh)) <= 1e-6 and np.max(np.abs(xs - xh)) <= 1e-6
    st_w, _, xw, uw, _ = ipm(dict(soft, rho1=np.full_like(p["rho1"], 0.1 * lam_max), rho2=np.zeros_like(p["rho2"])))
    assert st_w == LQ_SOLVED
    G = rows_at(p, xw, uw)
    assert np.max(np.maximum(p["lg"] - G, G - p["ug"])) > 1e-4


def test_hard_rows_that_admit_no_point_are_reported_infeasible():
    """x_1 is fixed by x_0 and u_0 only; a bound on x_1 no input reaches: INFEASIBLE,
    quickly (the multipliers' growth, not the iteration cap)."""
    rng = np.random.default_rng(3)
    p = constrained_lq(rng, 10, 2, 1, False, n_state=1, n_mixed=0)
    # the reachable x_1[0] over u_0 ∈ [lo, hi]: put the row's interval beyond it
    A, B, c, x0 = p["A"][0], p["B"][0], p["c"][0], p["x0"]
    reach = [A[0] @ x0 + B[0, 0] * v + c[0] for v in (p["lo"][0, 0], p["hi"][0, 0])]
    r = 1   # the state row (after the input row)
    p["lg"][1, r], p["ug"][1, r] = max(reach) + 1.0, max(reach) + 2.0
    status, it, *_ = ipm(p)
    assert status == LQ_INFEASIBLE and it < 60


def test_render_fills_every_placeholder_and_compiles():
    """The step template rendered for every entry is valid Python, names its entry and
    calls the solver and linearization of its variant; an unknown variant is refused."""
    from idmpc.nmpc.render import ENTRIES, render_step

    for entry, disc, solver in ENTRIES:
        src = render_step(entry, disc, solver, "    pass\n")
        assert "$" not in src
        compile(src, entry, "exec")
        assert f"def {entry}(" in src
        assert ("solve_lq_ipm(" in src) == (solver == "ipm")
        assert ("solve_lq_penalized(" in src) == (solver == "active_set")
        assert ("lin_zoh(" in src) == (disc == "zoh")
    with pytest.raises(KeyError):
        render_step("x", "euler", "ipm", "")


def _free_globals(tree) -> set[str]:
    """Names the module's functions read that no statement of the function binds."""
    import builtins

    free = set()
    for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
        bound = {a.arg for a in fn.args.args + fn.args.kwonlyargs}
        for node in ast.walk(fn):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                bound.add(node.id)
        free |= {node.id for node in ast.walk(fn) if isinstance(node, ast.Name)
                 and isinstance(node.ctx, ast.Load) and node.id not in bound}
    return {n for n in free if not hasattr(builtins, n)}


def test_generated_module_defines_every_name_its_functions_read():
    """The kernel assembled from the modules' KERNEL tuples (no file cut by position) is
    complete: with a plant's generated header, every global a function reads is defined
    at module level, once."""
    from idmpc.nmpc.codegen import plant_module_source
    from idmpc.nmpc.kernel_cache import _kernel_source
    from idmpc.plants import reaction_wheel_pendulum

    plant = reaction_wheel_pendulum()
    extra = _kernel_source(plant.n, plant.m)
    src, _ = plant_module_source(plant, 4, extra)
    tree = ast.parse(src + extra)
    defined = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            defined.append(node.name)
        elif isinstance(node, ast.Assign):
            defined += [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            defined += [(a.asname or a.name).split(".")[0] for a in node.names]
    assert _free_globals(tree) <= set(defined), _free_globals(tree) - set(defined)
    functions = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert len(functions) == len(set(functions))
    # nothing of the stand-ins that make the helper modules importable on their own
    assert "NotImplementedError" not in src + extra


def test_kernel_parts_refuse_what_they_cannot_write():
    """A KERNEL name that is neither a function nor a literal constant, and a name two
    parts define, are refused by name."""
    import types

    from idmpc.nmpc import render

    odd = types.ModuleType("odd")
    odd.KERNEL = ("table",)
    odd.table = {1: object()}
    with pytest.raises(TypeError, match="'table'"):
        render.kernel_part(odd)
    twice = types.ModuleType("twice")
    twice.KERNEL = ("solve_lq",)
    twice.solve_lq = len
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(render, "KERNEL_MODULES", (*render.KERNEL_MODULES, twice))
        with pytest.raises(ValueError, match="'solve_lq' is defined by idmpc.qp.active_set"):
            render.kernel_source(4, 1, {})
