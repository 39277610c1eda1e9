"""The design pipeline and `idmpc design`: scenarios, errors, reproducibility, outputs."""

import json

import numpy as np
import pytest

from idmpc.cli import main
from idmpc.scenario import ScenarioError, builtin_scenarios, load_scenario, parse_scenario
from idmpc.studies import design_experiment

FAST = {"name": "fast", "seed": 3,
        "model": {"structure": "fir", "b": [1.0, 0.5], "lambda0": 0.5},
        "application": {"controller": "mpc", "horizon": 8,
                        "reference": {"kind": "square", "period": 20, "length": 60}},
        "experiment": {"N": 300, "gamma": 50.0},
        "hessian": {"method": "richardson"},
        "design": {"family": "partial_correlation", "order": 2},
        "validation": {"runs": 100}}


def test_a_reference_given_by_its_samples_is_the_one_every_evaluation_uses():
    """application.reference = [r_0, r_1, …] or {kind = "values", values = …}: the signal
    every V_app closed loop tracks (the pipeline's one reading of it) is those samples."""
    r = [1.0, 1.0, 1.0, -1.0, -1.0, 0.5, 0.5, 0.5, 0.5, 0.5]
    for form in (r, {"kind": "values", "values": r}):
        sc = parse_scenario({**FAST, "application": {**FAST["application"], "reference": form}})
        assert sc.application.reference.kind == "values" and sc.application.reference.length == len(r)
        np.testing.assert_array_equal(sc.application.reference.signal(), r)   # what V_app reads


def test_every_builtin_scenario_parses_and_builds():
    names = builtin_scenarios()
    for required in ("fir-p-stationary", "fir-p-closedloop", "fir-mpc-unconstrained",
                     "fir-mpc-constrained", "arx-mpc", "dcmotor-mpc", "dcmotor-mpc-oe"):
        assert required in names
    import tomllib

    from idmpc.scenario import builtin_path
    from idmpc.scenario.kinds import load_mpc_scenario

    for name in names:
        kind = tomllib.loads(builtin_path(name).read_text()).get("kind", "design")
        if kind == "mpc":
            assert load_mpc_scenario(name).description
            with pytest.raises(ScenarioError, match="run it with idmpc mpc"):
                load_scenario(name)
            continue
        if kind == "mpcx":
            from idmpc.scenario.kinds import load_any as load

            assert load(name).description
            with pytest.raises(ScenarioError, match="run it with idmpc mpc"):
                load_scenario(name)
            continue
        s = load_scenario(name)
        model = s.build_model() if kind == "plant-design" else s.model.build()
        assert model.n_params >= 2
        assert s.description


def test_pipeline_static_gain_oracle_end_to_end():
    """fir-p-stationary: the DC design of theory §9, white needs nb = 3 times more power,
    and the validation holds (rank-1 design: minimum-norm estimates)."""
    mc_only = {"validation.power_runs": 0, "validation.sweep_runs": 0}   # the Monte Carlo alone
    r = design_experiment(load_scenario("fir-p-stationary", overrides=mc_only), runs=300)
    assert r.design.power_ratio == pytest.approx(3.0, rel=1e-5)
    v = r.validation
    assert v.min_rank == 1 and any("singular design" in n for n in r.notes)
    assert v.fraction_app_ok >= 0.95 - 3 * v.stderr["fraction_app_ok"]
    rank = design_experiment(load_scenario("fir-p-stationary", overrides={**mc_only, "experiment.dof": "rank"}),
                             runs=300)
    assert rank.design.input_power < r.design.input_power
    assert rank.validation.fraction_app_ok >= 0.95 - 3 * rank.validation.stderr["fraction_app_ok"]


# 29 s: a slow study; in CI the same property is held by test_dask (the Hessian batch and the
# validation identical serial, joblib and Dask)
@pytest.mark.slow
def test_results_do_not_depend_on_jobs():
    s = parse_scenario(FAST)
    one = design_experiment(s, jobs=1)
    two = design_experiment(s, jobs=2)
    np.testing.assert_array_equal(one.validation.estimates, two.validation.estimates)
    np.testing.assert_array_equal(one.validation.v_app, two.validation.v_app)
    np.testing.assert_array_equal(one.signal.values, two.signal.values)


def test_design_command_writes_results(tmp_path, capsys):
    from killing import SCENARIO

    path = tmp_path / "fast.toml"
    path.write_text(SCENARIO.format(name="fast", seed=3))
    out = tmp_path / "res"
    assert main(["design", str(path), "--mc", "60", "--out", str(out), "--set", "experiment.gamma=40"]) == 0
    res = json.loads((out / "result.json").read_text())
    for key in ("scenario", "model", "spec", "hessian", "design", "validation", "timing"):
        assert key in res
    assert res["spec"]["gamma"] == 40.0
    for k in ("structure", "theta0"):
        assert k in res["model"]
    for k in ("method", "matrix", "evaluations", "seconds"):
        assert k in res["hessian"]
    for k in ("family", "order", "input_power", "white_noise_power", "power_ratio", "correlations", "solver", "status"):
        assert k in res["design"]
    for k in ("runs", "fraction_in_app_ellipsoid", "fraction_in_si_ellipsoid", "fraction_app_ok",
              "white_fraction_app_ok", "stderr"):
        assert k in res["validation"]
    assert "total_seconds" in res["timing"]
    for fig in ("ellipses.png", "spectrum.png", "hessian.png"):
        assert (out / fig).stat().st_size > 5000
    u = np.loadtxt(out / "input.csv", delimiter=",", skiprows=1)[:, 1]
    assert u.size == 300 and np.mean(u**2) == pytest.approx(res["design"]["input_power"], rel=1e-6)
    assert "validation, 60 runs" in capsys.readouterr().out


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


BASE = """
[model]
structure = "fir"
b = [1.0, 0.5]
lambda0 = 0.5
[application]
controller = "p"
gain = 0.5
[experiment]
N = 200
"""


@pytest.mark.parametrize("text, code, message", [
    (BASE + "gama = 3\n", 2, "experiment.gama: unknown key; did you mean 'gamma'?"),
    (BASE.replace("N = 200", 'N = "many"'), 2, "experiment.N: must be an integer, got str"),
    (BASE + "alpha = 1.5\n", 2, "experiment.alpha: must lie in (0, 1), got 1.5"),
    (BASE + "gamma = 0.0\n", 2, "experiment.gamma: must be > 0"),
    (BASE.replace('controller = "p"', 'controller = "hessian"\nhessian = [[1.0, 0.0], [0.0, -1.0]]'),
     2, "positive semidefinite"),
    (BASE + "[design]\nfamily = 'moving_average'\norder = 3\n[[design.constraints]]\nkind = 'power'\nupper = 1e-6\n",
     3, "infeasible"),
    (BASE.replace("gain = 0.5", "gain = 1.5").replace("b = [1.0, 0.5]", "b = [1.0, 1.0]"), 3, "unstable at θ₀"),
    ("[model\n", 2, "invalid TOML"),
])
def test_bad_scenarios_exit_with_one_line(tmp_path, capsys, text, code, message):
    assert main(["design", _write(tmp_path, text), "--mc", "0", "--out", str(tmp_path / "o"), "--no-figures"]) == code
    err = capsys.readouterr().err
    # the error is one line (after the phase lines a run prints as it goes)
    message_lines = err[err.index("idmpc design:"):].strip().splitlines()
    assert message in err and len(message_lines) == 1, err


def test_unknown_builtin_suggests_the_nearest():
    with pytest.raises(ScenarioError, match="did you mean 'fir-mpc-constrained'"):
        load_scenario("fir-mpc-constraind")


def test_set_override_errors_name_the_key():
    with pytest.raises(ScenarioError, match="design.family: must be"):
        load_scenario("arx-mpc", overrides={"design.family": "pink"})


def test_closed_loop_experiment_design_is_validated():
    """A closed-loop experiment (fixed P feedback): the design is the reference spectrum; the
    loop is simulated exactly and the identified models meet the promise."""
    data = json.loads(json.dumps(FAST))
    data["model"] = {"structure": "arx", "a": [-0.7], "b": [1.0, 0.5], "lambda0": 0.1}
    data["experiment"] = {"N": 500, "gamma": 50.0, "loop": "closed", "controller_num": [0.3]}
    data["design"] = {"family": "moving_average", "order": 10}
    data["validation"] = {"runs": 300, "power_runs": 0, "sweep_runs": 0}   # the Monte Carlo alone
    r = design_experiment(parse_scenario(data))
    v = r.validation
    assert r.design.closed_loop and r.design.reference_power > 0
    assert v.fraction_app_ok >= 0.95 - 3 * v.stderr["fraction_app_ok"]
    assert abs(v.fraction_in_si_ellipsoid - 0.95) <= 4 * np.sqrt(0.95 * 0.05 / v.runs)


def test_closed_loop_simulation_is_the_loop_recursion():
    import idmpc
    from idmpc.control import LinearFeedback
    from idmpc.validation.design import closed_loop_experiment

    model = idmpc.arx([-0.7], [1.0, 0.5])
    rng = np.random.default_rng(0)
    r, e = rng.standard_normal(200), 0.3 * rng.standard_normal(200)
    y, u = closed_loop_experiment(model, LinearFeedback([0.4]), r, e)
    yy, uu = np.zeros(200), np.zeros(200)
    for t in range(200):
        yy[t] = 0.7 * (yy[t - 1] if t else 0) + (uu[t - 1] if t else 0) + 0.5 * (uu[t - 2] if t > 1 else 0) + e[t]
        uu[t] = r[t] - 0.4 * yy[t]
    np.testing.assert_allclose(y, yy, atol=1e-12)
    np.testing.assert_allclose(u, uu, atol=1e-12)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_killed_validation_resumes_to_the_uninterrupted_result(tmp_path, sig):
    from killing import SCENARIO, run_and_kill

    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO.format(name="cut", seed=4))
    # (the validation's resume is under test: the least-white-power search is left out)
    args = ["design", str(scen), "--mc", "1200", "--no-figures", "--set", "validation.power_runs=0"]
    assert main([*args, "--out", str(tmp_path / "ref")]) == 0
    ref = json.loads((tmp_path / "ref" / "result.json").read_text())["validation"]
    out = tmp_path / "cut"
    done_before = run_and_kill([*args, "--out", str(out)], out / "validation.jsonl", 4, sig)
    assert 0 < done_before < 48  # killed part-way (48 chunks of 25 runs)
    assert main([*args, "--out", str(out), "--resume"]) == 0
    got = json.loads((out / "result.json").read_text())["validation"]
    chunks = [json.loads(x)["chunk"] for x in (out / "validation.jsonl").read_text().splitlines()[1:]]
    assert sorted(chunks) == list(range(48))  # nothing lost, nothing twice
    for k in ("runs", "fraction_app_ok", "fraction_in_si_ellipsoid", "white_fraction_app_ok", "stderr"):
        assert got[k] == ref[k]


def test_resume_refuses_a_changed_scenario(tmp_path):
    s = json.loads(json.dumps(FAST))
    design_experiment(parse_scenario(s), runs=50, checkpoint_dir=tmp_path)
    s["experiment"]["gamma"] = 40.0
    with pytest.raises(ScenarioError, match="refusing to resume"):
        design_experiment(parse_scenario(s), runs=50, checkpoint_dir=tmp_path, resume=True)


def test_records_round_trip_non_finite_numbers(tmp_path):
    from idmpc.io import append_record, read_records

    append_record(tmp_path / "r.jsonl", {"v": float("inf"), "x": np.float64(0.1) + 0.2, "a": np.arange(2)})
    (rec,) = read_records(tmp_path / "r.jsonl")
    assert rec["v"] == float("inf") and rec["x"] == 0.1 + 0.2 and rec["a"] == [0, 1]


@pytest.mark.parametrize("parametrization", ["oe", "oe-integrator"])
def test_integrating_oe_models_of_the_dc_motor_are_designed(parametrization):
    """The OE models of the integrating DC motor (pole at z = 1 free, or known): their
    information spans many decades and their coefficients are strongly correlated; the
    design SDP must still solve accurately (it did not with a diagonal congruence)."""
    import warnings

    sc = load_scenario("dcmotor-mpc-oe", overrides={"model.parametrization": parametrization})
    model = sc.model.build()
    grey = load_scenario("dcmotor-mpc").model.build()
    w = np.linspace(0.01, 3.0, 25)
    np.testing.assert_allclose(model.freqresp(w)[0], grey.freqresp(w)[0], rtol=1e-8)
    assert model.integrators == (1 if parametrization == "oe-integrator" else 0)
    assert model.n_params == (7 if parametrization == "oe-integrator" else 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # V_app at far-off θ on boundary rays
        r = design_experiment(sc, runs=0)
    assert r.design.status == "optimal"
    assert 1.0 < r.design.power_ratio < 100.0


def test_short_coverage_names_the_experiment_length_that_restores_it():
    """An OE design at N = 100 and low power: E_SI covers well below α (the asymptotic covariance
    is optimistic there). The validation says so and a sweep of the same design at 2N, 4N, …
    names the first N whose coverage is back within 3 standard errors of α."""
    from idmpc.scenario import load_scenario

    s = load_scenario("oe-variance", overrides={
        "experiment.N": 100, "design.constraints": [{"kind": "variance", "bound": 0.2}],
        "validation.sweep_runs": 100, "validation.white": False})
    r = design_experiment(s, runs=200)
    v = r.validation
    assert v.fraction_in_si_ellipsoid < 0.95 - 3 * v.stderr["fraction_in_si_ellipsoid"]
    sweep = r.to_dict()["validation"]["coverage_sweep"]
    pts = sweep["points"]
    assert [p["N"] for p in pts] == [200, 400, 800][:len(pts)]
    ok = [p["fraction_in_si_ellipsoid"] >= 0.95 - 3 * p["stderr"] for p in pts]
    assert ok[-1] == (sweep["restoring_N"] is not None) and not any(ok[:-1])
    if sweep["restoring_N"] is not None:
        assert sweep["restoring_N"] == pts[-1]["N"]
        assert any(f"restores it at N = {sweep['restoring_N']}" in n for n in r.notes)
