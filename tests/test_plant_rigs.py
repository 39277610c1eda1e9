"""Simulated rigs with hard nonlinearities, identified from their files as a user would: a DC
motor with a dead zone and Coulomb friction measured by its encoder, and a two-tank cascade
whose upper tank overflows and whose level sensor saturates. Each: θ̂ within its reported
uncertainty, the simulation error on a fresh record at the sensor noise, and below the best
linear model's on the same data; the motor's uncertainty checked by Monte Carlo."""

import dataclasses
import json
import textwrap

import numpy as np
import pytest

import idmpc
from idmpc.identification.data import IOData
from idmpc.identification.plant_fit import identify_plant
from idmpc.plants.user import load_user_plant
from idmpc.studies.identify_plant_data import identify_plant_data

MOTOR = '''
import casadi as ca
import idmpc

def _rhs(x, u, p):
    v, w = u[0], x[1]
    # no torque inside the dead zone |v| ≤ δ; Coulomb friction, smoothed over ±0.5 rad/s
    drive = ca.if_else(v > p["delta"], v - p["delta"], ca.if_else(v < -p["delta"], v + p["delta"], 0))
    return [w, (p["K"] * drive - p["b"] * w - p["Fc"] * ca.tanh(w / 0.5)) / p["J"]]

plant = idmpc.Plant("motor", ("angle", "speed"), ("voltage",), _rhs,
                    {"K": 0.05, "b": 0.002, "Fc": 0.004, "delta": 0.8, "J": 1e-4}, ((-12.0,), (12.0,)),
                    x_scale=(10.0, 100.0), state_units=("rad", "rad/s"), input_units=("V",))
'''

TANKS = '''
import casadi as ca
import idmpc

H_MAX, SENSOR_MAX = 20.0, 16.0     # the upper tank spills over at 20 cm; its sensor reads ≤ 16 cm

def _rhs(x, u, p):
    q1 = p["a1"] * ca.sqrt(2 * p["g"] * ca.fmax(x[0], 0))
    q2 = p["a2"] * ca.sqrt(2 * p["g"] * ca.fmax(x[1], 0))
    net = (u[0] - q1) / p["A"]
    return [ca.if_else(ca.logic_and(x[0] >= H_MAX, net > 0), 0, net), (q1 - q2) / p["A"]]

def _sensors(x, p):
    return [ca.fmin(x[0], SENSOR_MAX), x[1]]

plant = idmpc.Plant("tanks", ("h1", "h2"), ("q",), _rhs, {"a1": 0.25, "a2": 0.2, "g": 981.0, "A": 30.0},
                    ((0.0,), (80.0,)), x_scale=(10.0, 10.0), output=_sensors)
'''


def _motor_record(truth, seed, N=1000, noise=0.005):
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-4, 4, N // 25), 25)[:, None]          # steps across the dead zone
    model = idmpc.PlantModel(truth, ("K", "b", "Fc", "delta"), Ts=0.01, measured=("angle",),
                             x0=(rng.uniform(-1, 1), 0.0))
    return IOData(u, model.simulate(u) + noise * rng.standard_normal((N, 1)), Ts=0.01,
                  input_name="voltage", output_name="angle")


def _tank_record(truth, seed, N=500, noise=0.05):
    rng = np.random.default_rng(seed)
    q = 30.0 + 22.0 * np.sign(rng.standard_normal(N // 25)).repeat(25)[:, None]   # drives h1 to the rim
    model = idmpc.PlantModel(truth, ("a1", "a2"), Ts=2.0, measured="output", x0=(12.0, 20.0))
    return IOData(q, model.simulate(q) + noise * rng.standard_normal((N, 2)), Ts=2.0,
                  input_name="q", output_name=("y1", "y2"))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rigs")
    (d / "motor.py").write_text(textwrap.dedent(MOTOR))
    (d / "tanks.py").write_text(textwrap.dedent(TANKS))
    return d


def test_motor_with_dead_zone_and_friction(files):
    truth = load_user_plant(files / "motor.py")
    est, val = _motor_record(truth, 1), _motor_record(truth, 2)
    prior = truth.with_parameters(K=0.07, b=0.0015, Fc=0.006, delta=0.5)     # 25–50 % off
    (files / "prior.py").write_text(textwrap.dedent(MOTOR).replace(
        '{"K": 0.05, "b": 0.002, "Fc": 0.004, "delta": 0.8', '{"K": 0.07, "b": 0.0015, "Fc": 0.006, "delta": 0.5'))
    assert load_user_plant(files / "prior.py").parameters == prior.parameters
    res = identify_plant_data(est, str(files / "prior.py"), ["K", "b", "Fc", "delta"], validation=val,
                              measured=("angle",), n_starts=0)
    e = res.estimate
    true = np.array([truth.parameters[n] for n in e.model.free])
    assert np.all(np.abs(e.theta - true) <= 4 * e.std), (e.theta, true, e.std)
    assert res.validation.rms[0] < 1.3 * 0.005                          # the encoder noise
    assert res.linear is not None and res.linear["rms"][0] > 10 * res.validation.rms[0]


def test_overflowing_tank_with_a_saturating_sensor(files):
    truth = load_user_plant(files / "tanks.py")
    est, val = _tank_record(truth, 1), _tank_record(truth, 2)
    assert np.mean(est.Y[:, 0] > 15.9) > 0.1                            # the sensor saturates often
    res = identify_plant_data(est, str(files / "tanks.py"), ["a1", "a2"], validation=val, x_op=(12.0, 20.0),
                              n_starts=2)
    e = res.estimate
    assert e.model.measured == "output"
    assert np.all(np.abs(e.theta - [0.25, 0.2]) <= 4 * e.std), (e.theta, e.std)
    assert np.all(res.validation.rms < 1.3 * 0.05), res.validation.rms
    assert np.all(res.linear["rms"] > 3 * res.validation.rms), (res.linear["rms"], res.validation.rms)
    # the default baselines, OE on the two levels (one multi-input model per output) among them
    fams = {row["family"].split("(")[0]: row for row in res.linear["families"]}
    assert set(fams) == {"ss", "arx", "oe"}, res.notes
    assert fams["oe"]["structure"].count("oe(") == 2
    assert all(np.all(row["rms"] > 3 * res.validation.rms) for row in fams.values())


@pytest.mark.slow
def test_motor_uncertainty_covers_the_truth(files):
    """200 records: each parameter within ±1.96 reported standard errors of the truth in 0.95 of
    them, within 3 binomial standard errors (measured 0.95, 0.95, 0.95, 0.925 over 40)."""
    truth = load_user_plant(files / "motor.py")
    runs, hits = 200, np.zeros(4)
    for k in range(runs):
        rec = _motor_record(truth, 100 + k)
        model = idmpc.PlantModel(truth, ("K", "b", "Fc", "delta"), Ts=0.01, measured=("angle",),
                                 x0=(0.0, 0.0))
        e = identify_plant(model, rec.U, rec.Y, n_starts=0, x0=["angle"], criterion="output-error")
        hits += np.abs(e.theta - model.theta) <= 1.96 * e.std
    assert np.all(np.abs(hits / runs - 0.95) <= 3 * np.sqrt(0.95 * 0.05 / runs)), hits / runs


def test_an_input_delay_is_identified_through(files):
    """The motor's voltage reaching it 4 samples late: the model with delay = 4 fits to the
    encoder noise with θ̂ within its uncertainty; without the delay, the fit is far worse and
    its simulation error fails the whiteness test."""
    from idmpc.identification.plant_fit import validate_plant

    truth = load_user_plant(files / "motor.py")
    late = idmpc.PlantModel(truth, ("K", "b", "Fc", "delta"), Ts=0.01, measured=("angle",), delay=4)
    rng = np.random.default_rng(7)
    u = np.repeat(rng.uniform(-4, 4, 40), 25)[:, None]
    y = late.simulate(u) + 0.005 * rng.standard_normal((u.shape[0], 1))
    est = identify_plant(late, u, y, n_starts=0, criterion="output-error")
    assert np.all(np.abs(est.theta - late.theta) <= 4 * est.std)
    assert np.sqrt(est.loss) < 1.3 * 0.005
    prompt = identify_plant(dataclasses.replace(late, delay=None), u, y, n_starts=0, criterion="output-error")
    assert prompt.loss > 10 * est.loss
    check = validate_plant(dataclasses.replace(prompt.model, delay=None), u, y, x0="given")
    assert check.whiteness_p[0] < 1e-6
    # validated with its delay, the late model simulates the record to the encoder noise
    # (the validation applies the delay once: twice, its error was that of an 8-sample lag)
    right = validate_plant(est.model, u, y, x0="given")
    assert right.rms[0] < 1.3 * 0.005 and right.rms[0] < check.rms[0] / 5
    with pytest.raises(idmpc.InputError, match="delay"):
        idmpc.PlantModel(truth, ("K",), Ts=0.01, measured=("angle",), delay=1.5)


def test_k_step_prediction_of_a_plant_model(files):
    """The EKF predictor: with no process noise (and so no gain) ŷ(t | t − k) is the
    simulation; for a model 30 % off in its gain the filter's corrections bring the 1-step
    error well under the simulation's, and it grows with k towards it."""
    from idmpc.identification.plant_fit import validate_plant
    from idmpc.identification.plant_predict import plant_prediction

    truth = load_user_plant(files / "motor.py")
    model = idmpc.PlantModel(truth, ("K", "b", "Fc", "delta"), Ts=0.01, measured=("angle",))
    rng = np.random.default_rng(11)
    u = np.repeat(rng.uniform(-4, 4, 24), 25)[:, None]
    y = model.simulate(u) + 0.005 * rng.standard_normal((u.shape[0], 1))
    quiet = plant_prediction(model, u, y, 5, process_noise=0.0, measurement_std=[0.005])
    assert np.max(np.abs(quiet[5:] - model.simulate(u)[5:])) <= 1e-9
    off = model.with_theta(model.theta * np.array([1.3, 1.0, 1.0, 1.0]))
    v1 = validate_plant(off, u, y, x0="given", horizon=1, measurement_std=[0.005])
    v10 = validate_plant(off, u, y, x0="given", horizon=10, measurement_std=[0.005])
    assert v1.prediction_rms[0] < 0.2 * v1.rms[0]
    assert v1.prediction_rms[0] < v10.prediction_rms[0] < v10.rms[0]
    assert v1.summary()["prediction"]["horizon"] == 1
    with pytest.raises(idmpc.InputError, match="horizon"):
        plant_prediction(model, u, y, u.shape[0])


def test_polynomial_baselines_of_a_single_channel_record(files):
    """oe/bj baselines beside ARX on the motor (one input, one output): each family at its
    best order by the validation fit, scored on the same samples, the physical model ahead of
    all; on a record of two outputs ARMAX (one A for every channel) is refused by name before
    any fitting."""
    truth = load_user_plant(files / "motor.py")
    est, val = _motor_record(truth, 1), _motor_record(truth, 2)
    res = identify_plant_data(est, truth, ["K", "b", "Fc", "delta"], validation=val, measured=("angle",),
                              n_starts=0, linear=("oe(nb=1:2,nf=1:2,nk=1)", "bj(nb=1,nc=1,nd=1,nf=1:2,nk=1)",
                                                  "arx(na=1:2,nb=1:2,nk=1)"), horizon=5)
    fams = {row["family"].split("(")[0]: row for row in res.linear["families"]}
    assert set(fams) == {"oe", "bj", "arx"}, res.notes
    for row in fams.values():
        assert np.all(np.isfinite(row["rms"])) and row["rms"][0] > 10 * res.validation.rms[0]
        assert row["prediction"]["horizon"] == 5 and np.isfinite(row["prediction"]["rms"][0])
    assert fams["oe"]["structure"].lower().startswith("oe")
    tanks = load_user_plant(files / "tanks.py")
    two = _tank_record(tanks, 1)
    with pytest.raises(idmpc.InputError, match="armax is single-channel only"):
        identify_plant_data(two, tanks, ["a1", "a2"], linear=("armax(na=1,nb=1,nc=1,nk=1)",))


def test_an_input_delay_is_estimated_by_the_fit_of_least_loss(files):
    """The motor 4 samples late: among 0 … 8 samples the fits' least loss is at 4, far below
    the others (the encoder noise against a misfit); identify_plant_data(delay="auto") then
    identifies θ with that delay; bad --delay values are named."""
    from idmpc.cli import main
    from idmpc.identification.plant_delay import estimate_plant_delay

    truth = load_user_plant(files / "motor.py")
    late = idmpc.PlantModel(truth, ("K", "b", "Fc", "delta"), Ts=0.01, measured=("angle",), delay=4)
    rng = np.random.default_rng(8)
    u = np.repeat(rng.uniform(-4, 4, 40), 25)[:, None]
    y = late.simulate(u) + 0.005 * rng.standard_normal((u.shape[0], 1))
    found = estimate_plant_delay(dataclasses.replace(late, delay=None), u, y, max_delay=8)
    assert found.delay == 4 and found.ratio > 5 and set(found.losses) == set(range(9))
    data = IOData(u, y, Ts=0.01, input_name="voltage", output_name="angle")
    res = identify_plant_data(data, truth, ["K", "b", "Fc", "delta"], measured=("angle",), n_starts=0,
                              x0="given", delay=("auto", 8), linear=None)
    assert res.estimate.model.delay == (4,) and res.to_dict()["delay_search"]["delay"] == 4
    assert np.all(np.abs(res.estimate.theta - late.theta) <= 4 * res.estimate.std)
    (files / "late.csv").write_text("t,voltage,angle\n" + "\n".join(
        f"{0.01 * k},{u[k, 0]},{y[k, 0]}" for k in range(u.shape[0])))
    for bad in ("auto:x", "auto:-1", "soon"):
        assert main(["identify", "--data", str(files / "late.csv"), "--u", "voltage", "--y", "angle",
                     "--plant", str(files / "motor.py"), "--free", "K", "--delay", bad, "--linear", "none",
                     "--out", str(files / "out_bad")]) == 2


def test_each_input_gets_its_own_delay(files):
    """Two inputs reaching a two-state plant 1 and 4 samples late: the common search can only
    pick one delay for both; the per-input search (coordinate descent from it) finds (1, 4),
    each delay vector fitted once; the CLI's auto-each reaches it, and a misspelt search is
    named rather than taken for "auto"."""
    from idmpc.cli import main
    from idmpc.identification.plant_delay import estimate_plant_delay

    truth = idmpc.Plant("mix", ("x1", "x2"), ("u1", "u2"),
                        lambda x, u, p: [-p["a"] * x[0] + u[0], -p["b"] * x[1] + 0.5 * x[0] + u[1]],
                        {"a": 1.0, "b": 2.0}, ((-10.0, -10.0), (10.0, 10.0)))
    late = idmpc.PlantModel(truth, ("a", "b"), Ts=0.1, measured=("x1", "x2"), delay=(1, 4))
    rng = np.random.default_rng(3)
    u = np.column_stack([np.repeat(rng.uniform(-2, 2, 30), 10), np.repeat(rng.uniform(-2, 2, 30), 10)])
    y = late.simulate(u) + 0.01 * rng.standard_normal((u.shape[0], 2))
    blind = dataclasses.replace(late, delay=None)
    common = estimate_plant_delay(blind, u, y, max_delay=5)
    assert isinstance(common.delay, int)        # (a compromise between the two)
    found = estimate_plant_delay(blind, u, y, max_delay=5, per_input=True)
    assert found.delay == (1, 4) and found.ratio > 2
    # the noise's variance (1e-4) against the common delay's misfit
    assert found.losses[(1, 4)] < 2e-4 < 10 * 2e-4 < common.losses[common.delay]
    # no delay vector fitted twice, and far fewer than the 36 of an exhaustive search
    assert all(isinstance(k, tuple) for k in found.losses) and len(found.losses) < 36
    best = found.losses[(1, 4)]
    assert all(v is None or v >= best for v in found.losses.values())
    (files / "mix.csv").write_text("t,u1,u2,x1,x2\n" + "\n".join(
        f"{0.1 * k},{u[k, 0]},{u[k, 1]},{y[k, 0]},{y[k, 1]}" for k in range(u.shape[0])))
    (files / "mix.py").write_text(
        "import idmpc\n"
        "plant = idmpc.Plant('mix', ('x1', 'x2'), ('u1', 'u2'), lambda x, u, p: [-p['a'] * x[0] + u[0], "
        "-p['b'] * x[1] + 0.5 * x[0] + u[1]], {'a': 1.0, 'b': 2.0}, ((-10.0, -10.0), (10.0, 10.0)))\n")
    base = ["identify", "--data", str(files / "mix.csv"), "--u", "u1,u2", "--y", "x1,x2", "--plant",
            str(files / "mix.py"), "--free", "a,b", "--linear", "none", "--starts", "0"]
    assert main([*base, "--delay", "auto-each:5", "--out", str(files / "mix_out")]) == 0
    res = json.loads((files / "mix_out" / "result.json").read_text())
    assert res["delay_search"]["delay"] == [1, 4]
    for bad in ("auto-eech", "autox", "auto-each:y"):
        assert main([*base, "--delay", bad, "--out", str(files / "mix_bad")]) == 2
