"""A nonlinear plant of one's own from measured files: `idmpc identify --data … --plant FILE`
estimates θ and the unknown initial state of a two-tank cascade driven far enough to be
nonlinear, validates it on a second record by the benchmarks' protocol (x̂(0) from a window,
RMS error in cm over the rest) and beats a linear state-space model of the same data there."""

import json
import textwrap

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.plants.user import load_user_plant
from idmpc.studies.identify_plant_data import identify_plant_data

CASCADE = '''
import casadi as ca
import idmpc

def _rhs(x, u, p):
    q1 = p["a1"] * ca.sqrt(2 * p["g"] * ca.fmax(x[0], 0))
    q2 = p["a2"] * ca.sqrt(2 * p["g"] * ca.fmax(x[1], 0))
    return [(u[0] - q1) / p["A"], (q1 - q2) / p["A"]]

plant = idmpc.Plant("cascade", ("h1", "h2"), ("q",), _rhs, {"a1": 0.25, "a2": 0.2, "g": 981.0, "A": 30.0},
                    ((0.0,), (80.0,)), x_scale=(10.0, 10.0))
'''
Q0, NOISE = 30.0, 0.05


def _record(truth, x_start, seed, N=500):
    rng = np.random.default_rng(seed)
    dq = 18.0 * np.sign(rng.standard_normal(N // 25)).repeat(25)[:, None]     # ±18 cm³/s around 30
    model = idmpc.PlantModel(truth, ("a1", "a2"), Ts=2.0, measured=("h1", "h2"), x0=tuple(x_start),
                             u_op=(Q0,))
    y = model.simulate(dq) + NOISE * rng.standard_normal((N, 2))
    return Q0 + dq, y


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig")
    (d / "cascade.py").write_text(textwrap.dedent(CASCADE))
    truth = load_user_plant(d / "cascade.py")
    g = truth.parameters["g"]
    x_op = np.array([(Q0 / 0.25) ** 2 / (2 * g), (Q0 / 0.2) ** 2 / (2 * g)])
    for name, start, seed in (("est", x_op + np.array([1.5, -2.0]), 1), ("val", x_op + np.array([-1.0, 1.2]), 2)):
        u, y = _record(truth, start, seed)
        t = 2.0 * np.arange(u.shape[0])
        np.savetxt(d / f"{name}.csv", np.column_stack([t, u, y]), delimiter=",", header="time,q,h1,h2",
                   comments="")
    return d, x_op


def test_plant_from_files_beats_the_linear_model_on_unseen_data(files):
    d, x_op = files
    out = d / "out"
    code = main(["identify", "--data", str(d / "est.csv"), "--validation", str(d / "val.csv"), "--u", "q",
                 "--y", "h1,h2", "--plant", str(d / "cascade.py"), "--free", "a1,a2", "--u-op", str(Q0),
                 "--x-op", ",".join(map(str, x_op)), "--starts", "2", "--out", str(out)])
    assert code == 0
    r = json.loads((out / "result.json").read_text())
    theta, std = np.array(r["theta"]), np.array(r["std"])
    assert np.all(np.abs(theta - [0.25, 0.2]) <= 4 * std), (theta, std)
    np.testing.assert_allclose(r["x0_estimate"], x_op + np.array([1.5, -2.0]), atol=0.2)
    rms = np.array(r["validation"]["rms"])
    assert np.all(rms < 1.3 * NOISE), rms                     # the sensor noise, nothing more
    st = r["starts"]                                           # θ₀ and 2 random starts
    assert 1 <= st["reached_best"] <= st["starts_converged"] <= 3
    losses = [m["loss"] for m in st["minima"]]
    assert losses == sorted(losses)
    lin = np.array(r["linear"]["rms"])
    assert np.all(lin > 2 * rms), (lin, rms)                   # the physics matters at ±18 cm³/s
    # 5-step-ahead predictions through the filter: also to the sensor noise, and beside them
    # the linear model's own predictor, scored on the same samples
    pred = r["validation"]["prediction"]
    assert pred["horizon"] == 5 and np.all(np.array(pred["rms"]) < 1.3 * NOISE), pred
    assert r["linear"]["prediction"]["horizon"] == 5 and len(r["linear"]["prediction"]["rms"]) == 2
    assert r["method"] == "ms+oe-nls" and r["validation"]["residual_tests"]["independent"]
    assert (out / "validation.png").stat().st_size > 10_000
    page = (out / "report.html").read_text()
    assert "data:image/png;base64" in page and "validation.png" in page


def test_plant_options_are_checked(files):
    d, _ = files
    base = ["identify", "--data", str(d / "est.csv"), "--u", "q", "--y", "h1,h2", "--out", str(d / "bad")]
    assert main([*base, "--plant", str(d / "cascade.py")]) == 2                        # no --free
    assert main([*base, "--plant", str(d / "cascade.py"), "--free", "a9"]) == 2         # no such parameter
    assert main([*base, "--plant", str(d / "nowhere.py"), "--free", "a1"]) == 2
    assert main([*base, "--plant", str(d / "cascade.py"), "--free", "a1", "--u-op", "x"]) == 2
    assert main([*base, "--plant", str(d / "cascade.py"), "--free", "a1", "--u-op", "1,2"]) == 2
    assert main([*base, "--plant", str(d / "cascade.py"), "--free", "a1", "--x-op", "1"]) == 2   # 2 states


def test_a_noise_free_record_fits_exactly_without_failing(tmp_path):
    """λ̂ = 0 (synthetic data the model reproduces exactly): θ's information still comes from
    the Jacobian, and the covariance is zero, not a singular-matrix crash."""
    from idmpc.identification.plant_fit import identify_plant

    (tmp_path / "cascade.py").write_text(textwrap.dedent(CASCADE))
    plant = load_user_plant(tmp_path / "cascade.py")
    g = plant.parameters["g"]
    x_op = np.array([(Q0 / 0.25) ** 2 / (2 * g), (Q0 / 0.2) ** 2 / (2 * g)])
    model = idmpc.PlantModel(plant, ("a1", "a2"), Ts=2.0, measured=("h1", "h2"), x0=tuple(x_op), u_op=(Q0,))
    du = 10.0 * np.sign(np.sin(np.arange(200) / 7.0))[:, None]
    est = identify_plant(model, du, model.simulate(du), x0="estimate", n_starts=0)
    np.testing.assert_allclose(est.theta, [0.25, 0.2], rtol=1e-8)
    assert np.all(np.isfinite(est.information)) and np.linalg.eigvalsh(est.information)[0] > 0


def test_an_information_that_is_not_finite_is_named():
    from idmpc.errors import IdentifiabilityError
    from idmpc.identification.plant import check_identifiable

    model = idmpc.PlantModel(idmpc.quadruple_tank(), ("gamma1",), Ts=5.0, measured=("h1",))
    with pytest.raises(IdentifiabilityError, match="not finite"):
        check_identifiable(model, np.full((1, 1), np.nan))


def test_several_experiments_share_theta_and_keep_their_own_starts(files):

    d, x_op = files
    est = idmpc.load_data(d / "est.csv", u="q", y="h1,h2")
    val = idmpc.load_data(d / "val.csv", u="q", y="h1,h2")
    res = identify_plant_data(est.merge(val), str(d / "cascade.py"), ["a1", "a2"], u_op=[Q0], x_op=x_op,
                              n_starts=0, linear=None)
    assert res.estimate.n_samples == len(est) + len(val)
    one = identify_plant_data(est, str(d / "cascade.py"), ["a1", "a2"], validation=val, u_op=[Q0],
                              x_op=x_op, n_starts=0, linear=None)
    assert np.all(np.sqrt(np.diag(res.estimate.covariance)) < np.sqrt(np.diag(one.estimate.covariance)))
    assert any("first of the 2 experiments" in n for n in res.notes)


def test_several_files_are_several_experiments(files, tmp_path):
    d, x_op = files
    base = ["identify", "--u", "q", "--y", "h1,h2", "--plant", str(d / "cascade.py"), "--free", "a1,a2",
            "--u-op", str(Q0), "--x-op", ",".join(map(str, x_op)), "--starts", "0", "--shooting", "0",
            "--linear", "none"]
    assert main([*base, "--data", str(d / "est.csv"), str(d / "val.csv"), "--out", str(tmp_path / "two")]) == 0
    assert main([*base, "--data", str(d / "est.csv"), "--out", str(tmp_path / "one")]) == 0
    two = json.loads((tmp_path / "two" / "result.json").read_text())
    one = json.loads((tmp_path / "one" / "result.json").read_text())
    # the files are the experiments of IOData.merge: the same fit as the library's on them
    est, val = (idmpc.load_data(d / f, u="q", y=["h1", "h2"]) for f in ("est.csv", "val.csv"))
    api = identify_plant_data(est.merge(val), str(d / "cascade.py"), ["a1", "a2"], u_op=[Q0], x_op=x_op,
                              n_starts=0, criterion="output-error", linear=None)
    np.testing.assert_allclose(two["theta"], api.estimate.theta, rtol=1e-9)
    np.testing.assert_allclose(two["std"], api.estimate.std, rtol=1e-6)
    assert np.all(np.array(one["std"]) > 1.1 * np.array(two["std"]))       # more data, less doubt
    (tmp_path / "short.csv").write_text("time,q,h1\n0,30,7\n2,30,7\n4,30,7\n")
    assert main([*base, "--data", str(d / "est.csv"), str(tmp_path / "short.csv"), "--out", str(tmp_path / "x")]) == 2


SCENARIO = """
name = "cascade-id"
kind = "plant-identification"

[plant]
file = "cascade.py"

[model]
free = ["a1", "a2"]
lower = [0.1, 0.1]
upper = [0.5, 0.5]
measured = ["h1", "h2"]

[data]
files = ["est.csv"]
validation = "val.csv"
u = ["q"]
y = ["h1", "h2"]

[experiment]
u_op = [30.0]
x_op = [%s, %s]

[identification]
starts = 0
criterion = "output-error"

[validation]
linear = ["arx(na=1:2,nb=1:2,nk=1)"]
"""


def test_a_plant_identification_scenario_runs_from_its_folder(files, tmp_path, monkeypatch, capsys):
    """`idmpc identify cascade-id.toml`: the files named relative to the scenario, the bounds
    the command line cannot give; the same estimate as the options, and bad fields named."""
    d, x_op = files
    (d / "cascade-id.toml").write_text(SCENARIO % tuple(x_op))
    monkeypatch.chdir(tmp_path)                          # not the scenario's folder
    assert main(["identify", str(d / "cascade-id.toml"), "--out", str(tmp_path / "sc")]) == 0
    r = json.loads((tmp_path / "sc" / "result.json").read_text())
    api = identify_plant_data(idmpc.load_data(d / "est.csv", u="q", y="h1,h2"), str(d / "cascade.py"),
                              ["a1", "a2"], validation=idmpc.load_data(d / "val.csv", u="q", y="h1,h2"),
                              u_op=[Q0], x_op=x_op, n_starts=0, criterion="output-error", linear=None)
    np.testing.assert_allclose(r["theta"], api.estimate.theta, rtol=1e-9)
    assert r["scenario"]["model"]["lower"] == [0.1, 0.1] and (tmp_path / "sc" / "model.json").exists()
    # bounds that exclude the truth hold the estimate on them
    assert main(["identify", str(d / "cascade-id.toml"), "--set", "model.upper=[0.24,0.5]",
                 "--out", str(tmp_path / "b")]) in (0, 3)
    assert json.loads((tmp_path / "b" / "result.json").read_text())["theta"][0] <= 0.24 + 1e-12
    # the delay estimated from TOML (the cascade has none) and the k-step horizon set there
    assert main(["identify", str(d / "cascade-id.toml"), "--set", "model.max_delay=2", "--set",
                 "validation.horizon=3", "--out", str(tmp_path / "dl")]) == 0
    dl = json.loads((tmp_path / "dl" / "result.json").read_text())
    assert dl["delay_search"]["delay"] == 0 and dl["delay"] == [0]
    assert dl["validation"]["prediction"]["horizon"] == 3
    for bad, field in (("model.free=['a1','a9']", "model.free"), ("model.lower=[0.1]", "model.lower"),
                       ("data.files=['nowhere.csv']", "data"), ("identification.criterion='ms'",
                                                                 "identification.criterion"),
                       ("model.max_delay=-3", "model.max_delay"), ("validation.horizon=-1", "validation.horizon"),
                       ("model.delay_search='auto-each'", "model.delay_search")):   # (no max_delay)
        capsys.readouterr()
        assert main(["identify", str(d / "cascade-id.toml"), "--set", bad, "--out", str(tmp_path / "x")]) == 2, bad
        assert field in capsys.readouterr().err, bad
