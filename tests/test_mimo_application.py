"""The thesis's loop for a plant with two inputs and two outputs, end to end: the quadruple
tank whose application is an offset-free MPC built on the identified model. V''_app by
central differences of closed-loop simulations, the least-power moving-average matrix
spectrum that meets the application ellipsoid, a realized signal, and the Monte Carlo proof:
the identified grey box is good enough (V_app(θ̂) ≤ 1/γ) in at least α − 3 SE of the runs,
and white noise of the same power is not."""

import numpy as np
import pytest

import idmpc
from idmpc.application import central_difference_hessian
from idmpc.application.mimo_cost import MIMOApplicationCost
from idmpc.control.mimo_mpc import MIMOMPC, MIMOMPCRule
from idmpc.design.mimo_ma import design_mimo_ma, realize_mimo_ma
from idmpc.identification.confidence import chi2_quantile
from idmpc.sim.mimo_loop import simulate_mimo_loop

T, HP, N, NOISE = 300, 20, 1000, 0.02


def _reference():
    r = np.zeros((T + HP, 2))
    r[20:, 0], r[150:, 1] = 0.5, -0.3
    return r


def test_the_mpc_tracks_without_offset_under_model_error():
    gb = idmpc.quadtank_greybox("minimum-phase")
    wrong = gb.with_theta(gb.theta * np.array([1.05, 0.95, 1.1, 0.9])).matrices()
    y, _ = simulate_mimo_loop(gb.matrices(), MIMOMPC(wrong, HP, [1.0, 1.0], [0.1, 0.1]), _reference())
    np.testing.assert_allclose(y[-1], [0.5, -0.3], atol=1e-4)


@pytest.mark.slow   # the scenario's study test keeps the promise in CI (calibrated signal)
@pytest.mark.parametrize("point", ["minimum-phase", "non-minimum-phase"])
def test_designed_experiment_keeps_its_alpha_promise_and_white_noise_does_not(point):
    gb = idmpc.quadtank_greybox(point)
    cost = MIMOApplicationCost(gb, _reference(), MIMOMPCRule(HP, (1.0, 1.0), (0.1, 0.1)))
    assert cost(gb.theta) == 0.0
    gamma, alpha, runs = 1e4, 0.95, 60
    H = central_difference_hessian(cost, gamma=gamma).matrix
    w, V = np.linalg.eigh(H)
    H = (V * np.maximum(w, 0)) @ V.T
    q, _ = chi2_quantile(alpha, "full", H)
    R = gamma * q / 2 * H
    design = design_mimo_ma(gb, N, 10, R + 1e-9 * np.trace(R) * np.eye(4),
                            noise_covariance=NOISE**2 * np.eye(2))
    assert design.margin >= -1e-6
    rng = np.random.default_rng(0)
    true = gb.matrices()
    good = {"design": 0, "white": 0}
    for k in range(runs):
        signals = {"design": realize_mimo_ma(design, N, seed=k),
                   "white": np.sqrt(design.total_power / 2) * rng.standard_normal((N, 2))}
        for name, u in signals.items():
            y = true.simulate(u) + NOISE * rng.standard_normal((N, 2))
            est = idmpc.pem_ss(gb, idmpc.IOData(u, y, Ts=gb.Ts), x0="zero")
            good[name] += cost(est.theta) <= 1 / gamma
    se = np.sqrt(alpha * (1 - alpha) / runs)
    assert good["design"] / runs >= alpha - 3 * se, good
    assert good["white"] / runs < good["design"] / runs - 3 * se, good


def _cvxpy_first_move(model, Hp, q, r, x, u_prev, d_hat, ref, u_b, du_b, y_b):
    """The same MPC written with the state equations as constraints (not condensed)."""
    import cvxpy as cp

    nu = model.nu
    X = cp.Variable((Hp + 1, model.order))
    U = cp.Variable((Hp, nu))
    cons = [X[0] == x]
    cost = 0
    for j in range(Hp):
        cons.append(X[j + 1] == model.A @ X[j] + model.B @ U[j])
        du = U[j] - (u_prev if j == 0 else U[j - 1])
        yj = model.C @ X[j + 1] + d_hat
        cost += cp.sum(cp.multiply(q, cp.square(ref[j] - yj))) + cp.sum(cp.multiply(r, cp.square(du)))
        cons += [U[j] >= u_b[:, 0], U[j] <= u_b[:, 1], cp.abs(du) <= du_b,
                 yj >= y_b[:, 0], yj <= y_b[:, 1]]
    cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                                              tol_feas=1e-12)
    return U.value[0]


def test_bounded_mpc_move_equals_the_uncondensed_qp():
    model = idmpc.quadtank_greybox("non-minimum-phase").matrices()
    q, r = np.array([1.0, 1.0]), np.array([0.1, 0.1])
    u_b = np.array([[-0.4, 0.5], [-0.3, 0.3]])
    du_b = np.array([0.2, 0.15])
    y_b = np.array([[-1.0, 0.45], [-1.0, 1.0]])
    ctrl = MIMOMPC(model, HP, q, r, u_bounds=u_b, du_bounds=du_b, y_bounds=y_b)
    free = MIMOMPC(model, HP, q, r)
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = 0.3 * rng.standard_normal(model.order)
        u_prev = rng.uniform(u_b[:, 0] * 0.5, u_b[:, 1] * 0.5)
        y = model.C @ x + 0.02 * rng.standard_normal(2)
        ref = np.tile(rng.uniform(-0.6, 0.6, 2), (HP, 1))
        state = ctrl.initial_state(u_prev)
        state = type(state)(x, u_prev)
        u, _, _ = ctrl.step(state, y, ref)
        want = _cvxpy_first_move(model, HP, q, r, x, u_prev, y - model.C @ x, ref, u_b, du_b, y_b)
        np.testing.assert_allclose(u, want, atol=1e-6)
        # loose bounds: the closed form's move
        loose = MIMOMPC(model, HP, q, r, u_bounds=100 * u_b, du_bounds=100 * du_b)
        np.testing.assert_allclose(loose.step(state, y, ref)[0], free.step(state, y, ref)[0], atol=1e-8)


def test_bounded_mpc_keeps_its_bounds_in_closed_loop():
    gb = idmpc.quadtank_greybox("minimum-phase")
    # the set points need u = (0.355, −0.282) at steady state: reachable, but the moves are capped
    u_b, du_b = np.array([[-0.4, 0.4], [-0.4, 0.4]]), np.array([0.05, 0.05])
    ctrl = MIMOMPC(gb.matrices(), HP, [1.0, 1.0], [0.1, 0.1], u_bounds=u_b, du_bounds=du_b)
    y, u = simulate_mimo_loop(gb.matrices(), ctrl, _reference())
    assert np.all(u >= u_b[:, 0] - 1e-7) and np.all(u <= u_b[:, 1] + 1e-7)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(2), u]), axis=0)) <= du_b + 1e-7)
    assert np.isclose(np.abs(np.diff(u, axis=0)).max(), 0.05, atol=1e-7)   # the rate bound binds
    np.testing.assert_allclose(y[-1], [0.5, -0.3], atol=1e-3)   # still offset-free (reachable)


def test_infeasible_output_bounds_are_dropped_and_counted():
    model = idmpc.quadtank_greybox("minimum-phase").matrices()
    ctrl = MIMOMPC(model, HP, [1.0, 1.0], [0.1, 0.1], u_bounds=[[-0.1, 0.1], [-0.1, 0.1]],
                   y_bounds=[[-0.01, 0.01], [-1.0, 1.0]])
    state = ctrl.initial_state()
    # an output disturbance of 0.5 far beyond what |u| ≤ 0.1 can bring back inside ±0.01
    u, state, _ = ctrl.step(state, np.array([0.5, 0.0]), np.zeros(2))
    assert state.relaxed == 1 and np.all(np.abs(u) <= 0.1 + 1e-9)
    with pytest.raises(idmpc.errors.InputError):
        MIMOMPC(model, HP, [1.0, 1.0], [0.1, 0.1], u_bounds=[[0.1, 0.2], [-0.1, 0.1]])


def test_simc_gains_of_first_order_channels_match_the_rule():
    """Two decoupled first-order channels y(t+1) = a y(t) + b u(t): the mean residence time
    is 1/(1 − a), so τ = a/(1 − a) samples and k = b/(1 − a) (analytic)."""
    from idmpc.control.decentralized_pi import simc_gains

    a, b = np.array([0.9, 0.7]), np.array([0.2, -0.5])
    model = idmpc.InnovationsModel(np.diag(a), np.diag(b), np.eye(2), np.zeros((2, 2)), Ts=1.0)
    kc, ti = simc_gains(model, (0, 1))
    tau, k = a / (1 - a), b / (1 - a)
    np.testing.assert_allclose(kc, tau / (k * (tau + 1)), rtol=1e-9)
    np.testing.assert_allclose(ti, np.minimum(tau, 4 * (tau + 1)), rtol=1e-9)
    kc2, _ = simc_gains(model, (0, 1), closed_loop_time=[2.0, 3.0])
    np.testing.assert_allclose(kc2, tau / (k * (np.array([2.0, 3.0]) + 1)), rtol=1e-9)
    with pytest.raises(idmpc.errors.InputError):
        simc_gains(model, (1, 0))                    # the off-diagonal channels have no gain


def test_decentralized_pi_tracks_the_tank_and_its_v_app_sees_the_model():
    from idmpc.control.decentralized_pi import PIRule

    gb = idmpc.quadtank_greybox("minimum-phase")
    r = np.zeros((901, 2))
    r[20:, 0], r[150:, 1] = 0.5, -0.3
    y, _ = simulate_mimo_loop(gb.matrices(), PIRule().build(gb.matrices()), r)
    np.testing.assert_allclose(y[-1], [0.5, -0.3], atol=1e-3)            # integral action
    cost = MIMOApplicationCost(gb, _reference(), PIRule())
    assert cost(gb.theta) == 0.0
    assert cost(gb.theta * np.array([1.02, 1.0, 1.0, 1.0])) > 0         # tuned from the model


def test_pi_design_scenario_runs_end_to_end():
    from idmpc.scenario import load_scenario
    from idmpc.studies.mimo_design import design_mimo_experiment

    sc = load_scenario("quadtank-mpc", overrides={"application.controller": "pi", "validation.power_runs": 0,
                                                  "design.order": 6})
    res = design_mimo_experiment(sc, runs=0)
    assert res.design.margin >= -1e-6 and res.signal.total_power > 0
    with pytest.raises(idmpc.scenario.ScenarioError) as err:
        load_scenario("quadtank-mpc", overrides={"application.controller": "pi", "application.horizon": 5})
    assert err.value.field == "application.horizon"
