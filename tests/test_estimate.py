"""Output feedback: the extended Kalman filter against the DARE, and MPC from measured angles."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from idmpc.errors import InputError, NotFiniteError
from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.plants import Plant


def _mass_spring(x, u, p):
    return [x[1], -p["k"] * x[0] - p["c"] * x[1] + u[0]]


def test_the_ekf_gain_of_a_linear_plant_is_the_dare_kalman_gain():
    """On a linear plant the EKF is the Kalman filter: after its covariance settles, its gain
    equals P Hᵀ (H P Hᵀ + V)⁻¹ with P from scipy's DARE (A, the filter's discrete model's,
    read from its one-step map), to 1e-10."""
    plant = Plant("mass_spring", ("q", "v"), ("f",), _mass_spring, {"k": 2.0, "c": 0.3},
                  ((-5.0,), (5.0,)), x_scale=(1.0, 1.0))
    ekf = ExtendedKalmanFilter(plant, 0.05, ["q"], 0.02, process_noise=[1e-3, 5e-3], compiled=False)
    # A from the filter's map itself: f(e_i) − f(0) (the plant is linear)
    z = ekf.initial_state(np.zeros(2))
    f0 = ekf.predict(z, [0.0]).x
    A = np.column_stack([ekf.predict(ekf.initial_state(e), [0.0]).x - f0 for e in np.eye(2)])
    H, V, W = np.array([[1.0, 0.0]]), np.array([[0.02**2]]), np.diag([1e-3**2, 5e-3**2])
    P = solve_discrete_are(A.T, H.T, W, V)           # the prior covariance P⁻ at steady state
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + V)
    est = ekf.initial_state(np.zeros(2))
    rng = np.random.default_rng(0)
    for _ in range(600):
        est = ekf.update(est, [rng.standard_normal()], [rng.standard_normal()])
    np.testing.assert_allclose(est.gain, K, rtol=1e-10, atol=1e-14)


def test_pendulum_balances_from_its_two_angles():
    """pendulum-balance with only θp and θr measured (σ = 1e-3 rad): upright at the end and
    a closed-loop cost within 5 % of full-state feedback with the same noise on every
    state; the estimates follow the true state (RMSE of the angles below 2σ)."""
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.sim.nonlinear import simulate_mpc
    from idmpc.studies.mpc import build_controller as _controller

    sc = load_mpc_scenario("pendulum-balance")
    plant, ctrl = _controller(sc, "slmpc", "auto")
    x0 = np.asarray(sc.task.x0, float)
    K = round(sc.task.duration / sc.mpc.settings.Ts)
    ekf = ExtendedKalmanFilter(plant, sc.mpc.settings.Ts, ["theta_p", "theta_r"], 1e-3, substeps=sc.mpc.settings.substeps)
    out = simulate_mpc(plant, ctrl, x0, K, estimator=ekf, seed=1)
    full = simulate_mpc(plant, ctrl, x0, K, noise=1e-3, seed=1)
    assert abs(out.x[-1, 0] - np.pi) < 0.01 and abs(out.x[-1, 1]) < 0.05
    assert out.closed_loop_cost == pytest.approx(full.closed_loop_cost, rel=0.05)
    rmse = out.estimation_rmse()
    assert rmse[0] < 2e-3 and rmse[2] < 2e-3


def test_the_compiled_ekf_is_the_python_ekf():
    """The update compiled beside the plant's kernel (its generated linearization) and the
    Python one (CasADi's): the same estimates, covariances and gains to 1e-12 over 200
    noisy samples of the pendulum."""
    from idmpc._jit import numba_available
    from idmpc.plants import get_plant

    if not numba_available():
        pytest.skip("numba is not available")
    plant = get_plant("reaction_wheel_pendulum")
    py = ExtendedKalmanFilter(plant, 0.02, ["theta_p", "theta_r"], 1e-3, compiled=False)
    nb = ExtendedKalmanFilter(plant, 0.02, ["theta_p", "theta_r"], 1e-3, compiled=True)
    rng = np.random.default_rng(3)
    a = py.initial_state([3.0, 0.0, 0.0, 0.0])
    b = nb.initial_state([3.0, 0.0, 0.0, 0.0])
    for _ in range(200):
        u, y = [rng.standard_normal()], 3.0 + 0.01 * rng.standard_normal(2)
        a, b = py.update(a, u, y), nb.update(b, u, y)
        np.testing.assert_allclose(b.x, a.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(b.gain, a.gain, rtol=1e-10, atol=1e-14)
    kept = (b.x.copy(), b.P.copy(), b.gain.copy())
    nb.update(b, [0.5], [3.1, 0.2])                  # an estimate does not change afterwards
    assert all(np.array_equal(v, w) for v, w in zip(kept, (b.x, b.P, b.gain), strict=True))
    with pytest.raises(NotFiniteError):
        nb.update(b, [0.0], [np.nan, 0.0])


def test_estimator_input_errors_name_the_field():
    from idmpc.plants import get_plant

    plant = get_plant("reaction_wheel_pendulum")
    with pytest.raises(InputError, match="not a state") as info:
        ExtendedKalmanFilter(plant, 0.02, ["theta"], 1e-3)
    assert info.value.field == "measured"
    with pytest.raises(InputError, match="must be > 0") as info:
        ExtendedKalmanFilter(plant, 0.02, ["theta_p"], 0.0)
    assert info.value.field == "measurement_noise"
    with pytest.raises(InputError, match="2 entries") as info:
        ExtendedKalmanFilter(plant, 0.02, ["theta_p", "theta_r"], [1e-3, 1e-3, 1e-3])
    assert info.value.field == "measurement_noise"
    with pytest.raises(InputError, match="numbers") as info:
        ExtendedKalmanFilter(plant, 0.02, ["theta_p"], "small")
    assert info.value.field == "measurement_noise"
    for compiled in (False, "auto"):
        ekf = ExtendedKalmanFilter(plant, 0.02, ["theta_p"], 1e-3, compiled=compiled)
        est = ekf.update(ekf.initial_state(np.zeros(4)), [0.0], [0.0])
        for u, y, field in (([0.0, 1.0], [0.0], "u_prev"), ([0.0], [0.0, 1.0], "y"),
                            ([np.nan], [0.0], "u_prev"), ([0.0], [np.inf], "y")):
            with pytest.raises(InputError) as info:
                ekf.update(est, u, y)
            assert info.value.field == field
    from idmpc.nmpc.unscented import UnscentedKalmanFilter

    with pytest.raises(InputError, match="the exact ZOH is the EKF's") as info:
        UnscentedKalmanFilter(plant, 0.02, ["theta_p"], 1e-3, integrator="zoh")
    assert info.value.field == "integrator"


# 49 s: out of the CI suite; the EKF's output feedback is tested on the pendulum in this file
@pytest.mark.slow
def test_arm_reaches_from_its_tip_position_alone():
    """arm-reach measuring only the tip (x, y) = h(θ) with σ = 1 mm, and unmodelled random
    forces on the joint rates: the EKF linearizes h at each prediction; the arm reaches its
    target, within 5 % of the full-state cost, and the joint-angle estimates stay within
    a few mm-equivalents."""
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.sim.nonlinear import simulate_mpc
    from idmpc.studies.mpc import build_controller as _controller

    sc = load_mpc_scenario("arm-reach")
    plant, ctrl = _controller(sc, "slmpc", "auto")
    x0, K = np.asarray(sc.task.x0, float), round(sc.task.duration / sc.mpc.settings.Ts)
    ekf = ExtendedKalmanFilter(plant, sc.mpc.settings.Ts, "output", 1e-3, substeps=sc.mpc.settings.substeps)
    assert not ekf.compiled and ekf.ny == 2
    w = [0.0, 1e-4, 0.0, 1e-4]
    out = simulate_mpc(plant, ctrl, x0, K, estimator=ekf, seed=2, process_noise=w)
    full = simulate_mpc(plant, ctrl, x0, K, seed=2, process_noise=w)
    assert np.all(np.abs(out.x[-1] - sc.task.target) < sc.task.tolerance)
    assert out.closed_loop_cost == pytest.approx(full.closed_loop_cost, rel=0.05)
    assert out.estimation_rmse()[[0, 2]].max() < 5e-3
    with pytest.raises(InputError, match="compiled update measures states"):
        ExtendedKalmanFilter(plant, sc.mpc.settings.Ts, "output", 1e-3, compiled=True)


def test_process_noise_is_seeded_and_checked():
    from idmpc.nmpc import NMPCSettings, make_controller
    from idmpc.plants import reaction_wheel_pendulum
    from idmpc.sim.nonlinear import simulate_mpc

    p = reaction_wheel_pendulum()
    s = NMPCSettings(Ts=0.02, horizon=20, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                     target=[np.pi, 0, 0, 0], wrap=(0,))
    ctrl = make_controller(p, s, engine="osqp")
    x0 = [np.pi - 0.1, 0, 0, 0]
    a = simulate_mpc(p, ctrl, x0, 50, process_noise=[0, 1e-3, 0, 1e-2], seed=3)
    b = simulate_mpc(p, ctrl, x0, 50, process_noise=[0, 1e-3, 0, 1e-2], seed=3)
    c = simulate_mpc(p, ctrl, x0, 50)
    assert np.array_equal(a.x, b.x) and not np.allclose(a.x, c.x)
    for bad in ([-1.0, 0, 0, 0], [0.1, 0.1], "x"):
        with pytest.raises(InputError, match="process_noise must be 4 standard deviations"):
            simulate_mpc(p, ctrl, x0, 5, process_noise=bad)


def test_the_zoh_prediction_is_the_exact_discretization_of_a_linear_plant():
    """integrator = "zoh": on a linear plant x̂⁺ = e^{A Ts} x̂ + Γ u and P⁻ = e^{A Ts} P e^{A Tsᵀ} + W
    with (e^{A Ts}, Γ) scipy's zero-order-hold discretization (independent of the filter), to
    1e-12; and the compiled update (the generated module's lin_zoh) is the Python one to
    1e-12 over 100 noisy samples of the pendulum."""
    from scipy.signal import cont2discrete

    from idmpc._jit import numba_available
    from idmpc.plants import get_plant

    plant = Plant("mass_spring", ("q", "v"), ("f",), _mass_spring, {"k": 40.0, "c": 9.0},
                  ((-5.0,), (5.0,)), x_scale=(1.0, 1.0))
    Ac = np.array([[0.0, 1.0], [-40.0, -9.0]])
    Ad, Bd, *_ = cont2discrete((Ac, np.array([[0.0], [1.0]]), np.eye(2), np.zeros((2, 1))), 0.05)
    py = ExtendedKalmanFilter(plant, 0.05, ["q"], 0.02, integrator="zoh", compiled=False)
    x, P = np.array([0.3, -1.2]), np.array([[0.2, 0.05], [0.05, 0.4]])
    pred = py.predict(py.initial_state(x, P), [1.5])
    np.testing.assert_allclose(pred.x, Ad @ x + Bd[:, 0] * 1.5, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pred.P, Ad @ P @ Ad.T + py.W, rtol=1e-12, atol=1e-14)
    if not numba_available():
        pytest.skip("numba is not available")
    pend = get_plant("reaction_wheel_pendulum")      # (its module compiled by the test above)
    a_f, b_f = (ExtendedKalmanFilter(pend, 0.02, ["theta_p", "theta_r"], 1e-3, integrator="zoh", compiled=c)
                for c in (False, True))
    rng = np.random.default_rng(2)
    x0 = np.array([0.3, 0.0, 0.0, 0.0])
    a, b = a_f.initial_state(x0), b_f.initial_state(x0)
    for k in range(100):
        u, y = [0.5 * np.sin(0.3 * k)], [0.3 + 0.01 * rng.standard_normal(), 0.01 * k]
        a, b = a_f.update(a, u, y), b_f.update(b, u, y)
        np.testing.assert_allclose(b.x, a.x, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-10, atol=1e-16)


# 25 s (50 closed loops per filter): a study, out of the CI suite; `idmpc bench estimators`
# reports the same case
@pytest.mark.slow
def test_the_zoh_prediction_holds_the_stiff_reactor_rk4_loses():
    """The exothermic reactor measured through its concentration (the stiff case of
    ``idmpc bench estimators``): over 50 noise seeds the EKF predicting by RK4 (2 substeps)
    diverges on some, by the exact ZOH of its linearization on none, at the costs of CVODES'
    (median 1.59 × the whole state measured; here within 10 %)."""
    from idmpc.bench.estimators import REACTOR
    from idmpc.nmpc.ctarget.build import c_compiler
    from idmpc.nmpc.engines import make_controller
    from idmpc.nmpc.settings import NMPCSettings
    from idmpc.plants.builtin import exothermic_cstr
    from idmpc.sim.nonlinear import simulate_mpc

    plant = exothermic_cstr()
    ctrl = make_controller(plant, NMPCSettings(**REACTOR), "c" if c_compiler() else "osqp")
    x0, prior = np.array([0.6, 345.0]), np.array([0.5, 345.0])
    full = simulate_mpc(plant, ctrl, x0, 100).closed_loop_cost
    out = {}
    for integ in ("rk4", "zoh"):
        fails, ratios = 0, []
        for seed in range(50):
            ekf = ExtendedKalmanFilter(plant, REACTOR["Ts"], ("Ca",), 0.02, integrator=integ)
            r = simulate_mpc(plant, ctrl, x0, 100, estimator=ekf, x0_estimate=prior, seed=seed,
                             on_failure="return")
            if r.error is not None:
                fails += 1
            else:
                ratios.append(r.closed_loop_cost / full)
        out[integ] = (fails, float(np.median(ratios)))
    assert out["rk4"][0] >= 1, out
    assert out["zoh"][0] == 0, out
    assert out["zoh"][1] == pytest.approx(1.59, rel=0.1), out
