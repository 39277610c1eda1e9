"""Outputs that read the input, y = h(x, u) (a direct feedthrough): a DC motor measured by its
encoder and its armature current i = (v − K ω)/R.

Independent truths:
* the current is linear in (x, u), so an output cost on it is the stage cost with the
  weights Q + Cᵀ W C, R + Dᵀ W D and the cross weight Cᵀ W D, and an output bound on it is
  the general row lower ≤ C x + D u ≤ upper: the same QPs, so the same closed loops, on
  every engine;
* a nonlinear output (the electrical power v i) bounded: the QP engines' linearization
  along the plan against IPOPT holding h itself;
* the unscented transform is exact for a linear map: the UKF's correction equals the EKF's;
* the identification recovers the parameters within their standard errors from records
  whose rows pair y(t) with u(t).
"""

from __future__ import annotations

import numpy as np
import pytest

import idmpc
from idmpc.errors import InputError, InputTypeError, UnsupportedError
from idmpc.nmpc import IpoptMPC
from idmpc.nmpc.ctarget.build import c_compiler
from idmpc.nmpc.engines import make_controller

K, R, B_VISC, J = 0.13, 1.7, 1e-3, 2e-3
C_I = np.array([[0.0, -K / R]])      # i = C x + D v
D_I = np.array([[1.0 / R]])
ENGINES = ["osqp", pytest.param("c", marks=pytest.mark.skipif(c_compiler() is None, reason="no C compiler"))]


def _motor(output=None, **kw):
    def rhs(x, u, p):
        i = (u[0] - p["K"] * x[1]) / p["R"]
        return [x[1], (p["K"] * i - p["b"] * x[1]) / p["J"]]

    def sensors(x, u, p):          # the encoder and the armature current at the voltage applied
        return [x[0], (u[0] - p["K"] * x[1]) / p["R"]]

    return idmpc.Plant("feedthrough_motor", ("theta", "omega"), ("v",), rhs,
                       {"K": K, "R": R, "b": B_VISC, "J": J}, ((-12.0,), (12.0,)), x_scale=(1.0, 50.0),
                       output=output or sensors, **kw)


BASE = {"Ts": 0.02, "horizon": 30, "target": [1.0, 0.0], "Q": np.diag([10.0, 0.0]), "R": np.array([[1e-3]])}


def _loop(plant, settings, engine, steps=60, x0=(0.0, 0.0)):
    ctl = IpoptMPC(plant, settings) if engine == "ipopt" else make_controller(plant, settings, engine)
    return idmpc.simulate_mpc(plant, ctl, x0, steps)


def test_a_plant_knows_whether_its_outputs_read_the_input():
    p = _motor(outputs=("theta", "current"), output_units=("rad", "A"))
    assert p.output_reads_input and p.ny == 2
    x = np.array([[0.3, 20.0], [0.4, 30.0], [0.5, 10.0]])
    u = np.array([[6.0], [-3.0]])
    y = p.output_trajectory(x, u)         # the last state reads the last input, held
    np.testing.assert_allclose(y[:, 1], (np.array([6.0, -3.0, -3.0]) - K * x[:, 1]) / R, rtol=1e-14)
    assert not _motor(output=lambda x, p: [x[0]]).output_reads_input
    with pytest.raises(InputTypeError, match="output must be output\\(x, p\\) or output\\(x, u, p\\)") as err:
        _motor(output=lambda x: [x[0]])
    assert err.value.field == "output"
    with pytest.raises(InputError, match="h\\(x, u\\) needs u"):
        p.h(np.zeros(2))


@pytest.mark.parametrize("engine", [*ENGINES, "ipopt"])
def test_an_output_cost_on_a_feedthrough_is_the_cross_weighted_stage_cost(engine):
    w = 0.7
    out = idmpc.NMPCSettings(**BASE, terminal="none", output_weight=[0.0, w],
                             output_reference=lambda t: [0.0, 0.0])
    b = {**BASE, "Q": BASE["Q"] + w**2 * C_I.T @ C_I, "R": BASE["R"] + w**2 * D_I.T @ D_I}
    cross = idmpc.NMPCSettings(**b, terminal="none", S=w**2 * C_I.T @ D_I)
    plant = _motor()
    r_out, r_cross = _loop(plant, out, engine), _loop(plant, cross, engine)
    free = _loop(plant, idmpc.NMPCSettings(**BASE, terminal="none"), engine)
    assert np.max(np.abs(free.u - r_cross.u)) > 1.0          # the current's cost moves the inputs
    tol = {"osqp": 1e-6, "c": 1e-9, "ipopt": 1e-6}[engine]
    np.testing.assert_allclose(r_out.u, r_cross.u, atol=tol * 12)
    np.testing.assert_allclose(r_out.x, r_cross.x, atol=tol * 50)


@pytest.mark.parametrize("engine", [*ENGINES, "ipopt"])
def test_a_current_limit_is_an_output_bound_that_reads_the_input(engine):
    imax = 1.5
    plant = _motor()
    lim = idmpc.NMPCSettings(**BASE, output_bounds=([-np.inf, -imax], [np.inf, imax]),
                             state_bound_penalty="hard")
    row = idmpc.NMPCSettings(**BASE, constraints=(C_I, D_I, [-imax], [imax]), state_bound_penalty="hard")
    r_lim, r_row = _loop(plant, lim, engine), _loop(plant, row, engine)
    tol = {"osqp": 1e-6, "c": 1e-9, "ipopt": 1e-6}[engine]
    np.testing.assert_allclose(r_lim.u, r_row.u, atol=tol * 12)
    i_lim = plant.output_trajectory(r_lim.x[:-1], r_lim.u)[:, 1]
    i_free = plant.output_trajectory(*(lambda r: (r.x[:-1], r.u))(_loop(plant, idmpc.NMPCSettings(**BASE),
                                                                           engine)))[:, 1]
    assert np.max(np.abs(i_free)) > 3 * imax                  # unbounded, the start draws 8 A
    # at every sample the current the input draws is within the limit (OSQP: its tolerance)
    assert np.max(np.abs(i_lim)) <= imax + (1e-4 if engine == "osqp" else 1e-7)
    assert np.max(np.abs(i_lim)) >= imax - 1e-3               # and the limit is what acts


def _power(x, u, p):        # the electrical power the motor draws [W]: nonlinear in u
    return [x[0], u[0] * (u[0] - p["K"] * x[1]) / p["R"]]


@pytest.mark.skipif(c_compiler() is None, reason="no C compiler")
def test_a_nonlinear_feedthrough_bound_holds_as_ipopt_holds_it():
    pmax = 4.0
    plant = _motor(output=_power)
    s = idmpc.NMPCSettings(**BASE, output_bounds=([-np.inf, -np.inf], [np.inf, pmax]),
                           state_bound_penalty="hard", iterations=3)
    # from a spinning start: at rest (v = 0, ω = 0) ∂p/∂v = 0, and the first plan's linearized
    # power could not see the bound (IPOPT, on h itself, can)
    x0 = (0.0, -30.0)
    r_c, r_ip = _loop(plant, s, "c", 80, x0), _loop(plant, s, "ipopt", 80, x0)
    p_c = plant.output_trajectory(r_c.x[:-1], r_c.u)[:, 1]
    p_ip = plant.output_trajectory(r_ip.x[:-1], r_ip.u)[:, 1]
    free = _loop(plant, idmpc.NMPCSettings(**BASE), "c", 80, x0)
    assert plant.output_trajectory(free.x[:-1], free.u)[:, 1].max() > 5 * pmax
    assert p_ip.max() <= pmax + 1e-6
    # the linearized bound holds where the plan has converged: on the warm samples to the
    # solver's precision; the cold first sample's three SQP iterations from v = 0 come close
    assert p_c[1:].max() <= pmax * (1 + 1e-6), p_c.max()
    assert p_c[0] <= pmax * 1.05
    assert p_c.max() >= pmax * 0.99                          # (the bound acts)
    np.testing.assert_allclose(r_c.x[:, 0], r_ip.x[:, 0], atol=1e-2)


def test_the_filters_read_the_acting_input_in_their_correction():
    plant = _motor()
    sigma = (1e-3, 0.01)
    ekf = idmpc.ExtendedKalmanFilter(plant, 0.02, "output", sigma, compiled=False)
    ukf = idmpc.UnscentedKalmanFilter(plant, 0.02, "output", sigma)
    prior = ekf.initial_state([0.2, 10.0], np.diag([0.05**2, 4.0**2]))
    y = np.array([0.21, (5.0 - K * 12.0) / R])               # ω = 12 read through the current
    e, uk = ekf.correct(prior, y, [5.0]), ukf.correct(prior, y, [5.0])
    np.testing.assert_allclose(uk.x, e.x, rtol=1e-10)        # h linear: the same correction
    np.testing.assert_allclose(uk.P, e.P, rtol=1e-8, atol=1e-14)
    assert abs(e.x[1] - 12.0) < 0.5                          # and it reads ω off the current at v = 5
    # in the loop the sensor is read at the input acting (the update's u_prev)
    rng = np.random.default_rng(3)
    x, est, u, err = np.array([0.0, 0.0]), ekf.initial_state([0.0, 0.0]), np.zeros(1), []
    F = idmpc.nmpc.discretize.rk4_function(plant, 0.02, 10)
    for k in range(300):
        y = ekf.measure(x, rng, u)
        est = ekf.update(est, u, y)
        err.append((est.x - x) / np.sqrt(np.diag(est.P)))
        u = np.array([6.0 * np.sin(0.05 * k)])
        x = np.asarray(F(x, u)).ravel()
    z = np.abs(np.array(err[50:]))
    assert np.mean(z < 3) > 0.95, np.mean(z < 3, axis=0)     # consistent: within 3σ of its own P


def test_identification_reads_the_records_input_in_the_same_row():
    plant = _motor(outputs=("theta", "current"), output_noise=(2e-3, 0.02))
    rng = np.random.default_rng(7)
    u = 6.0 * np.sign(rng.standard_normal(40)).repeat(10)[:, None]
    truth = idmpc.PlantModel(plant, ("K", "R", "b"), Ts=0.02, measured="output")
    y = truth.simulate(u) + np.array([2e-3, 0.02]) * rng.standard_normal((400, 2))
    np.testing.assert_allclose(y[0, 1], u[0, 0] / R, atol=0.1)    # at rest: i(0) = v(0)/R
    start = idmpc.PlantModel(plant.with_parameters(K=0.1, R=2.2, b=2e-3), ("K", "R", "b"), Ts=0.02,
                             measured="output")
    est = idmpc.identify_plant(start, u, y)
    se = np.sqrt(np.diag(est.covariance))
    assert np.all(np.abs(est.theta - [K, R, B_VISC]) <= 3 * se), (est.theta, se)


def test_the_excitation_mpc_refuses_outputs_that_read_the_input():
    from idmpc.control.plant_excitation_functions import ExcitationFunctions

    model = idmpc.PlantModel(_motor(), ("K", "R"), Ts=0.02, measured="output")
    with pytest.raises(UnsupportedError, match="read the input") as err:
        ExcitationFunctions(model, 10, 2)
    assert err.value.field == "model.measured"


@pytest.mark.slow           # (compiles a numba kernel: about 40 s)
@pytest.mark.skipif(c_compiler() is None, reason="no C compiler")
def test_numbas_engine_runs_the_feedthrough_as_the_c_engine():
    plant = _motor(output=_power)
    s = idmpc.NMPCSettings(**BASE, output_bounds=([-np.inf, -np.inf], [np.inf, 4.0]), state_bound_penalty="hard",
                           output_weight=[0.0, 0.3], output_reference=lambda t: [0.0, 0.0], iterations=2)
    r_c, r_k = _loop(plant, s, "c", 60, (0.0, -30.0)), _loop(plant, s, "kernel", 60, (0.0, -30.0))
    np.testing.assert_allclose(r_k.u, r_c.u, atol=1e-10)
    np.testing.assert_allclose(r_k.x, r_c.x, atol=1e-10)
