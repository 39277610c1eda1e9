"""The application check for a plant model: `idmpc identify --plant` writes model.json, and
`idmpc check --estimate model.json --scenario pendulum-balance-id` answers whether θ̂ is good
enough for that design's MPC (V_app around θ̂ by the plant's compiled closed loops; exit 0 yes,
1 no). A long, quiet experiment passes; the same experiment 100× noisier does not, and the
information factor it reports is the one that makes the test pass (it scales as 1/σ²)."""

import dataclasses
import json

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.identification import load_estimate
from idmpc.identification.plant_fit import identify_plant
from idmpc.scenario.kinds import load_scenario


@pytest.fixture(scope="module")
def experiment():
    s = load_scenario("pendulum-balance-id")
    model = s.build_model()
    r = 0.5 * idmpc.prbs(s.experiment.N, seed=3).values
    return model, r, model.simulate(r)


def _estimate(experiment, sigma, path):
    model, r, y0 = experiment
    rng = np.random.default_rng(4)
    est = identify_plant(model, r, y0 + sigma * rng.standard_normal(y0.shape), n_starts=0,
                         criterion="output-error")
    est.save(path)
    return est


def test_saved_plant_estimate_loads_back(experiment, tmp_path):
    est = _estimate(experiment, 0.02, tmp_path / "model.json")
    back = load_estimate(tmp_path / "model.json")
    assert back.model.plant.name == "reaction_wheel_pendulum" and back.model.free == est.model.free
    np.testing.assert_array_equal(back.theta, est.theta)
    np.testing.assert_array_equal(back.covariance, est.covariance)
    np.testing.assert_array_equal(back.model.feedback[0], est.model.feedback[0])   # the experiment's loop


def test_check_answers_for_the_plants_mpc(experiment, tmp_path):
    _estimate(experiment, 0.002, tmp_path / "quiet.json")
    _estimate(experiment, 0.2, tmp_path / "noisy.json")
    args = ["check", "--scenario", "pendulum-balance-id", "--samples", "40"]
    assert main([*args, "--estimate", str(tmp_path / "quiet.json"), "--out", str(tmp_path / "q")]) == 0
    assert main([*args, "--estimate", str(tmp_path / "noisy.json"), "--out", str(tmp_path / "n")]) == 1
    q = json.loads((tmp_path / "q" / "result.json").read_text())["check"]
    n = json.loads((tmp_path / "n" / "result.json").read_text())["check"]
    assert q["contained"] and not n["contained"]
    # the ellipsoid ratio scales with the covariance, σ² (10⁴ between the two)
    assert n["ellipsoid_ratio"] / q["ellipsoid_ratio"] == pytest.approx(1e4, rel=0.2)


def test_check_refuses_another_structure(experiment, tmp_path):
    model, r, y0 = experiment
    other = idmpc.PlantModel(model.plant, ("J", "k"), Ts=model.Ts, measured=model.measured, x0=model.x0,
                             feedback=model.feedback)
    est = identify_plant(other, r, y0 + 0.02 * np.random.default_rng(0).standard_normal(y0.shape), n_starts=0,
                         criterion="output-error")
    est.save(tmp_path / "other.json")
    assert main(["check", "--scenario", "pendulum-balance-id", "--estimate", str(tmp_path / "other.json"),
                 "--out", str(tmp_path / "o")]) == 2
    assert main(["check", "--scenario", "fir-p-stationary", "--estimate", str(tmp_path / "other.json"),
                 "--out", str(tmp_path / "o2")]) == 2


def test_mpc_runs_on_the_identified_model(experiment, tmp_path):
    """`idmpc mpc --model model.json`: the controller's plant is θ̂, the simulated plant the
    scenario's; a good estimate balances the pendulum at the true model's cost within 1 %,
    a bad one (k 40 % off, J 30 % off) costs more."""
    _estimate(experiment, 0.002, tmp_path / "good.json")
    assert main(["mpc", "pendulum-balance", "--model", str(tmp_path / "good.json"), "--no-animation",
                 "--out", str(tmp_path / "good")]) == 0
    assert main(["mpc", "pendulum-balance", "--no-animation", "--out", str(tmp_path / "true")]) == 0
    good = json.loads((tmp_path / "good" / "result.json").read_text())
    true = json.loads((tmp_path / "true" / "result.json").read_text())
    ident = good["identified_model"]
    assert set(ident["theta"]) == {"J", "Jr", "k"} and ident["truth"]["J"] == 4.572e-3
    assert good["closed_loop_cost"] == pytest.approx(true["closed_loop_cost"], rel=0.01)
    est = load_estimate(tmp_path / "good.json")
    bad = dataclasses.replace(est, theta=est.theta * np.array([1.3, 1.0, 0.6]))
    bad.save(tmp_path / "bad.json")
    assert main(["mpc", "pendulum-balance", "--model", str(tmp_path / "bad.json"), "--no-animation",
                 "--out", str(tmp_path / "bad")]) == 0
    worse = json.loads((tmp_path / "bad" / "result.json").read_text())
    assert worse["closed_loop_cost"] > 1.01 * true["closed_loop_cost"]
    assert main(["mpc", "arm-reach", "--model", str(tmp_path / "good.json"), "--out", str(tmp_path / "x")]) == 2
