"""MPC with excitation for a nonlinear plant: the reaction wheel pendulum balancing upright."""

import dataclasses

import numpy as np
import pytest

from idmpc.control.excitation_plan import whitened
from idmpc.control.plant_excitation import PlantExcitationMPC, window_information
from idmpc.errors import InputError

TH_OFF = np.array([1.2, 0.8, 1.2])            # the first model: J, Jr, k 20 % off


@pytest.fixture(scope="module")
def pendulum():
    """The built-in mpcx-nonlinear scenario, its model at the truth (with the predictor's
    feedback) and its MPC settings."""
    from idmpc.scenario.kinds import load_any as load
    from idmpc.studies.mpc import build_controller as _controller

    sc = load("mpcx-nonlinear")
    model = sc.build_model()
    settings = _controller(sc.mpc_scenario(), "slmpc")[1].settings
    return sc, model, settings


def _run(ctl, plant, x0, steps, seed=0, records=None):
    from idmpc.nmpc.discretize import rk4_function

    F = rk4_function(plant, ctl.settings.Ts, 20)
    x, X, U = np.asarray(x0, float), [], []
    state = ctl.initial_state()
    for _ in range(steps):
        u, state, rec = ctl.step(state, x)
        if records is not None:
            records.append(rec)
        X.append(x)
        U.append(u)
        x = np.asarray(F(x, u)).ravel()
    return np.array(X), np.array(U)


def test_plan_jacobian_matches_finite_differences(pendulum):
    """∂ψ/∂U of the planned samples (CasADi's per-sample Jacobians chained in numpy) equals
    central differences of the planned ψ (the nonlinear predictor run forward)."""
    _, model, settings = pendulum
    ctl = PlantExcitationMPC(model.with_theta(model.theta * TH_OFF), settings, 200, None)
    X, U = _run(ctl, model.plant, [np.pi - 0.05, 0, 0, 0], 30)
    x = X[-1]
    state = ctl.initial_state(X[:-1], U[:-1])
    Uplan = np.random.default_rng(1).normal(0, 0.1, ctl.T)
    _, J = ctl._plan_psi(state, x, Uplan)
    h = 1e-6
    for k in (0, 7, ctl.T - 1):
        e = np.zeros(ctl.T)
        e[k] = h
        up = ctl._plan_psi(state, x, Uplan + e, jacobian=False)[0]
        dn = ctl._plan_psi(state, x, Uplan - e, jacobian=False)[0]
        fd = (up - dn) / (2 * h)                               # (T, ny, d)
        an = J[..., k].transpose(0, 2, 1)                      # (T, d, ny) → (T, ny, d)
        assert np.max(np.abs(fd - an)) <= 1e-5 * max(np.max(np.abs(an)), 1e-12)


def test_window_information_is_the_reidentification_predictor(pendulum):
    """The controller's past information equals that of the re-identification's predictor over
    the same samples (PlantModel.simulate with the feedback, started at the window's first
    state): before the window is full (incremental) and after (one compiled rollout)."""
    _, model, settings = pendulum
    W = 120
    ctl = PlantExcitationMPC(model, settings, W, None)
    P = W - ctl.T
    for steps in (50, 200):
        X, U = _run(PlantExcitationMPC(model, settings, W, None), model.plant, [np.pi - 0.05, 0, 0, 0], steps)
        ctl = PlantExcitationMPC(model, settings, W, None)
        info = ctl._predictor(ctl.initial_state(X[:-1], U[:-1]), X[-1])[2]
        lo = max(0, steps - P)
        ref = window_information(model, X[lo:], U[lo:])
        assert np.max(np.abs(info - ref)) <= 1e-8 * np.max(np.abs(ref))


def test_the_requirement_is_met_with_small_excitation(pendulum):
    """With R = a fifth of the information of the plain MPC's first window (its recovery from
    0.05 rad), the excitation MPC keeps the pendulum upright (|θp − π| < 0.02 rad once
    recovered), every plan the bounds allow meets the (ramped) requirement, and the realized
    windows — recomputed from the data by the re-identification's predictor — meet R, which
    the settled plain MPC's windows do not."""
    _, model, settings = pendulum
    W = 200
    plain = PlantExcitationMPC(model, settings, W, None)
    X0, U0 = _run(plain, model.plant, [np.pi - 0.05, 0, 0, 0], 2 * W)
    R = 0.2 * window_information(model, X0[:W], U0[:W])
    R = 0.5 * (R + R.T)
    I_plain = window_information(model, X0[W:], U0[W:])
    assert whitened(np.linalg.cholesky(R), I_plain)[0][0] < 0.5          # not met without excitation
    ctl = PlantExcitationMPC(model, settings, W, R)
    recs = []
    X, U = _run(ctl, model.plant, [np.pi - 0.05, 0, 0, 0], 3 * W, records=recs)
    assert np.max(np.abs(X[:, 0] - np.pi)) < 0.05 + 1e-9 and np.max(np.abs(X[W:, 0] - np.pi)) < 0.02
    assert all(r["lambda_min"] >= 1 - 1e-6 for r in recs if r["feasible"] and r["lambda_min"] is not None)
    assert sum(r["feasible"] for r in recs) >= 0.95 * len(recs)
    for end in (2 * W, 3 * W):
        lam = whitened(np.linalg.cholesky(R), window_information(model, X[end - W:end], U[end - W:end]))[0][0]
        assert lam >= 1 - 1e-3


def test_refused_settings_name_the_field(pendulum):
    _, model, settings = pendulum
    with pytest.raises(InputError, match="rate weight"):
        PlantExcitationMPC(model, dataclasses.replace(settings, rate_weight=np.array([1.0])), 200, None)
    with pytest.raises(InputError, match="window"):
        PlantExcitationMPC(model, settings, 10, None)
    with pytest.raises(InputError, match="positive definite"):
        PlantExcitationMPC(model, settings, 200, np.zeros((3, 3)))


def test_mpcx_nonlinear_scenario_end_to_end(tmp_path):
    """idmpc mpc mpcx-nonlinear (shortened): starting 20 % off, the model re-identified from
    operating data with excitation meets V_app(θ̂) ≤ 1/γ at the first re-identification; the
    same loop without excitation never does (and takes none of its estimates); the excitation
    over the first window costs less tracking than stopping for a PRBS experiment of the same
    information; every window meets the requirement; bad fields exit 2."""
    import json

    from idmpc.cli import main

    out = tmp_path / "n"
    args = ["mpc", "mpcx-nonlinear", "--set", "validation.runs=0", "--set", "operation.steps=600",
            "--set", "excitation.window=300", "--set", "excitation.reidentify_every=100"]
    assert main([*args, "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    rid, ex = r["reidentification"], r["excitation"]
    gamma = r["requirement"]["gamma"]
    assert r["initial_model"]["v_app"] > 100 / gamma                     # the first model is bad
    assert rid["samples_to_requirement"] == 300 and rid["application_ok"] is True
    assert rid["model_v_app"] <= 1 / gamma
    off = rid["without_excitation"]
    assert not any(e.get("accepted") for e in off["estimates"])
    assert ex["windows_met"] == ex["windows_checked"] >= 2
    assert ex["max_state_error"][0] < 0.02           # the pendulum stays upright [rad]
    assert ex["tracking_cost_first_window"] < r["separate_experiment"]["tracking_cost"]
    assert ex["cost"] > 0
    for name in ("excitation.png", "report.html", "trajectory.csv"):
        assert (out / name).is_file()
    head = (out / "trajectory.csv").read_text().splitlines()[0]
    assert head.startswith("t,theta_p,omega_p,theta_r,omega_r,current")
    assert main(["mpc", "mpcx-nonlinear", "--set", "initial.theta=[1, 2]", "--out", str(tmp_path / "a")]) == 2
    assert main(["mpc", "mpcx-nonlinear", "--set", "excitation.window=20", "--out", str(tmp_path / "b")]) == 2
    assert main(["mpc", "mpcx-nonlinear", "--set", "mpc.rate_weight=[1.0]", "--out", str(tmp_path / "c")]) == 2


def test_loop_is_reproducible_from_its_seed(pendulum):
    """The measurement noise and the identification's random starts come from the seed (an int
    or a SeedSequence, as the Monte Carlo's workers get): the same seed, the same run; another
    seed, other noise."""
    from idmpc.sim.plant_excitation_loop import run_plant_excitation_loop

    _, model, settings = pendulum
    init = model.with_theta(model.theta * TH_OFF)
    kw = dict(x0=[np.pi - 0.05, 0, 0, 0], steps=140, requirement=None, cost=lambda th: 0.0, gamma=1e4,
              window=100, reidentify_every=40, excitation=False)
    a = run_plant_excitation_loop(model.plant, init, settings, seed=np.random.SeedSequence(5), **kw)
    b = run_plant_excitation_loop(model.plant, init, settings, seed=np.random.SeedSequence(5), **kw)
    c = run_plant_excitation_loop(model.plant, init, settings, seed=6, **kw)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u) and not np.array_equal(a.y, c.y)
    assert [e.get("theta") is None for e in a.estimates] == [e.get("theta") is None for e in b.estimates]


@pytest.mark.slow
def test_mpcx_nonlinear_monte_carlo_meets_alpha():
    """The built-in scenario's Monte Carlo (20 noise realizations): by the second
    re-identification (600 samples after the warm-up) the model meets V_app(θ̂) ≤ 1/γ in
    ≥ α − 3 binomial standard errors of runs (the first window is planned in the first,
    wrong model's measure of information and falls short: 0.70 measured), and at the end of
    the run too; without excitation the first window never does."""
    from idmpc.scenario.kinds import load_any as load
    from idmpc.studies.mpcx import run_mpcx

    r = run_mpcx(load("mpcx-nonlinear"), jobs=2)
    v = r.summary["validation"]
    floor = 0.95 - 3 * np.sqrt(0.95 * 0.05 / v["runs"])
    assert v["fraction_ok_by_sample"]["600"] >= floor and v["fraction_ok_at_end"] >= floor
    assert v["samples_to_alpha"] is not None and v["samples_to_alpha"] <= 600
    assert v["fraction_first_window_ok_without_excitation"] == 0.0


def test_compiled_functions_leave_the_working_directory_clean(tmp_path, monkeypatch):
    """CasADi's JIT writes its C file and library into idmpc's temporary directory: nothing is
    left in the user's working directory, and the compiled function computes what the
    interpreted one does."""
    import casadi as ca

    from idmpc.control.plant_excitation_functions import _compiled
    from idmpc.nmpc.discretize import Linearizer
    from idmpc.plants import get_plant

    monkeypatch.chdir(tmp_path)
    x = ca.SX.sym("x", 2)
    f = ca.Function("f_test", [x], [ca.sin(x) * x[0]])
    g = _compiled(f)
    assert np.allclose(np.asarray(g([0.3, 1.2])), np.asarray(f([0.3, 1.2])), rtol=1e-14, atol=0)
    Linearizer(get_plant("reaction_wheel_pendulum"), 0.02, horizon=5, jit=True)
    assert list(tmp_path.iterdir()) == []
