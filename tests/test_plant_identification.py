"""Physical parameters of nonlinear plants: information by forward sensitivities and
output-error identification (the first half of designing experiments for a plant's MPC)."""

import dataclasses

import numpy as np
import pytest

import idmpc
from idmpc.errors import DimensionError, IdentifiabilityError, InputError
from idmpc.identification.plant import PlantModel, plant_information
from idmpc.identification.plant_fit import identify_plant
from idmpc.models.greybox import GreyBoxModel
from idmpc.plants import Plant, reaction_wheel_pendulum


def _msd(x, u, p):
    return [x[1], -(p["k"] / p["m"]) * x[0] - (p["c"] / p["m"]) * x[1] + u[0] / p["m"]]


def _msd_continuous(th):
    k, c = th[0], th[1]
    z = 0 * th[0]     # complex-step safe
    return (np.array([[z, 1 + z], [-k, -c]]), np.array([[z], [1 + z]]), np.array([[1.0, 0.0]]),
            np.zeros((1, 1)))


MSD = Plant("mass_spring_damper", ("pos", "vel"), ("force",), _msd, {"k": 4.0, "c": 0.6, "m": 1.0})


def test_a_linear_plant_has_the_linear_engines_information():
    """The same mass–spring–damper as a nonlinear Plant (RK4, AD sensitivities) and as a
    grey-box linear model (exact ZOH, Van Loan sensitivities): equal information, 1e-6."""
    pm = PlantModel(MSD, ("k", "c"), Ts=0.1, measured=("pos",), substeps=64)
    gb = GreyBoxModel(_msd_continuous, np.array([4.0, 0.6]), ("k", "c"), 0.1)
    u = idmpc.prbs(500, amplitude=1.0, seed=2).values
    _, J = gb.residual_jacobian(gb.simulate(u), u)
    np.testing.assert_allclose(plant_information(pm, u), J.T @ J / u.size, rtol=1e-6)
    np.testing.assert_allclose(pm.simulate(u)[:, 0], gb.simulate(u), atol=1e-9)


def test_confidence_ellipsoid_covers_at_alpha():
    """200 experiments: θ₀ in the 95 % ellipsoid of θ̂ within 3 binomial standard errors."""
    pm = PlantModel(MSD, ("k", "c"), Ts=0.1, measured=("pos",))
    u = idmpc.prbs(300, amplitude=1.0, seed=2).values
    y0 = pm.simulate(u)[:, 0]
    rng = np.random.default_rng(1)
    runs, hits, lam = 200, 0, []
    for _ in range(runs):
        est = identify_plant(pm, u, y0 + 0.05 * rng.standard_normal(u.size), n_starts=0, criterion="output-error")
        hits += bool(est.ellipsoid(0.95).contains(pm.theta))
        lam.append(est.lambda_hat)
    assert abs(hits / runs - 0.95) <= 3 * np.sqrt(0.95 * 0.05 / runs)
    assert np.mean(lam) == pytest.approx(0.05**2, rel=0.05)


def test_pendulum_parameters_from_the_angles():
    """The reaction-wheel pendulum's dynamics see m g l/J, k/J and k/J_r: (J, J_r, k) with m, g,
    l known are identifiable from the two encoder angles, (m, l) are not (only m·l enters)."""
    rwp = reaction_wheel_pendulum()
    pm = PlantModel(rwp, ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r"))
    N = 500
    w = 2 * np.pi * np.arange(3, 40, 4) / N          # a zero-mean multisine: the wheel stays near
    u = idmpc.multisine(N, w, np.full(w.size, 0.25 / w.size), period=N).values
    rng = np.random.default_rng(0)
    Y = pm.simulate(u) + 1e-3 * rng.standard_normal((N, 2))
    # a prior 10 % off converges from its own start (the output-error basin of this experiment is
    # about ±10 %: from 30 % off, one random start in five reaches it — hence several starts)
    start = pm.with_theta(pm.theta * np.array([1.1, 0.9, 1.1]))
    est = identify_plant(start, u, Y, n_starts=0)
    assert np.all(np.abs(est.theta - pm.theta) < 4 * est.std)
    assert np.all(est.std / pm.theta < 0.01)
    with pytest.raises(IdentifiabilityError, match=r"\(\+1 m, -1 l\)"):
        identify_plant(PlantModel(rwp, ("m", "l"), Ts=0.02, measured=("theta_p", "theta_r")), u, Y)


def test_upright_pendulum_in_closed_loop():
    """Unstable upright: the experiment runs under a fixed stabilizing state feedback
    u = r − K (x − x_op); the predictor simulates the same loop."""
    import scipy.linalg as sl
    from scipy.signal import cont2discrete

    rwp = reaction_wheel_pendulum()
    xop = np.array([np.pi, 0.0, 0.0, 0.0])
    p = rwp.parameters
    a, b, c = p["m"] * p["g"] * p["l"] / p["J"], p["k"] / p["J"], p["k"] / p["Jr"]
    A = np.array([[0, 1, 0, 0], [a, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0.0]])   # linearized upright
    B = np.array([[0], [-b], [0], [c]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 0.02)
    Q, R = np.diag([100.0, 1.0, 1e-3, 1e-3]), np.array([[1.0]])
    P = sl.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    pm = PlantModel(rwp, ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r"), x0=xop,
                    feedback=(K, xop))
    r = 0.3 * idmpc.prbs(500, seed=4).values
    Y, _, U = pm.simulate(r, jacobian=True)
    assert np.max(np.abs(Y[:, 0] - np.pi)) < 0.5                 # held upright
    assert np.max(np.abs(U)) < 8.0 and np.max(np.abs(U[:, 0] - r)) > 0   # the loop's input, in range
    assert np.all(np.isfinite(plant_information(pm, r)))
    rng = np.random.default_rng(2)
    est = identify_plant(pm, r, Y + 1e-3 * rng.standard_normal(Y.shape), n_starts=0)
    assert np.all(np.abs(est.theta - pm.theta) < 4 * est.std)


def test_plant_model_errors():
    with pytest.raises(InputError, match="free must name distinct parameters"):
        PlantModel(MSD, ("q",), Ts=0.1, measured=("pos",))
    with pytest.raises(InputError, match="unknown states"):
        PlantModel(MSD, ("k",), Ts=0.1, measured=("angle",))
    with pytest.raises(InputError, match="no output map"):
        PlantModel(MSD, ("k",), Ts=0.1)
    pm = PlantModel(MSD, ("k",), Ts=0.1, measured=("pos",))
    with pytest.raises(DimensionError, match="y must have shape"):
        identify_plant(pm, np.ones(50), np.ones((50, 2)))


def test_operating_input_is_added_and_reported_as_a_deviation():
    """A tank held at its levels by pumps at v⁰: the model's input is the deviation from u_op.
    Independent truth: the plant's own RK4 integration of u_op + u from x_op."""
    from idmpc.plants.quadtank import quadtank_equilibrium

    plant = idmpc.quadruple_tank()
    v0 = np.array([3.0, 3.0])
    x_op = quadtank_equilibrium(plant.parameters, v0)
    model = idmpc.PlantModel(plant, ("gamma1", "gamma2"), Ts=5.0, measured=("h1", "h2"),
                             x0=tuple(x_op), u_op=tuple(v0), substeps=4)
    np.testing.assert_allclose(model.simulate(np.zeros((30, 2))), np.tile(x_op[:2], (30, 1)), atol=1e-9)
    du = 0.2 * np.random.default_rng(0).standard_normal((40, 2))
    y, _, applied = model.simulate(du, jacobian=True)
    np.testing.assert_allclose(applied, du, atol=1e-15)
    x, h = x_op.copy(), 5.0 / 4
    for t in range(40):
        np.testing.assert_allclose(y[t], x[:2], rtol=1e-12)
        u = v0 + du[t]
        for _ in range(4):
            k1 = np.asarray(plant(x, u), float)
            k2 = np.asarray(plant(x + h / 2 * k1, u), float)
            k3 = np.asarray(plant(x + h / 2 * k2, u), float)
            k4 = np.asarray(plant(x + h * k3, u), float)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    lower, upper = model.excitation_bounds
    np.testing.assert_allclose(lower, -v0)
    np.testing.assert_allclose(upper, 10.0 - v0)


def test_an_operating_point_off_equilibrium_is_named():
    from idmpc.scenario import ScenarioError, load_scenario

    with pytest.raises(ScenarioError) as err:
        load_scenario("quadtank-id", overrides={"experiment.u_op": [3.0, 3.5]})
    assert err.value.field == "experiment.x_op"
    with pytest.raises(ScenarioError) as err:
        load_scenario("quadtank-id", overrides={"experiment.u_op": [3.0]})
    assert err.value.field == "experiment.u_op"


def _tank_record(x_true, N=300, seed=0):
    from idmpc.plants.quadtank import quadtank_equilibrium

    plant = idmpc.quadruple_tank()
    v0 = np.array([3.0, 3.0])
    x_op = quadtank_equilibrium(plant.parameters, v0)
    rng = np.random.default_rng(seed)
    du = 0.3 * np.sign(rng.standard_normal((N // 10, 2))).repeat(10, axis=0)
    truth = idmpc.PlantModel(plant, ("gamma1", "gamma2"), Ts=5.0, measured=("h1", "h2"),
                             x0=tuple(x_true), u_op=tuple(v0), noise_std=(0.05, 0.05))
    y = truth.simulate(du) + 0.05 * rng.standard_normal((N, 2))
    return plant, x_op, v0, du, y, truth.theta


def test_initial_state_estimated_with_the_parameters():
    """A record that starts away from the operating point (the rig was not at rest): with the
    initial state estimated, θ̂ lies within 4σ of the truth and x̂(0) recovers the start; taking
    the operating point as the start instead biases θ̂ by many σ."""
    from idmpc.plants.quadtank import quadtank_equilibrium

    plant = idmpc.quadruple_tank()
    x_op = quadtank_equilibrium(plant.parameters, [3.0, 3.0])
    x_true = x_op + np.array([0.6, -0.4, 1.2, -0.5])
    plant, x_op, v0, du, y, theta = _tank_record(x_true)
    start = plant.with_parameters(gamma1=0.66, gamma2=0.63)
    model = idmpc.PlantModel(start, ("gamma1", "gamma2"), Ts=5.0, measured=("h1", "h2"), x0=tuple(x_op),
                             u_op=tuple(v0), noise_std=(0.05, 0.05))
    est = identify_plant(model, du, y, x0="estimate", n_starts=0)
    sd = np.sqrt(np.diag(est.covariance))
    assert np.all(np.abs(est.theta - theta) <= 4 * sd), (est.theta, theta, sd)
    np.testing.assert_allclose(est.model.x0, x_true, atol=0.1)
    wrong = identify_plant(model, du, y, x0="given", n_starts=0)
    assert np.max(np.abs(wrong.theta - theta) / sd) > 8
    # the measured levels known, the upper tanks' levels estimated
    known = dataclasses.replace(model, x0=tuple(np.concatenate([x_true[:2], x_op[2:]])))
    part = identify_plant(known, du, y, x0=["h3", "h4"], n_starts=0)
    assert np.all(np.abs(part.theta - theta) <= 4 * np.sqrt(np.diag(part.covariance)))
    with pytest.raises(InputError) as err:
        identify_plant(model, du, y, x0=["h9"])
    assert err.value.field == "x0"


def test_validation_record_simulated_from_its_own_fitted_start():
    """The benchmarks' protocol: x̂(0) from the first 20 samples of a record the model was not
    fitted on, the error over the rest. With the true θ the RMS error is the sensor noise
    (σ = 0.05 cm, within the sample's spread); a model 5 % off in γ1 is visibly worse."""
    from idmpc.identification.plant_fit import validate_plant
    from idmpc.plants.quadtank import quadtank_equilibrium

    plant = idmpc.quadruple_tank()
    x_op = quadtank_equilibrium(plant.parameters, [3.0, 3.0])
    x_true = x_op + np.array([-0.5, 0.3, 0.8, 0.6])
    plant, x_op, v0, du, y, theta = _tank_record(x_true, N=400, seed=3)
    model = idmpc.PlantModel(plant, ("gamma1", "gamma2"), Ts=5.0, measured=("h1", "h2"), x0=tuple(x_op),
                             u_op=tuple(v0), noise_std=(0.05, 0.05))
    v = validate_plant(model, du, y, window=20)
    np.testing.assert_allclose(v.x0, x_true, atol=0.15)
    assert np.all((v.rms > 0.05 * 0.85) & (v.rms < 0.05 * 1.15)), v.rms
    assert np.all(v.fit > 90)
    off = validate_plant(model.with_theta(theta * np.array([1.05, 1.0])), du, y, window=20)
    assert np.max(off.rms) > 2 * np.max(v.rms)
    # the residual tests: the truth's simulation error is white sensor noise, independent of
    # the pumps (each test accepts at 0.99); 5 % off in γ1 the error is a slow drift of the
    # levels — far from white (p ≈ 1e-64), though uncorrelated with the zero-mean pump steps
    assert np.all(v.independence_p >= 0.01) and np.all(v.whiteness_p >= 0.01), (v.independence_p, v.whiteness_p)
    assert np.max(off.whiteness_p) < 1e-20
    assert v.summary()["residual_tests"]["white"] and not off.summary()["residual_tests"]["white"]
    at_rest = validate_plant(model, du, y, window=20, x0="given")
    assert np.max(at_rest.rms) > np.max(v.rms)
    with pytest.raises(InputError) as err:
        validate_plant(model, du, y, window=400)
    assert err.value.field == "window"


def test_several_experiments_each_with_its_own_start():
    """Two records from different unknown starts: one θ̂, each record its own x̂(0); the pair
    determines θ better than either record alone (smaller σ), and θ̂ is within 4σ."""
    from idmpc.plants.quadtank import quadtank_equilibrium

    plant = idmpc.quadruple_tank()
    x_op = quadtank_equilibrium(plant.parameters, [3.0, 3.0])
    rec = [_tank_record(x_op + off, N=250, seed=s)
           for off, s in ((np.array([0.6, -0.4, 1.2, -0.5]), 4), (np.array([-0.8, 0.5, -0.6, 0.9]), 5))]
    plant, x_op, v0, _, _, theta = rec[0]
    model = idmpc.PlantModel(plant, ("gamma1", "gamma2"), Ts=5.0, measured=("h1", "h2"), x0=tuple(x_op),
                             u_op=tuple(v0), noise_std=(0.05, 0.05))
    both = identify_plant(model, [r[3] for r in rec], [r[4] for r in rec], x0="estimate", n_starts=0)
    one = identify_plant(model, rec[0][3], rec[0][4], x0="estimate", n_starts=0)
    sd = np.sqrt(np.diag(both.covariance))
    assert np.all(np.abs(both.theta - theta) <= 4 * sd)
    assert np.all(sd < np.sqrt(np.diag(one.covariance)))
    assert both.n_samples == 500
    with pytest.raises(DimensionError):
        identify_plant(model, [rec[0][3]], [rec[0][4], rec[1][4]], x0="estimate")
