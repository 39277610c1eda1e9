"""Offset-free nonlinear MPC: a constant input disturbance plus 5 % model error, only the
angles measured — the disturbance estimate removes the steady-state offset on every engine
and for any input weight."""

import numpy as np
import pytest

from idmpc.nmpc import ExtendedKalmanFilter, NMPCSettings, make_controller
from idmpc.nmpc.estimate import input_disturbance_plant
from idmpc.plants import reaction_wheel_pendulum
from idmpc.sim.nonlinear import simulate_mpc

TARGET = np.array([np.pi, 0.0, 0.0, 0.0])
MODEL = reaction_wheel_pendulum()
TRUE = MODEL.with_parameters(J=MODEL.parameters["J"] * 1.05, k=MODEL.parameters["k"] * 0.95)


def _run(engine, disturbance, input_weight=0.1, steps=1000):
    s = NMPCSettings(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[input_weight],
                     target=TARGET, wrap=(0,))
    ctrl = make_controller(MODEL, s, engine=engine)
    ekf = ExtendedKalmanFilter(MODEL, 0.02, ["theta_p", "theta_r"], 1e-9, compiled=False,
                               disturbance=disturbance)
    return simulate_mpc(MODEL, ctrl, np.array([np.pi - 0.2, 0, 0, 0]), steps, true_plant=TRUE,
                        estimator=ekf, input_disturbance=[0.3], seed=1)


@pytest.mark.parametrize("engine", ["kernel", "osqp"])
def test_input_disturbance_estimate_removes_the_offset(engine):
    run = _run(engine, "input")
    assert run.steady_state_offset(TARGET, wrap=(0,))[0] < 1e-6
    # the constant disturbance the plant sees: k_true (u + 0.3) = k_model (u + d̂) at rest
    assert run.d_hat[-1, 0] == pytest.approx(0.3, abs=1e-4)
    plain = _run(engine, "none")
    assert plain.steady_state_offset(TARGET, wrap=(0,))[0] > 1e-5     # without it: an offset


def test_offset_free_for_any_input_weight():
    for weight in (1e-3, 1.0):
        assert _run("kernel", "input", input_weight=weight).steady_state_offset(TARGET, wrap=(0,))[0] < 1e-6


def test_the_augmented_model():
    aug = input_disturbance_plant(MODEL)
    assert aug.states[-1] == "d_current" and aug.n == 5
    x = np.array([1.0, 0.2, 0.0, 3.0, 0.5])
    np.testing.assert_allclose(aug(x, [1.5]), [*MODEL(x[:4], [2.0]), 0.0], rtol=1e-14)


def test_scenario_keys_and_their_errors():
    from idmpc.scenario.base import ScenarioError
    from idmpc.scenario.kinds import load_mpc_scenario

    base = {"estimator.kind": "ekf", "estimator.measured": ["theta_p", "theta_r"],
            "simulation.measurement_noise": [1e-3, 1e-3]}
    sc = load_mpc_scenario("pendulum-balance", overrides={**base, "estimator.disturbance": "input",
                                                          "disturbance.input": [0.3]})
    ekf = sc.estimator_for(MODEL)
    assert ekf.disturbance == "input" and ekf.plant.n == 5 and sc.disturbance.input == (0.3,)
    with pytest.raises(ScenarioError, match="disturbance.input: must have 1 entries"):
        load_mpc_scenario("pendulum-balance", overrides={"disturbance.input": [0.1, 0.2]})
    with pytest.raises(ScenarioError, match="estimator.disturbance: needs kind = 'ekf' or 'ukf'"):
        load_mpc_scenario("pendulum-balance", overrides={"estimator.disturbance": "input"})
    with pytest.raises(ScenarioError, match="estimator.disturbance: must be 'none' or 'input'"):
        load_mpc_scenario("pendulum-balance", overrides={**base, "estimator.disturbance": "output"})
