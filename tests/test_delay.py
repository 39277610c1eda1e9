"""Input delays in the MPC (idmpc.nmpc.delay): compensated by prediction.

Independent truth: the delayed closed loop under the compensating controller is the
undelayed closed loop, D samples later, started from where the inputs in flight take the
plant. With the truth integrated by the controller's own discretization this holds to
rounding, whatever the engine (it is a property of the loop, not of the QP).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from idmpc import NMPCSettings, Plant, make_controller, simulate_mpc
from idmpc.errors import InputError
from idmpc.nmpc.discretize import rk4_function


def _two_pendulums():
    """Two damped pendulums, each driven by its own torque (two inputs: per-input delays)."""
    def dynamics(x, u, p):
        return [x[1], -9.81 * ca.sin(x[0]) - 0.2 * x[1] + u[0],
                x[3], -4.0 * ca.sin(x[2]) - 0.1 * x[3] + u[1] + 0.3 * x[0]]

    return Plant("two_pendulums", ("a", "da", "b", "db"), ("ta", "tb"), dynamics, {},
                 ((-6.0, -6.0), (6.0, 6.0)))


def _settings(**kw):
    return NMPCSettings(Ts=0.05, horizon=15, state_weight=[4.0, 0.3, 4.0, 0.3], input_weight=[0.2, 0.2],
                        target=[0.5, 0.0, -0.4, 0.0], jit=False, **kw)


@pytest.mark.parametrize("delay", [(2, 2), (1, 3)])
def test_the_delayed_loop_is_the_undelayed_loop_later(delay):
    plant, K = _two_pendulums(), 60
    D = max(delay)
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    s = _settings()
    # the delayed plant under the compensating controller (truth: the controller's own RK4)
    delayed = simulate_mpc(plant, make_controller(plant, _settings(delay=delay), "osqp"), x0, K,
                           substeps=s.substeps, input_delay=delay)
    # the undelayed plant under the plain engine, from where D samples of zero input take x0
    F = rk4_function(plant, s.Ts, s.substeps)
    start = x0
    for _ in range(D):
        start = np.asarray(F(start, np.zeros(2))).ravel()
    plain = simulate_mpc(plant, make_controller(plant, s, "osqp"), start, K - D, substeps=s.substeps)
    np.testing.assert_allclose(delayed.x[D:], plain.x, atol=1e-12, rtol=0)
    # each channel sends its decision D − d_j samples late: it acts D after it was decided
    for j, d in enumerate(delay):
        np.testing.assert_allclose(delayed.u[D - d:K - d, j], plain.u[:, j], atol=1e-12, rtol=0)


def test_an_uncompensated_delay_costs_more_than_a_compensated_one():
    """The controller that ignores a 4-sample delay on the same delayed plant does worse
    (its closed-loop cost higher) than the one that compensates it."""
    plant, K, delay = _two_pendulums(), 80, (4, 4)
    x0 = np.zeros(4)
    s = _settings()
    aware = simulate_mpc(plant, make_controller(plant, _settings(delay=delay), "osqp"), x0, K,
                         input_delay=delay, on_failure="return")
    blind = simulate_mpc(plant, make_controller(plant, s, "osqp"), x0, K, input_delay=delay,
                         on_failure="return")
    assert aware.status.value == "completed"
    assert aware.closed_loop_cost < blind.closed_loop_cost, (aware.closed_loop_cost, blind.closed_loop_cost)
    assert np.max(np.abs(np.diff(aware.x[-10:], axis=0))) < 1e-3      # settled (where the undelayed loop does)


def test_an_engine_refuses_settings_with_a_delay_it_cannot_model():
    from idmpc.nmpc.slmpc import SLMPC

    plant = _two_pendulums()
    with pytest.raises(InputError, match="make_controller") as err:
        SLMPC(plant, _settings(delay=2))
    assert err.value.field == "delay"
    with pytest.raises(InputError, match="one number or 2"):
        make_controller(plant, _settings(delay=(1, 2, 3)), "osqp")
    with pytest.raises(InputError, match="input_delay must be one number or 2"):
        simulate_mpc(plant, make_controller(plant, _settings(), "osqp"), np.zeros(4), 3, input_delay=(1, 2, 3))


def test_a_scenarios_delay_reaches_the_controller_and_the_simulated_plant():
    """mpc.delay (an NMPCSettings field, so a key of [mpc]) makes the controller compensate
    it; the simulated plant has the delay its model says unless simulation.input_delay
    says otherwise."""
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.studies.mpc import run_mpc

    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.delay": 2, "mpc.engine": "osqp"})
    assert sc.mpc.settings.delay == (2,) and sc.true_delay() == (2,)
    res = run_mpc(sc, steps=20)
    assert res.ok and res.summary["scenario"]["mpc"]["delay"] == [2]
    assert "compensated by prediction" in res.summary["engine_note"]
    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.delay": 2, "simulation.input_delay": [0]})
    assert sc.true_delay() == (0,)
    with pytest.raises(InputError, match="simulation.input_delay"):
        load_mpc_scenario("pendulum-balance", overrides={"simulation.input_delay": [1, 2]})
    with pytest.raises(InputError, match="mpc.delay"):
        load_mpc_scenario("pendulum-balance", overrides={"mpc.delay": -1})


def test_an_identified_models_delay_reaches_the_controller_not_the_simulated_plant():
    """idmpc mpc --model: the controller takes the model's input delays (it ignored them
    before), the simulated plant keeps the scenario's."""
    import idmpc
    from idmpc.identification.estimate import Estimate
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.studies.mpc import with_identified_model

    pendulum = idmpc.get_plant("reaction_wheel_pendulum")
    model = idmpc.PlantModel(pendulum, ("J",), Ts=0.02, measured=("theta_p", "theta_r"), delay=2)
    est = Estimate(model, np.array([pendulum.parameters["J"]]), 1e-6, np.eye(1), np.eye(1) * 1e-12, 100, 0.0,
                   "oe", 1)
    sc = with_identified_model(load_mpc_scenario("pendulum-balance"), est)
    assert sc.mpc.settings.delay == (2,) and sc.true_delay() == (0,)


def test_the_wrapper_says_which_input_acts_now():
    """acting(state): the input decided D samples ago, what the delayed plant applies now
    (an estimator in a loop of one's own is updated with it)."""
    plant, delay = _two_pendulums(), (1, 3)
    ctrl = make_controller(plant, _settings(delay=delay), "osqp")
    state, x, sent = ctrl.initial_state(np.zeros(4)), np.zeros(4), []
    for k in range(6):
        acting = ctrl.acting(state)
        expect = [sent[k - d][j] if k >= d else 0.0 for j, d in enumerate(delay)]
        np.testing.assert_allclose(acting, expect, atol=0)
        u, state, _ = ctrl.step(state, x)
        sent.append(u)


def test_the_wrapper_refuses_what_its_engine_refuses():
    """A measurement of the wrong size or with a NaN reaches the engine as it is: the same
    error as without a delay, never a CasADi traceback from the prediction."""
    plant = _two_pendulums()
    plain, delayed = (make_controller(plant, _settings(**kw), "osqp") for kw in ({}, {"delay": 2}))
    for bad in (np.zeros(3), np.array([np.nan, 0.0, 0.0, 0.0])):
        errors = []
        for ctrl in (plain, delayed):
            with pytest.raises(InputError) as err:
                ctrl.step(ctrl.initial_state(np.zeros(4)), bad)
            errors.append(type(err.value))
        assert errors[0] is errors[1]
