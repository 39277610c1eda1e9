"""Linear MPC and P control: closed forms, KKT, an independent cvxpy formulation."""

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import idmpc
from idmpc.control import MPCSettings, PController
from idmpc.qp import kkt_residuals
from idmpc.sim import simulate_closed_loop

SQUARE = np.where((np.arange(100) // 10) % 2 == 0, 1.0, -1.0)

MODELS = {
    "fir": idmpc.fir([1.0, 0.5]),
    "fir-delay": idmpc.fir([0.4, 0.3, 0.2], nk=2),
    "arx": idmpc.arx([-0.7], [1.0, 0.5]),
    "arx2": idmpc.arx([-1.2, 0.5], [0.3, 0.2], nk=2),
    "oe": idmpc.output_error([1.0, 0.5], [-0.7]),
    "dcmotor": idmpc.dc_motor(),
}


def _full(P):
    P = sp.csc_matrix(P)
    return (P + P.T - sp.diags(P.diagonal())).tocsc()


@pytest.mark.parametrize("name", MODELS)
def test_unconstrained_mpc_equals_kkt_solution_of_sparse_qp(name):
    """Closed-form feedback (condensed) vs the sparse QP's KKT system: 1e-9."""
    model = MODELS[name]
    ctrl = MPCSettings(horizon=8, input_weight=0.05, rate_weight=0.1).design(model)
    assert ctrl.path == "feedback"
    rng = np.random.default_rng(1)
    n, T = ctrl.pm.n_states, 8
    qp = ctrl._osqp.qp_for(False)
    P = _full(qp.solver.P).toarray()
    A = qp.solver.A.toarray()
    nz = ctrl.sparse_qp().u.stop  # states and inputs (no output bounds: no slacks)
    for _ in range(5):
        s0, d, u_prev = rng.standard_normal(n), rng.standard_normal(), rng.standard_normal()
        R = rng.standard_normal(T)
        q, l, u = ctrl.qp_data(s0, d, R, u_prev)
        eq = np.nonzero(l == u)[0]
        eq = eq[np.all(A[eq][:, nz:] == 0, axis=1)]
        Aeq = A[eq][:, :nz]
        K = np.block([[P[:nz, :nz], Aeq.T], [Aeq, np.zeros((eq.size, eq.size))]])
        sol = np.linalg.solve(K, np.concatenate([-q[:nz], l[eq]]))
        plan_kkt = sol[ctrl.sparse_qp().u]
        u0 = ctrl.k_s @ s0 + ctrl.k_d * d + ctrl.k_r @ R + ctrl.k_u * u_prev
        scale = max(1.0, np.max(np.abs(plan_kkt)))
        assert abs(u0 - plan_kkt[0]) <= 1e-9 * scale
    # and the MPC written independently of idmpc's problem object and stage form
    sets = ctrl.settings
    ref = _cvxpy_mpc(ctrl.pm, T, sets, s0, d, R, u_prev)
    assert abs(u0 - ref[0]) <= 1e-7 * max(1.0, np.max(np.abs(ref)))


@pytest.mark.parametrize("engine, path", [("osqp", "steps"), ("kernel", "kernel")])
@pytest.mark.parametrize("name", MODELS)
def test_linear_closed_loop_equals_step_loop_with_inactive_bounds(name, engine, path):
    model = MODELS[name]
    r = SQUARE if name != "dcmotor" else np.repeat([1.0, -1.0, 1.0], 80)
    v = 0.05 * np.random.default_rng(2).standard_normal(r.size)
    free = simulate_closed_loop(model, MPCSettings(horizon=10).design(model), r, v)
    boxed = simulate_closed_loop(model, MPCSettings(horizon=10, u_bounds=(-1e3, 1e3),
                                                    engine=engine).design(model), r, v)
    assert free.path == "linear" and boxed.path == path
    assert free.stable and boxed.stable
    np.testing.assert_allclose(boxed.y, free.y, atol=1e-6 * np.max(np.abs(free.y)))


@pytest.mark.parametrize("name", ["fir", "arx"])
def test_compiled_closed_loop_equals_the_step_loop_with_active_bounds(name):
    """The one-call compiled loop and the Python step loop (same kernel QP each sample)."""
    model = MODELS[name]
    sets = MPCSettings(horizon=10, u_bounds=(-1.2, 1.2), du_bounds=(-0.8, 0.8), engine="kernel")
    v = 0.05 * np.random.default_rng(3).standard_normal(SQUARE.size)
    ctrl = sets.design(model)
    r = 3.0 * SQUARE     # large steps: the input saturates and its rate is limited
    fast = simulate_closed_loop(model, ctrl, r, v)
    assert fast.path == "kernel"
    slow_ctrl = sets.design(model)
    slow_ctrl.run_compiled = lambda *a: None      # force the step loop
    slow = simulate_closed_loop(model, slow_ctrl, r, v)
    assert slow.path == "steps"
    assert np.max(np.abs(fast.u)) == pytest.approx(1.2)     # the bounds are active
    assert np.max(np.abs(np.diff(fast.u))) == pytest.approx(0.8)
    np.testing.assert_allclose(fast.u, slow.u, atol=1e-10)
    np.testing.assert_allclose(fast.y, slow.y, atol=1e-10)


@pytest.mark.parametrize("name", ["fir", "arx", "arx2", "oe"])
def test_mpc_is_offset_free_under_constant_disturbance_and_mismatch(name):
    true = MODELS[name]
    wrong = true.with_theta(true.theta * 1.1)
    r = np.full(300, 0.7)
    # offset-free needs the rate weight, not a weight on u itself (which trades offset for effort)
    sets = MPCSettings(horizon=10, input_weight=0.0, rate_weight=0.05)
    res = simulate_closed_loop(true, sets.design(wrong), r, np.full(300, 0.3))
    assert abs(res.y[-1] - 0.7) < 1e-8


@pytest.mark.parametrize("kind", ["output", "input"])
@pytest.mark.parametrize("weight", [0.01, 0.3, 3.0])
@pytest.mark.parametrize("name", ["fir", "arx", "arx2", "oe"])
def test_steady_state_input_target_is_offset_free_for_any_input_weight(name, weight, kind):
    """A constant output disturbance, or a constant input disturbance (its output effect,
    the true plant's step response, as v), and 5 % model error: with the steady-state
    input target the tracking error at the end is below 1e-6 for any input weight; the
    thesis's λ_u u² leaves the offset the target removes."""
    from scipy.signal import lfilter

    true = MODELS[name]
    wrong = true.with_theta(true.theta * 1.05)
    N = 400
    r = np.full(N, 0.7)
    if kind == "output":
        v = np.full(N, 0.3)
    else:                                   # y = G (u + w): v = G w for a constant w = 0.2
        b, a = true.transfer_functions()[0]
        v = lfilter(b, a, np.full(N, 0.2))
    fixed = simulate_closed_loop(true, MPCSettings(horizon=10, input_weight=weight,
                                                   input_target="steady_state").design(wrong), r, v)
    assert fixed.stable and abs(fixed.y[-1] - 0.7) < 1e-6
    thesis = simulate_closed_loop(true, MPCSettings(horizon=10, input_weight=weight).design(wrong), r, v)
    assert abs(thesis.y[-1] - 0.7) > 1e-5


@pytest.mark.parametrize("kw", [{"u_bounds": (-5.0, 5.0)}, {"u_bounds": (-5.0, 5.0), "engine": "osqp"},
                                {"y_bounds": (-5.0, 5.0)}, {"du_bounds": (-1.0, 1.0), "rate_weight": 0.1}])
def test_steady_state_input_target_on_every_qp_path(kw):
    """The kernel (active set and interior point) and OSQP paths: the same offset-free loop
    as the feedback law where no bound is active."""
    true = MODELS["arx"]
    wrong = true.with_theta(true.theta * 1.05)
    r, v = np.full(300, 0.7), np.full(300, 0.3)
    free = simulate_closed_loop(true, MPCSettings(horizon=10, input_target="steady_state",
                                                  rate_weight=kw.get("rate_weight", 0.0)).design(wrong), r, v)
    bounded = simulate_closed_loop(true, MPCSettings(horizon=10, input_target="steady_state", **kw).design(wrong),
                                   r, v)
    assert abs(bounded.y[-1] - 0.7) < 1e-6
    np.testing.assert_allclose(bounded.y, free.y, atol=1e-6)


def test_steady_state_input_target_needs_a_dc_gain():
    from idmpc.errors import InputError

    with pytest.raises(InputError, match="G\\(1\\) is not zero") as info:
        MPCSettings(horizon=5, input_target="steady_state").design(idmpc.fir([1.0, -1.0]))
    assert info.value.field == "input_target"
    with pytest.raises(InputError, match="input_target must be"):
        MPCSettings(input_target="ss")


def test_p_control_stationary_value():
    b = np.array([0.5, 0.3, 0.2])
    res = simulate_closed_loop(idmpc.fir(b), PController(2.0), np.ones(200))
    S = b.sum()
    assert res.y[-1] == pytest.approx(2 * S / (1 + 2 * S), rel=1e-12)


def _cvxpy_mpc(pm, T, sets, s0, d, R, u_prev):
    """The MPC of theory §8 written independently of idmpc's QP assembly."""
    n = pm.n_states
    s = cp.Variable((T + 1, n))
    u = cp.Variable(T)
    eps = cp.Variable(T, nonneg=True)
    y = s[1:] @ pm.C + d
    du = cp.hstack([u[0] - u_prev, u[1:] - u[:-1]])
    obj = (cp.sum_squares(y - R) + sets.input_weight * cp.sum_squares(u)
           + sets.rate_weight * cp.sum_squares(du) + sets.soft_penalty * (cp.sum_squares(eps) + cp.sum(eps)))
    cons = [s[0] == s0]
    cons += [s[j + 1] == pm.A @ s[j] + pm.B * u[j] for j in range(T)]
    if sets.u_bounds:
        cons += [u >= sets.u_bounds[0], u <= sets.u_bounds[1]]
    if sets.du_bounds:
        cons += [du >= sets.du_bounds[0], du <= sets.du_bounds[1]]
    if sets.y_bounds:
        cons += [y + eps >= sets.y_bounds[0], y - eps <= sets.y_bounds[1]]
    prob = cp.Problem(cp.Minimize(obj), cons)
    # tolerances at 1e-13: the inputs of an interior-point solution are accurate to about
    # √(gap / curvature), and the kernel's exact active-set solutions are compared at 1e-7
    # (a gap of 1e-11 left Clarabel's u₀ 2.8e-7 off, with a cost 5.7e-11 above the kernel's)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-13, tol_gap_rel=1e-13, tol_feas=1e-13, max_iter=500)
    if prob.status == cp.OPTIMAL_INACCURATE:   # 1e-13 is past what some instances reach
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11, max_iter=500)
    assert prob.status == cp.OPTIMAL
    return u.value


@settings(max_examples=30, deadline=None)
@given(
    b=st.lists(st.floats(0.1, 1.5), min_size=1, max_size=4),
    umax=st.floats(0.3, 2.0), dumax=st.floats(0.1, 1.0), ymax=st.floats(0.5, 2.0),
    seed=st.integers(0, 10_000), rate=st.floats(0.0, 0.5), arx=st.booleans(),
)
def test_constrained_mpc_qp_matches_cvxpy_and_satisfies_kkt(b, umax, dumax, ymax, seed, rate, arx):
    model = idmpc.arx([-0.6], b) if arx else idmpc.fir(b)
    sets = MPCSettings(horizon=8, input_weight=0.01, rate_weight=rate, u_bounds=(-umax, umax),
                       du_bounds=(-dumax, dumax), y_bounds=(-ymax, ymax), soft_penalty=100.0, eps=1e-9,
                       max_iter=50_000)  # 1e-9 needs up to ~4e4 ADMM iterations
    ctrl = sets.design(model)
    rng = np.random.default_rng(seed)
    s0 = rng.standard_normal(ctrl.pm.n_states)
    d, R = 0.3 * rng.standard_normal(), 2.0 * rng.standard_normal(8)
    u_prev = float(rng.uniform(-umax, umax))
    q, l, u = ctrl.qp_data(s0, d, R, u_prev)
    qp = ctrl._osqp.qp_for(False)
    qp.solver.update(q=q, l=l, u=u)
    res = qp.solver.solve()
    assert res.status.ok
    P = _full(qp.solver.P)
    kkt = kkt_residuals(P, q, qp.solver.A, l, u, res.z, res.dual)
    scale = 1.0 + np.max(np.abs(q))
    assert kkt["stationarity"] <= 1e-5 * scale and kkt["primal"] <= 1e-5
    assert kkt["complementarity"] <= 1e-5 * scale
    ref = _cvxpy_mpc(ctrl.pm, 8, sets, s0, d, R, u_prev)
    np.testing.assert_allclose(ctrl.sparse_qp().inputs(res.z)[:, 0], ref, atol=1e-5 * max(1.0, np.max(np.abs(ref))))


@settings(max_examples=30, deadline=None)
@given(
    b=st.lists(st.floats(0.1, 1.5), min_size=1, max_size=4),
    umax=st.floats(0.3, 2.0), dumax=st.floats(0.1, 1.0),
    seed=st.integers(0, 10_000), rate=st.floats(0.0, 0.5), arx=st.booleans(),
)
def test_kernel_path_matches_cvxpy_over_a_closed_loop(b, umax, dumax, seed, rate, arx):
    """The Riccati kernel path (input and rate bounds) solves the same MPC as Clarabel,
    step after step with its warm starts (the plan and working set carried on)."""
    model = idmpc.arx([-0.6], b) if arx else idmpc.fir(b)
    sets = MPCSettings(horizon=8, input_weight=0.01, rate_weight=rate, u_bounds=(-umax, umax),
                       du_bounds=(-dumax, dumax), engine="kernel")
    _closed_loop_against_cvxpy(sets, model, ("kernel", "active_set"), seed, umax, 1e-7)


@settings(max_examples=15, deadline=None)
@given(
    b=st.lists(st.floats(0.1, 1.5), min_size=1, max_size=4),
    umax=st.floats(0.3, 2.0), dumax=st.floats(0.1, 1.0), ymax=st.floats(0.3, 1.5),
    seed=st.integers(0, 10_000), rate=st.floats(0.0, 0.5), arx=st.booleans(),
)
def test_interior_point_path_with_output_bounds_matches_cvxpy_over_a_closed_loop(b, umax, dumax, ymax,
                                                                                  seed, rate, arx):
    """Soft output bounds on the compiled interior point: the same MPC as Clarabel, step
    after step with its warm starts (the plan and multipliers shifted a stage)."""
    model = idmpc.arx([-0.6], b) if arx else idmpc.fir(b)
    sets = MPCSettings(horizon=8, input_weight=0.01, rate_weight=rate, u_bounds=(-umax, umax),
                       du_bounds=(-dumax, dumax), y_bounds=(-ymax, ymax), soft_penalty=100.0)
    _closed_loop_against_cvxpy(sets, model, ("kernel", "ipm"), seed, umax, 1e-6)


def _closed_loop_against_cvxpy(sets, model, path, seed, umax, tol):
    """Six steps of the designed MPC from random measurements and previews, each input
    against the independent cvxpy MPC at that step's state (relative tolerance tol)."""
    ctrl = sets.design(model)
    assert (ctrl.path, ctrl.solver) == path
    rng = np.random.default_rng(seed)
    m = ctrl.initial_state(u_prev=float(rng.uniform(-umax, umax)))
    T = sets.horizon
    for _ in range(6):
        y, R = rng.standard_normal(), 2.0 * rng.standard_normal(T)
        pm = ctrl.pm
        s0, d, u_prev = pm.Sm @ m + pm.Sy * y, float(pm.Dm @ m + pm.Dy * y), float(m[pm.uprev])
        ref = _cvxpy_mpc(pm, T, sets, s0, d, R, u_prev)
        u, m, _ = ctrl.step(m, y, R)
        assert u == pytest.approx(ref[0], abs=tol * max(1.0, np.max(np.abs(ref))))
    assert ctrl.stats["fallbacks"] == 0


@pytest.mark.parametrize("engine", ["kernel", "osqp"])
def test_infeasible_hard_bounds_fall_back_to_soft_and_are_counted(engine):
    ctrl = MPCSettings(horizon=5, u_bounds=(-1.0, 1.0), du_bounds=(-0.5, 0.5),
                       engine=engine).design(MODELS["fir"])
    assert ctrl.path == ("kernel" if engine == "kernel" else "qp")
    m = ctrl.initial_state(u_prev=3.0)  # u_{−1} = 3 cannot reach [−1, 1] with |Δu| ≤ 0.5
    u, _, _ = ctrl.step(m, 0.0, np.ones(5))
    assert ctrl.stats["fallbacks"] == 1 and ctrl.stats["failures"] == 0
    assert -1.0 - 1e-6 <= u <= 1.0 + 1e-6


@pytest.mark.parametrize("engine", ["kernel", "osqp"])
def test_infeasible_hard_bounds_with_output_bounds_fall_back_to_the_softened_rate(engine):
    """With output bounds too (the interior point on the kernel path): the softened
    problem's input is Clarabel's for the same softened problem."""
    sets = MPCSettings(horizon=5, u_bounds=(-1.0, 1.0), du_bounds=(-0.5, 0.5), y_bounds=(-2.0, 2.0),
                       soft_penalty=100.0, engine=engine)
    ctrl = sets.design(MODELS["fir"])
    assert (ctrl.path, ctrl.solver) == (("kernel", "ipm") if engine == "kernel" else ("qp", ""))
    m = ctrl.initial_state(u_prev=3.0)
    pm, T = ctrl.pm, 5
    s0, d = pm.Sm @ m, float(pm.Dm @ m)
    u, _, _ = ctrl.step(m, 0.0, np.ones(5))
    assert ctrl.stats["fallbacks"] == 1 and ctrl.stats["failures"] == 0
    # the softened problem, written independently: rate slack δ_j ≥ 0 at ρ(δ + δ²)
    s = cp.Variable((T + 1, pm.n_states))
    uu, dl, e = cp.Variable(T), cp.Variable(T, nonneg=True), cp.Variable(T, nonneg=True)
    yv = s[1:] @ pm.C + d
    du = cp.hstack([uu[0] - 3.0, uu[1:] - uu[:-1]])
    rho = sets.soft_penalty
    obj = (cp.sum_squares(yv - 1.0) + sets.input_weight * cp.sum_squares(uu)
           + rho * (cp.sum_squares(dl) + cp.sum(dl) + cp.sum_squares(e) + cp.sum(e)))
    cons = [s[0] == s0, uu >= -1, uu <= 1, du >= -0.5 - dl, du <= 0.5 + dl, yv >= -2 - e, yv <= 2 + e]
    cons += [s[j + 1] == pm.A @ s[j] + pm.B * uu[j] for j in range(T)]
    cp.Problem(cp.Minimize(obj), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12)
    assert u == pytest.approx(float(uu.value[0]), abs=1e-5)


@pytest.mark.parametrize("bounds", [{}, {"u_bounds": (-1.0, 1.0)}, {"u_bounds": (-1.0, 1.0), "engine": "osqp"}])
def test_ill_posed_mpc_is_refused(bounds):
    """Inputs at the horizon's end that reach no predicted output (a delay of 3 with
    T = 5 and no input weight): refused on every path (condensed Hessian or Riccati)."""
    with pytest.raises(ValueError, match="ill-posed (?s:.)* input_weight > 0"):
        MPCSettings(horizon=5, input_weight=0.0, **bounds).design(idmpc.fir([1.0, 0.5], nk=3))


@pytest.mark.parametrize("kwargs, message", [
    ({"horizon": 0}, "horizon must be ≥ 1"),
    ({"input_weight": -1.0}, "input_weight must be ≥ 0"),
    ({"u_bounds": (1.0, -1.0)}, "u_bounds must be"),
    ({"du_bounds": (0.1, 0.5)}, "du_bounds must contain 0"),
])
def test_bad_mpc_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MPCSettings(**kwargs)


def test_unstable_closed_loop_is_reported():
    # P control with a gain that destabilizes the FIR loop: 1 + K G(z) has a root outside.
    res = simulate_closed_loop(idmpc.fir([1.0, 1.0]), PController(1.5), np.ones(50))
    assert not res.stable and res.spectral_radius > 1


def test_invalid_qp_updates_are_errors_not_stale_solves():
    from idmpc.errors import SolverError
    from idmpc.qp import OSQPSolver

    s = OSQPSolver(np.eye(2), np.zeros(2), np.eye(2), -np.ones(2), np.ones(2))
    with pytest.raises(SolverError, match="lower > upper"):
        s.update(l=np.array([2.0, 0.0]))
    with pytest.raises(SolverError, match="non-finite"):
        s.update(q=np.array([np.nan, 0.0]))
    s.update(q=np.array([1.0, -1.0]))
    np.testing.assert_allclose(s.solve().z, [-1.0, 1.0], atol=1e-6)
