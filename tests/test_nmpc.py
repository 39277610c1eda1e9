"""Nonlinear MPC: exact derivatives, the linear-MPC limit, KKT, tasks, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmpc.errors import DimensionError, NotFiniteError
from idmpc.nmpc import SLMPC, IpoptMPC, Linearizer, NMPCSettings, rk4_function
from idmpc.plants import Plant, cart_pole, reaction_wheel_pendulum, two_link_arm
from idmpc.qp import kkt_residuals
from idmpc.sim.nonlinear import simulate_mpc
from idmpc.studies.mpc import run_mpc

UP = np.array([np.pi, 0.0, 0.0, 0.0])


def _pendulum_settings(**kw):
    base = dict(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                target=UP, wrap=(0,), eps=1e-9)
    base.update(kw)
    return NMPCSettings(**base)


@pytest.mark.parametrize("plant", [reaction_wheel_pendulum(), two_link_arm(), cart_pole()])
@pytest.mark.parametrize("method", ["rk4", "zoh"])
def test_linearization_is_exact(plant, method):
    """A, B against central differences of the discrete map; x̄ reproduced exactly."""
    Ts = 0.05
    lin = Linearizer(plant, Ts, method=method, substeps=4, horizon=3)
    rng = np.random.default_rng(0)
    xb = rng.standard_normal((3, plant.n)) * 0.5
    ub = rng.standard_normal((3, plant.m)) * 0.3
    A, B, c = lin(xb, ub)
    if method == "rk4":
        F = rk4_function(plant, Ts, 4)
        step = lambda x, u: np.asarray(F(x, u)).ravel()  # noqa: E731
    else:  # exact ZOH of the affine linearization reproduces the continuous Jacobians' exponential
        from scipy.linalg import expm

        n, m = plant.n, plant.m
        import casadi as ca

        xs, us, f = plant.symbolic()
        Jx = ca.Function("j", [xs, us], [f, ca.jacobian(f, xs), ca.jacobian(f, us)])
        for t in range(3):
            f0, Ac, Bc = (np.asarray(v) for v in Jx(xb[t], ub[t]))
            M = np.zeros((n + m + 1, n + m + 1))
            M[:n, :n], M[:n, n : n + m] = Ac, Bc
            M[:n, -1] = f0.ravel() - Ac @ xb[t] - Bc @ ub[t]
            E = expm(M * Ts)
            np.testing.assert_allclose(A[t], E[:n, :n], rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(B[t], E[:n, n : n + m], rtol=1e-10, atol=1e-12)
        return
    for t in range(3):
        np.testing.assert_allclose(A[t] @ xb[t] + B[t] @ ub[t] + c[t], step(xb[t], ub[t]), atol=1e-12)
        h = 1e-6
        for j in range(plant.n):
            e = np.zeros(plant.n)
            e[j] = h
            fd = (step(xb[t] + e, ub[t]) - step(xb[t] - e, ub[t])) / (2 * h)
            np.testing.assert_allclose(A[t][:, j], fd, atol=1e-7 * max(1, np.max(np.abs(fd))))


def test_slmpc_near_equilibrium_equals_linear_mpc_on_the_linearized_plant():
    """Near the upright equilibrium the plan is that of the linear MPC of the plant linearized
    there (an independent condensed LQ solve); the gap is second order in the distance δ."""
    plant = reaction_wheel_pendulum()
    s = _pendulum_settings(horizon=15, terminal="stage")
    mpc = SLMPC(plant, s)
    delta = 1e-4
    x0 = UP + delta * np.array([1.0, -2.0, 0.0, 50.0])
    u, _state, rec = mpc.step(mpc.initial_state(x0), x0)
    # independent: condensed LQ problem on (A, B) at the equilibrium, no bounds active
    A, B, _ = Linearizer(plant, s.Ts, substeps=s.substeps)(UP[None], np.zeros((1, 1)))
    A, B = A[0], B[0]
    T, n = 15, 4
    Qw = np.diag(s.state_weight**2)
    Phi = np.vstack([np.linalg.matrix_power(A, k) for k in range(T + 1)])
    Gam = np.zeros(((T + 1) * n, T))
    for k in range(1, T + 1):
        for j in range(k):
            Gam[k * n : (k + 1) * n, j] = (np.linalg.matrix_power(A, k - 1 - j) @ B).ravel()
    Qbar = np.kron(np.eye(T + 1), Qw)
    H = Gam.T @ Qbar @ Gam + np.eye(T) * s.input_weight[0] ** 2
    g = Gam.T @ Qbar @ (Phi @ (x0 - UP))
    U = np.linalg.solve(H, -g)
    assert abs(U[0]) < 8  # unconstrained regime
    # |U| = O(δ); the linearization-point effect is O(δ²): relative agreement O(δ)
    np.testing.assert_allclose(rec.u_plan[:, 0], U, rtol=0, atol=20 * delta * np.max(np.abs(U)))
    assert u[0] == pytest.approx(U[0], rel=20 * delta)


@settings(max_examples=15, deadline=None)
@given(dth=st.floats(-0.6, 0.6), dw=st.floats(-3, 3), wr=st.floats(-200, 200), k=st.integers(0, 3))
def test_each_qp_solution_satisfies_kkt(dth, dw, wr, k):
    plant = reaction_wheel_pendulum()
    eps = 1e-7
    mpc = SLMPC(plant, _pendulum_settings(eps=eps, max_iter=50_000))
    x = UP + np.array([dth, dw, 0.0, wr])
    state = mpc.initial_state(x)
    F = rk4_function(plant, 0.02, 10)
    for _ in range(k + 1):
        u, state, rec = mpc.step(state, x)
        x = np.asarray(F(x, u)).ravel()
    Pv, q, Av, lo, hi, res = mpc.last_qp
    if not res.status.ok:
        # OSQP at eps = 1e-7 can run out of iterations (seen: θ̇r small, k = 2, 1e5 iterations):
        # then the step must say so, never pass the iterate off as a solution
        assert rec.status != "solved" and rec.fallback
        return
    assert rec.status == "solved"
    P, A = mpc.qp_matrices(Pv, Av)
    kkt = kkt_residuals(P, q, A, lo, hi, res.z, res.dual)
    # OSQP's own termination test: residuals ≤ eps_abs + eps_rel · (size of the terms)
    dual_scale = max(np.max(np.abs(q)), np.max(np.abs(P @ res.z)), np.max(np.abs(A.T @ res.dual)))
    prim_scale = max(np.max(np.abs(A @ res.z)), np.max(np.abs(lo[np.isfinite(lo)])))
    assert kkt["stationarity"] <= 10 * eps * (1 + dual_scale)
    assert kkt["primal"] <= 10 * eps * (1 + prim_scale)
    assert kkt["complementarity"] <= 1e-5 * (1 + dual_scale)


def test_tasks_pendulum_balance_meets_the_reference_cost():
    slm = run_mpc("pendulum-balance")
    ref = run_mpc("pendulum-balance", method="nmpc")
    assert slm.summary["goal_reached"] and ref.summary["goal_reached"]
    assert slm.summary["max_constraint_violation"] <= 1e-9 and slm.summary["qp_failures"] == 0
    assert abs(slm.summary["closed_loop_cost"] / ref.summary["closed_loop_cost"] - 1) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pendulum-swingup", "arm-reach", "arm-track"])
def test_tasks_reach_their_goals(name):
    slm = run_mpc(name)
    assert slm.summary["goal_reached"] and slm.summary["max_constraint_violation"] <= 1e-9
    if name.startswith("arm"):
        ref = run_mpc(name, method="nmpc")
        assert abs(slm.summary["closed_loop_cost"] / ref.summary["closed_loop_cost"] - 1) < 0.05


def test_model_mismatch_and_noise_still_balance():
    plant = reaction_wheel_pendulum()
    mpc = SLMPC(plant, _pendulum_settings(eps=1e-5))
    run = simulate_mpc(plant, mpc, UP + np.array([-0.2, 0, 0, 0]), 150,
                       true_plant=plant.with_parameters(m=0.33, k=0.026), noise=1e-3, seed=1)
    err = (run.x[-50:, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(err)) < 0.05


def test_bad_plant_and_settings_are_clear_errors():
    with pytest.raises(DimensionError, match="dynamics returned 1 derivatives for 2 states"):
        Plant("bad", ("a", "b"), ("u",), lambda x, u, p: [x[1]], {}, ((-1.0,), (1.0,)))
    with pytest.raises(ValueError, match="lower .* > upper"):
        Plant("bad", ("a",), ("u",), lambda x, u, p: [u[0]], {}, ((1.0,), (-1.0,)))
    with pytest.raises(ValueError, match="horizon must be ≥ 1"):
        _pendulum_settings(horizon=0)
    mpc = SLMPC(reaction_wheel_pendulum(), _pendulum_settings())
    with pytest.raises(NotFiniteError, match="x0 must be 4 finite numbers"):
        mpc.initial_state([np.nan, 0, 0, 0])
    with pytest.raises(DimensionError, match="state_weight must have 4 entries"):
        SLMPC(reaction_wheel_pendulum(), _pendulum_settings(state_weight=[1.0, 1.0]))


def test_user_plant_in_a_few_lines():
    import casadi as ca

    def dynamics(x, u, p):  # a damped pendulum driven by a torque
        return [x[1], -p["g"] / p["l"] * ca.sin(x[0]) - p["c"] * x[1] + u[0]]

    plant = Plant("my_pendulum", ("angle", "rate"), ("torque",), dynamics,
                  {"g": 9.81, "l": 1.0, "c": 0.1}, ((-5.0,), (5.0,)))
    s = NMPCSettings(Ts=0.05, horizon=20, state_weight=[5.0, 0.5], input_weight=[0.1],
                     target=[np.pi, 0.0], wrap=(0,))
    run = simulate_mpc(plant, SLMPC(plant, s), np.array([np.pi - 0.5, 0.0]), 80)
    assert abs(run.x[-1, 0] - np.pi) < 1e-3
    assert IpoptMPC(plant, s).step(IpoptMPC(plant, s).initial_state([3.0, 0.0]), [3.0, 0.0])[0].shape == (1,)


def test_sqp_iterations_converge_to_the_nonlinear_optimum():
    """More SQP iterations per sample move the first input towards IPOPT's (same problem)."""
    plant = reaction_wheel_pendulum()
    x0 = np.array([np.pi - 0.3, 0.5, 0.0, 0.0])
    ref = IpoptMPC(plant, _pendulum_settings(eps=1e-9))
    u_ref = ref.step(ref.initial_state(x0), x0)[0]
    gaps = []
    for iters in (1, 3, 8):
        mpc = SLMPC(plant, _pendulum_settings(eps=1e-9, iterations=iters, trust_region=5.0))
        u, _, _rec = mpc.step(mpc.initial_state(x0), x0)
        gaps.append(abs(u[0] - u_ref[0]))
    assert gaps[-1] < 1e-4 and gaps[-1] <= gaps[0]


def test_soft_state_bounds_match_ipopt_and_price_the_violation():
    """A binding soft bound on the wheel speed: the QP's slacks are the plan's violations,
    and the closed loop equals IPOPT's on the same soft-bounded problem."""
    plant = reaction_wheel_pendulum()
    x0 = UP + np.array([-0.35, 0.0, 0.0, 0.0])
    bounds = (np.array([-np.inf, -np.inf, -np.inf, -100.0]), np.array([np.inf, np.inf, np.inf, 100.0]))
    s = _pendulum_settings(eps=1e-7, x_bounds=bounds, state_bound_weight=1e3)
    mpc = SLMPC(plant, s)
    _, _, rec = mpc.step(mpc.initial_state(x0), x0)
    z = mpc.last_qp[5].z * mpc.pat.scale
    slacks = z[(mpc.T + 1) * mpc.n + mpc.T * mpc.m :]
    violation = np.maximum(0, np.maximum(rec.x_plan[1:, 3] - 100.0, -100.0 - rec.x_plan[1:, 3]))
    assert np.max(violation) > 100  # the bound binds
    np.testing.assert_allclose(slacks, violation, atol=1e-3 * np.max(violation))
    soft = simulate_mpc(plant, SLMPC(plant, s), x0, 100)
    ref = simulate_mpc(plant, IpoptMPC(plant, s), x0, 100)
    assert abs(soft.closed_loop_cost / ref.closed_loop_cost - 1) < 0.01
    np.testing.assert_allclose(np.max(np.abs(soft.x[:, 3])), np.max(np.abs(ref.x[:, 3])), rtol=0.01)
    err = (soft.x[-20:, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(err)) < 0.01


# 30 s: out of the CI suite; hard state bounds on every engine are tested in test_kernel.py
@pytest.mark.slow
def test_the_wheel_limited_swingup_holds_its_hard_wheel_speed_bound():
    """pendulum-swingup-wheel-limit: the swing-up (free: 1612 rad/s on the wheel) with
    |ω_r| ≤ 1000 rad/s, hard, on the compiled interior point: the goal is reached and the
    true wheel speed stays inside the bound to 1e-6 at every sample."""
    res = run_mpc("pendulum-swingup-wheel-limit")
    assert res.summary["engine"] in ("c", "kernel") and "interior point" in res.summary["engine_note"]
    assert res.summary["goal_reached"] and res.summary["softened_steps"] == 0
    w = res.run.x[:, 3]
    assert np.max(np.abs(w)) <= 1000.0 + 1e-6 and np.max(np.abs(w)) >= 1000.0 - 1.0   # held, and active


@pytest.mark.parametrize("engine", ["kernel", "osqp"])
def test_the_lti_variant_relinearizes_where_it_strays_and_swings_up(engine):
    """The thesis's LTI variant (one linearization per sample, held over the horizon)
    fails the swing-up (its held model predicts nothing like the plant over a large
    motion); with the validity check, each sample whose LTI plan strays more than
    lti_tolerance (in x_scale units) from the nonlinear rollout of its inputs is solved
    again along the trajectory: the swing-up succeeds at the trajectory variant's cost
    (1 %), and the balance near upright keeps the LTI model on most samples."""
    full = run_mpc("pendulum-swingup", engine=engine)
    lti = run_mpc("pendulum-swingup", method="slmpc-lti", engine=engine)
    assert lti.summary["goal_reached"] and 0 < lti.summary["relinearized_steps"] < lti.summary["steps_done"]
    assert lti.summary["closed_loop_cost"] == pytest.approx(full.summary["closed_loop_cost"], rel=0.01)
    if engine == "kernel":    # the variant as it was (inf: never re-linearize) fails, silently
        from idmpc.scenario.kinds import load_mpc_scenario

        bare = run_mpc(load_mpc_scenario("pendulum-swingup", overrides={"mpc.lti_tolerance": float("inf")}),
                       method="slmpc-lti", engine=engine)
        assert not bare.summary["goal_reached"] and bare.summary["relinearized_steps"] == 0
        near = run_mpc("pendulum-balance", method="slmpc-lti", engine=engine)
        assert near.summary["goal_reached"] and near.summary["relinearized_steps"] < 0.1 * near.summary["steps_done"]


def test_the_compiled_lti_check_is_the_casadi_rollout():
    """The kernel's compiled rollout (the plant's generated RK4 map) and CasADi's give the
    same deviation of a plan from the nonlinear model (1e-10)."""
    from idmpc._jit import numba_available
    from idmpc.nmpc.kernel_cache import load_kernel
    from idmpc.nmpc.lti import LTIMonitor

    if not numba_available():
        pytest.skip("numba is not available")
    plant = reaction_wheel_pendulum()
    s = NMPCSettings(Ts=0.02, horizon=30, state_weight=[10, 1, 0, 0.01], input_weight=[0.1],
                     target=[np.pi, 0, 0, 0], linearization="lti")
    py, nb = LTIMonitor(plant, s), LTIMonitor(plant, s, load_kernel(plant, s.substeps, plant.n))
    rng = np.random.default_rng(5)
    for _ in range(5):
        x0 = rng.standard_normal(4)
        up = rng.uniform(-8, 8, (30, 1))
        xp = rng.standard_normal((31, 4))
        assert nb.deviation(x0, up, xp) == pytest.approx(py.deviation(x0, up, xp), rel=1e-10)
