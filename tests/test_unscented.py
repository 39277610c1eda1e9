"""The square-root unscented (cubature) Kalman filter: on a linear plant it is the Kalman
filter (the EKF there) to rounding, with measured states or an output map; its covariance
stays a covariance under a nearly exact measurement; on the stiff exothermic reactor
measured through its temperature, output feedback costs within 5 % of the whole state."""

import numpy as np
import pytest

import idmpc
from idmpc.bench.estimators import REACTOR
from idmpc.errors import DivergenceError, InputError
from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.nmpc.unscented import UnscentedKalmanFilter, tria
from idmpc.plants import exothermic_cstr


def _msd(output=False):
    def f(x, u, p):
        return [x[1], -p["k"] * x[0] - p["c"] * x[1] + u[0]]

    out = (lambda x, p: [x[0] + 0.3 * x[1]]) if output else None
    return idmpc.Plant("msd", ("pos", "vel"), ("F",), f, {"k": 2.0, "c": 0.5}, ((-10.0,), (10.0,)), output=out)


@pytest.mark.parametrize("measured", [["pos"], "output"])
def test_on_a_linear_plant_it_is_the_kalman_filter(measured):
    plant = _msd(output=measured == "output")
    kw = dict(process_noise=[0.01, 0.02], substeps=4)
    ekf = ExtendedKalmanFilter(plant, 0.1, measured, 0.05, compiled=False, **kw)
    ukf = UnscentedKalmanFilter(plant, 0.1, measured, 0.05, **kw)
    rng = np.random.default_rng(0)
    a, b = ekf.initial_state([0.5, 0.0]), ukf.initial_state([0.5, 0.0])
    for _ in range(60):
        u, y = rng.standard_normal(1), rng.standard_normal(1)
        a, b = ekf.update(a, u, y), ukf.update(b, u, y)
        np.testing.assert_allclose(b.x, a.x, atol=1e-12)
        np.testing.assert_allclose(b.P, a.P, atol=1e-14)
        np.testing.assert_allclose(b.S @ b.S.T, b.P, atol=1e-15)
    np.testing.assert_allclose(b.gain, a.gain, atol=1e-12)


def test_square_root_keeps_a_covariance():
    """A nearly exact measurement of one state of a 4-state chain: P's measured direction
    collapses by 1e-16 each update; the factor keeps P symmetric and positive semidefinite."""
    def f(x, u, p):
        return [x[1], x[2], x[3], u[0] - x[0] - 2 * x[1] - 2 * x[2] - x[3]]

    plant = idmpc.Plant("chain", ("a", "b", "c", "d"), ("u",), f, {}, ((-1.0,), (1.0,)), x_scale=(1e3,) * 4)
    ukf = UnscentedKalmanFilter(plant, 0.01, ["a"], 1e-8, process_noise=1e-9)
    est = ukf.initial_state(np.zeros(4))
    rng = np.random.default_rng(1)
    for _ in range(200):
        est = ukf.update(est, rng.uniform(-1, 1, 1), rng.normal(0, 1e-8, 1))
        assert np.allclose(est.P, est.P.T, rtol=0, atol=0)
        assert np.linalg.eigvalsh(est.P).min() >= -1e-12 * np.abs(est.P).max()
    assert est.P[0, 0] < 1e-15


def test_tria_is_a_factor():
    A = np.random.default_rng(2).standard_normal((3, 7))
    L = tria(A)
    assert np.allclose(np.triu(L, 1), 0) and np.all(np.diag(L) >= 0)
    np.testing.assert_allclose(L @ L.T, A @ A.T, atol=1e-12)


@pytest.mark.slow
def test_reactor_from_its_temperature_costs_little_more_than_the_whole_state():
    """5 noise seeds (σ = 0.5 K), the concentration 0.1 mol/L off its prior: both predictions
    (RK4 and CVODES' adaptive steps) finish every run, the median cost within 5 % of the
    whole state measured exactly (the 50-seed numbers: `idmpc bench estimators`)."""
    plant = exothermic_cstr()
    ctrl = idmpc.make_controller(plant, idmpc.NMPCSettings(**REACTOR), "kernel")
    x0 = np.array([0.6, 345.0])
    full = idmpc.simulate_mpc(plant, ctrl, x0, 100).closed_loop_cost
    for integrator in ("rk4", "cvodes"):
        ratios = []
        for seed in range(5):
            ukf = UnscentedKalmanFilter(plant, 0.05, ["T"], 0.5, integrator=integrator)
            run = idmpc.simulate_mpc(plant, ctrl, x0, 100, seed=seed, estimator=ukf, x0_estimate=[0.5, 345.0])
            ratios.append(run.closed_loop_cost / full)
            assert abs(run.x[-1, 1] - 350.0) < 3.0
        assert np.median(ratios) < 1.05, ratios


def test_errors_are_named():
    plant = _msd()
    with pytest.raises(InputError, match="integrator"):
        UnscentedKalmanFilter(plant, 0.1, ["pos"], 0.05, integrator="euler")
    with pytest.raises(InputError, match="measured"):
        UnscentedKalmanFilter(plant, 0.1, ["height"], 0.05)
    ukf = UnscentedKalmanFilter(plant, 0.1, ["pos"], 0.05)
    est = ukf.initial_state([0.0, 0.0])
    with pytest.raises(InputError, match="y"):
        ukf.update(est, [0.0], [np.nan])
    with pytest.raises(DivergenceError, match="unscented"):
        bad = est.__class__(est.x, est.P, 1, None, np.full((2, 2), np.nan))
        ukf.update(bad, [0.0], [0.0])


def test_scenario_estimator_table():
    from idmpc.scenario.kinds import load_mpc_scenario

    ov = {"estimator.kind": "ukf", "estimator.measured": ["theta_p", "theta_r"], "estimator.integrator": "cvodes",
          "simulation.measurement_noise": [1e-3, 1e-3]}
    sc = load_mpc_scenario("pendulum-balance", overrides=ov)
    est = sc.estimator_for(idmpc.get_plant("reaction_wheel_pendulum"))
    assert isinstance(est, UnscentedKalmanFilter) and est.integrator == "cvodes"
    with pytest.raises(InputError, match="estimator.integrator"):
        load_mpc_scenario("pendulum-balance", overrides={**ov, "estimator.integrator": "bdf"})
    ekf = load_mpc_scenario("pendulum-balance", overrides={**ov, "estimator.kind": "ekf"})
    ekf = ekf.estimator_for(idmpc.get_plant("reaction_wheel_pendulum"))
    assert isinstance(ekf, ExtendedKalmanFilter) and not ekf.compiled      # CVODES runs in Python
    with pytest.raises(InputError, match="estimator.integrator"):
        load_mpc_scenario("pendulum-balance", overrides={"estimator.integrator": "cvodes"})


def test_stiff_prediction_keeps_the_filter_on_the_reactor():
    """The reactor through its concentration alone (σ = 0.02 mol/L), noise seed 13: the RK4
    prediction (2 substeps) lets the EKF's temperature run off to −1e100 K, now reported as a
    divergence (it was passed to the MPC as an estimate); CVODES' adaptive implicit steps keep
    both filters with the plant to the end (0 failures of 50 seeds: `idmpc bench estimators`),
    the reactor back at 350 K."""
    plant = exothermic_cstr()
    ctrl = idmpc.make_controller(plant, idmpc.NMPCSettings(**REACTOR), "kernel")
    x0 = np.array([0.6, 345.0])

    def run(est):
        return idmpc.simulate_mpc(plant, ctrl, x0, 100, seed=13, estimator=est, x0_estimate=[0.5, 345.0],
                                  on_failure="return")

    rk4 = run(ExtendedKalmanFilter(plant, 0.05, ["Ca"], 0.02, compiled=False))   # (the compiled update's arithmetic)
    assert isinstance(rk4.error, DivergenceError) and "EKF diverged" in str(rk4.error)
    for est in (ExtendedKalmanFilter(plant, 0.05, ["Ca"], 0.02, integrator="cvodes"),
                UnscentedKalmanFilter(plant, 0.05, ["Ca"], 0.02, integrator="cvodes")):
        r = run(est)
        assert r.error is None and abs(r.x[-1, 1] - 350.0) < 3.0
        # the temperature seen through Ca alone: errors of up to ~120 K that decay over the run
        # (the reactor itself reaches 390 K); the run ends with the estimate within 5 K
        assert np.all(np.isfinite(r.x_hat)) and np.max(np.abs(r.x_hat[-10:, 1] - r.x[-11:-1, 1])) < 5.0


@pytest.mark.parametrize("plant_name, measured, disturbance", [
    ("exothermic_cstr", ["T"], "none"), ("quadruple_tank", ["h1", "h2"], "input"),
    pytest.param("reaction_wheel_pendulum", ["theta_p", "theta_r"], "none", marks=pytest.mark.slow)])
def test_the_compiled_update_is_the_python_filter(plant_name, measured, disturbance):
    """ukf_update (compiled: its own Householder QR, RK4 of the plant's rhs) against the
    Python filter (numpy's QR, CasADi's RK4) on the same record: estimates, square roots and
    gains to 1e-10, through a nonlinear reactor, an offset-free tank and the pendulum."""
    plant = idmpc.get_plant(plant_name)
    x0 = {"exothermic_cstr": [0.55, 350.0], "quadruple_tank": [12.3, 12.8, 1.6, 1.4],
          "reaction_wheel_pendulum": [0.3, 0.0, 0.0, 0.0]}[plant_name]
    u = {"exothermic_cstr": [300.0], "quadruple_tank": [3.0, 3.0], "reaction_wheel_pendulum": [0.0]}[plant_name]
    Ts = {"exothermic_cstr": 0.05, "quadruple_tank": 2.0, "reaction_wheel_pendulum": 0.02}[plant_name]
    kw = dict(disturbance=disturbance, substeps=3)
    py = UnscentedKalmanFilter(plant, Ts, measured, [0.01] * len(measured), compiled=False, **kw)
    nb = UnscentedKalmanFilter(plant, Ts, measured, [0.01] * len(measured), compiled=True, **kw)
    assert nb.compiled and not py.compiled
    a, b = py.initial_state(x0), nb.initial_state(x0)
    idx = [plant.states.index(s) for s in measured]
    rng = np.random.default_rng(4)
    for k in range(50):
        y = np.asarray(x0)[idx] + 0.02 * rng.standard_normal(len(idx))
        uk = np.asarray(u) * (1 + 0.05 * np.sin(0.3 * k))
        a, b = py.update(a, uk, y), nb.update(b, uk, y)
        scale = 1 + np.abs(a.x)
        assert np.max(np.abs(b.x - a.x) / scale) <= 1e-10
        assert np.max(np.abs(b.S - a.S)) <= 1e-10 * (1 + np.max(np.abs(a.S)))
        assert np.max(np.abs(b.gain - a.gain)) <= 1e-10 * (1 + np.max(np.abs(a.gain)))
    with pytest.raises(idmpc.InputError, match="compiled"):
        UnscentedKalmanFilter(plant, Ts, measured, [0.01] * len(measured), compiled=True, integrator="cvodes")
