"""The multivariable design from its scenario file: the finite-sample information against
central differences of simulations, the calibrated realization against that information,
the white reference against its definition, the uncorrelated design as a restriction of the
correlated one, and the whole study (API and CLI) keeping its α-promise in a Monte Carlo."""

import dataclasses
import json
import textwrap

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.design.mimo_ma import calibrated_realization, design_mimo_ma, realize_mimo_ma
from idmpc.design.mimo_multisine import requirement_margin
from idmpc.identification.mimo_information import mimo_information_basis, sample_information
from idmpc.scenario import ScenarioError, load_scenario
from idmpc.studies.mimo_design import design_mimo_experiment, least_white_power

LAM = 0.02**2 * np.eye(2)


def _tank(point="minimum-phase"):
    return dataclasses.replace(idmpc.quadtank_greybox(point), noise_covariance=LAM)


def test_sample_information_equals_differences_of_simulations():
    gb = _tank()
    u = 0.3 * np.random.default_rng(1).standard_normal((400, 2))
    h = 1e-6
    cols = []
    for i in range(gb.n_params):
        e = np.zeros(gb.n_params)
        e[i] = h * max(1.0, abs(gb.theta[i]))
        yp = gb.with_theta(gb.theta + e).matrices().simulate(u)
        ym = gb.with_theta(gb.theta - e).matrices().simulate(u)
        cols.append((yp - ym) / (2 * e[i]))
    psi = np.stack(cols, axis=2)                              # (N, ny, d)
    want = np.einsum("tia,ij,tjb->ab", psi, np.linalg.inv(LAM), psi)
    got = sample_information(gb, u)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_sample_information_of_long_records_tends_to_the_spectrum_information():
    gb = _tank()
    # u(t) = L0 w(t) + L1 w(t + 1): R_0 = L0 L0ᵀ + L1 L1ᵀ, R_1 = E u(t + 1) u(t)ᵀ = L0 L1ᵀ
    L0, L1 = np.array([[1.0, 0.0], [0.4, 0.6]]), np.array([[0.5, 0.2], [-0.3, 0.4]])
    R = np.array([L0 @ L0.T + L1 @ L1.T, L0 @ L1.T])
    expected = mimo_information_basis(gb, 1).information(R)
    N = 40000
    w = np.random.default_rng(2).standard_normal((N + 1, 2))
    u = w[:N] @ L0.T + w[1:] @ L1.T
    got = sample_information(gb, u) / N
    # relative error of a sample mean over ~N / (correlation time ≈ 60 samples) blocks: a few %
    assert np.linalg.norm(got - expected) <= 0.06 * np.linalg.norm(expected)


@pytest.fixture(scope="module")
def requirement():
    gb = _tank("non-minimum-phase")
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4))
    return gb, 1e3 * (A @ A.T + 0.1 * np.eye(4))


def test_calibrated_realization_meets_the_requirement_exactly_and_no_draw_does_better(requirement):
    gb, R = requirement
    design = design_mimo_ma(gb, 800, 6, R)
    cal = calibrated_realization(design, gb, 800, seed=5, candidates=6)
    own = sample_information(gb, cal.values)          # recomputed from the samples alone
    assert abs(requirement_margin(own, R)) <= 1e-6
    np.testing.assert_allclose(cal.total_power, np.mean(np.sum(cal.values**2, axis=1)), rtol=1e-12)
    # every candidate, calibrated the same way, needs at least the chosen power
    seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(5).spawn(6)]
    assert cal.seed in seeds
    for s in seeds:
        u = realize_mimo_ma(design, 800, seed=s)
        lam = np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(R), np.linalg.solve(
            np.linalg.cholesky(R), sample_information(gb, u)).T))[0]
        assert np.mean(np.sum(u**2, axis=1)) / lam >= cal.total_power * (1 - 1e-6)


def test_least_white_power_is_the_threshold_of_its_definition(requirement):
    gb, R = requirement
    N = 800
    p = least_white_power(gb, N, R, LAM)
    basis = mimo_information_basis(gb, 0)

    def margin(total):
        return requirement_margin(N * basis.information(total / 2 * np.eye(2)[None]), R)

    assert margin(p) >= -1e-9
    assert margin(0.99 * p) < 0


def test_uncorrelated_design_is_diagonal_and_never_cheaper(requirement):
    gb, R = requirement
    full = design_mimo_ma(gb, 800, 6, R)
    diag = design_mimo_ma(gb, 800, 6, R, cross_spectrum=False)
    off = diag.correlations[:, 0, 1], diag.correlations[:, 1, 0]
    assert max(np.abs(off[0]).max(), np.abs(off[1]).max()) <= 1e-9 * diag.total_power
    assert diag.total_power >= full.total_power * (1 - 1e-6)
    assert diag.margin >= -1e-6


@pytest.mark.parametrize("override, field", [
    ({"model.point": "upright"}, "model.point"),
    ({"model.noise_std": [0.02]}, "model.noise_std"),
    ({"application.steps": [[20, 0.5, 0.0], [10, 0.1, 0.1]]}, "application.steps[1][0]"),
    ({"application.steps": [[20, 0.0, 0.0]]}, "application.steps"),
    ({"application.move_weight": [0.1, 0.0]}, "application.move_weight"),
    ({"design.family": "multisine"}, "design.family"),
    ({"design.order": 1000}, "design.order"),
    ({"experiment.loop": "closed"}, "experiment.loop"),
    ({"design.cross_spectrum": False}, "design.compare_diagonal"),
])
def test_bad_scenario_values_are_named(override, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario("quadtank-mpc", overrides=override)
    assert err.value.field == field


def test_study_keeps_its_alpha_promise_where_white_noise_of_its_power_does_not():
    runs, alpha = 60, 0.95
    sc = load_scenario("quadtank-nmp-mpc", overrides={"validation.power_runs": 0})
    res = design_mimo_experiment(sc, runs=runs, seed=4)
    v = res.validation
    se = np.sqrt(alpha * (1 - alpha) / runs)
    assert v.fraction_app_ok >= alpha - 3 * se
    assert v.white_fraction_app_ok < v.fraction_app_ok - 3 * se
    d = res.to_dict()
    # the interaction matters at the non-minimum-phase point: correlated inputs, and cheaper
    assert abs(d["design"]["input_correlation"]) > 0.3
    assert d["cross_spectrum_saving"] > 1.2
    assert d["signal"]["realized_margin"] >= -1e-6


def test_cli_writes_the_experiment_and_reads_back(tmp_path):
    out = tmp_path / "qt"
    code = main(["design", "quadtank-mpc", "--mc", "0", "--set", "validation.power_runs=0",
                 "--out", str(out)])
    assert code == 0
    data = json.loads((out / "result.json").read_text())
    for name in ("input.csv", "spectrum.png", "report.html"):
        assert (out / name).exists(), name
    table = np.loadtxt(out / "input.csv", delimiter=",", skiprows=1)
    assert (out / "input.csv").read_text().splitlines()[0] == "t,u1,u2"
    u = table[:, 1:]
    np.testing.assert_allclose(np.mean(np.sum(u**2, axis=1)), data["signal"]["total_power"], rtol=1e-12)
    assert data["design"]["margin"] >= -1e-6
    assert data["white"]["ratio"] > 1


def test_channel_bounds_too_small_for_the_requirement_say_what_it_needs(requirement):
    gb, R = requirement
    free = design_mimo_ma(gb, 800, 4, R)
    small = 0.5 * np.diag(free.correlations[0])
    with pytest.raises(idmpc.errors.InfeasibleDesignError) as err:
        design_mimo_ma(gb, 800, 4, R, channel_power=small / 10)
    assert err.value.field == "channel_power"
    assert "channel powers" in str(err.value)


@pytest.mark.parametrize("objective", ["A", "D", "E"])
def test_optimal_designs_spend_the_budget_and_win_their_own_criterion(objective):
    """Each criterion's design beats the other two criteria's designs and white inputs of the
    same power in that criterion (an independent comparison: the criterion evaluated here)."""
    from idmpc.design.mimo_ma import criterion

    gb = _tank("non-minimum-phase")
    N, budget = 800, 1.0
    designs = {o: design_mimo_ma(gb, N, 6, None, objective=o, power_budget=budget) for o in "ADE"}
    mine = designs[objective]
    assert abs(mine.total_power - budget) <= 1e-6 * budget
    white = N * mimo_information_basis(gb, 0).information(budget / 2 * np.eye(2)[None])
    value = criterion(objective, mine.information)
    scale = abs(value) if objective != "D" else 1.0
    assert value >= criterion(objective, white) - 1e-6 * scale
    for other, d in designs.items():
        assert value >= criterion(objective, d.information) - 1e-5 * scale, other


def test_optimal_objective_settings_are_checked():
    gb = _tank()
    with pytest.raises(idmpc.errors.InputError) as err:
        design_mimo_ma(gb, 800, 4, None, objective="D")
    assert err.value.field == "power_budget"
    with pytest.raises(idmpc.errors.InputError) as err:
        design_mimo_ma(gb, 800, 4, None)
    assert err.value.field == "requirement"
    with pytest.raises(ScenarioError) as err:
        load_scenario("quadtank-mpc", overrides={"design.objective": "E"})
    assert err.value.field == "design.power_budget"


def test_output_power_of_a_spectrum_equals_a_long_simulation():
    """E y_i² from the affine map against the sample power of 200 000 simulated samples of an
    MA(1) input through the tank (Monte Carlo error of the sample mean: about 2 %)."""
    from idmpc.design.mimo_output import output_power_coefficients

    gb = _tank()
    L0, L1 = np.array([[1.0, 0.0], [0.4, 0.6]]), np.array([[0.5, 0.2], [-0.3, 0.4]])
    R = np.array([L0 @ L0.T + L1 @ L1.T, L0 @ L1.T])
    c = output_power_coefficients(gb, 1)
    predicted = np.einsum("kab,kabi->i", R, c)
    N = 200_000
    w = np.random.default_rng(7).standard_normal((N + 1, 2))
    u = w[:N] @ L0.T + w[1:] @ L1.T
    y = gb.matrices().simulate(u)[1000:]
    np.testing.assert_allclose(np.mean(y**2, axis=0), predicted, rtol=0.06)


def test_output_power_bounds_hold_and_cost_input_power(requirement):
    from idmpc.design.mimo_output import output_power_coefficients

    gb, R = requirement
    free = design_mimo_ma(gb, 800, 6, R)
    c = output_power_coefficients(gb, 6)
    y_free = np.einsum("kab,kabi->i", free.correlations, c)
    bound = np.array([0.8 * y_free[0], 10 * y_free[1]])
    held = design_mimo_ma(gb, 800, 6, R, output_power=bound)
    y_held = np.einsum("kab,kabi->i", held.correlations, c)
    assert y_held[0] <= bound[0] * (1 + 1e-5)
    assert held.total_power >= free.total_power * (1 - 1e-6) and held.margin >= -1e-6


def _own_model_scenario(tmp_path):
    from idmpc.io import write_json

    write_json(tmp_path / "model.json", idmpc.quadtank_greybox("non-minimum-phase").matrices().to_dict())
    (tmp_path / "mine.toml").write_text(textwrap.dedent('''
        name = "mine"
        kind = "mimo-design"
        seed = 3
        [model]
        structure = "model"
        file = "model.json"
        noise_std = [0.02, 0.02]
        [experiment]
        N = 1000
        gamma = 100.0
        [design]
        order = 10
        compare_diagonal = false
        [validation]
        runs = 40
        white = false
        power_runs = 0
    '''))
    return tmp_path / "mine.toml"


def test_a_model_of_ones_own_is_read_in_its_canonical_form(tmp_path):
    """structure = "model": the model.json idmpc identify writes (here the tank's linear
    model), designed for in its identifiable canonical form (16 parameters, output error)."""
    path = _own_model_scenario(tmp_path)
    sc = load_scenario(path)
    structure = sc.model.build()
    assert structure.n_params == 16
    G0, _ = idmpc.quadtank_greybox("non-minimum-phase").matrices().freqresp([0.0, 0.1, 1.0])
    G1, _ = structure.matrices().freqresp([0.0, 0.1, 1.0])
    np.testing.assert_allclose(G1, G0, rtol=1e-8, atol=1e-10)       # the same system
    with pytest.raises(ScenarioError) as err:
        load_scenario(path, overrides={"model.file": str(tmp_path / "none.json")})
    assert err.value.field == "model.file"
    with pytest.raises(ScenarioError) as err:
        load_scenario(path, overrides={"model.point": "non-minimum-phase"})
    assert err.value.field == "model.point"


@pytest.mark.slow
def test_design_for_a_model_of_ones_own_keeps_its_promise(tmp_path):
    """The same scenario end to end: a Monte Carlo of black-box identifications (47 s)."""
    res = design_mimo_experiment(load_scenario(_own_model_scenario(tmp_path)))
    assert res.validation.fraction_app_ok >= 0.95 - 3 * np.sqrt(0.95 * 0.05 / 40)
