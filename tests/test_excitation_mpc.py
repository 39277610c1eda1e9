"""MPC with excitation (output-error models): the information requirement inside the tracking MPC."""

import numpy as np
import pytest

from idmpc.application import ApplicationCost, central_difference_hessian
from idmpc.control import MPCSettings
from idmpc.control.excitation import ExcitationMPC, requirement_for, sensitivity_system
from idmpc.models import output_error
from idmpc.sim.excitation_loop import run_excitation_loop

TRUTH = output_error([0.5], [-0.8])
INITIAL = output_error([0.35], [-0.6])          # 30 % / 25 % off
APP = MPCSettings(horizon=10, input_weight=0.01)
REF = np.repeat([1.0, -1.0, 1.0, -1.0], 50)
GAMMA, LAMBDA0 = 3000.0, 0.01


@pytest.fixture(scope="module")
def setup():
    cost = ApplicationCost(TRUTH, APP, REF)                       # the true V_app (the oracle)
    H0 = central_difference_hessian(ApplicationCost(INITIAL, APP, REF), gamma=GAMMA).matrix
    R = requirement_for(H0, gamma=GAMMA, alpha=0.95, lambda0=LAMBDA0, kappa=1.2)
    return cost, R


def test_sensitivity_system_is_the_predictor_gradient():
    """ψ = ∂ŷ/∂θ from the sensitivity filters equals −∂ε/∂θ of the OE predictor (the PEM's)."""
    model = output_error([0.5, 0.2], [-1.2, 0.5], nk=2)
    u = np.random.default_rng(0).standard_normal(400)
    A, B, C = sensitivity_system(model)
    x, psi = np.zeros(A.shape[0]), []
    for ut in u:
        psi.append(C @ x)
        x = A @ x + B[:, 0] * ut
    _, J = model.residual_jacobian(np.zeros(u.size), u)
    assert np.max(np.abs(np.array(psi) + J)) < 1e-10 * np.max(np.abs(J))


def test_every_feasible_plan_meets_the_requirement(setup):
    """Where the input bounds allow, the planned window information meets I ⪰ R (the tangent
    cuts are an inner approximation), recomputed here from scratch: the sensitivity filters
    run over the inputs applied so far followed by the plan, the last W samples summed.
    The information the applied inputs actually delivered over the last window is near it."""
    from idmpc.control.prediction import as_statespace

    _, R = setup
    W, T = 150, 10
    ctrl = ExcitationMPC(INITIAL, horizon=T, window=W, requirement=R, u_bounds=(-3, 3))
    A, B, C = sensitivity_system(INITIAL)

    def window_information(inputs):
        s, psi = np.zeros(A.shape[0]), []
        for ut in inputs:
            psi.append(C @ s)
            s = A @ s + B[:, 0] * ut
        psi.append(C @ s)                      # ψ after the last input
        P = np.array(psi[-W:])
        return P.T @ P

    Ap, Bp, Cp, _ = as_statespace(TRUTH)
    x = np.zeros(Ap.shape[0])
    rng = np.random.default_rng(2)
    L = np.linalg.cholesky(R)
    checked = 0
    state = ctrl.initial_state()
    for _ in range(300):
        y = float((Cp @ x)[0]) + 0.1 * rng.standard_normal()
        before = state.u
        u, state, rec = ctrl.step(state, y, np.ones(T))
        if rec["feasible"]:
            M = np.linalg.solve(L, np.linalg.solve(L, window_information(np.r_[before, state.plan])).T)
            assert np.linalg.eigvalsh(0.5 * (M + M.T))[0] >= 1 - 1e-6
            checked += 1
        x = Ap @ x + Bp[:, 0] * u
    assert checked >= 250
    M = np.linalg.solve(L, np.linalg.solve(L, window_information(state.u)).T)
    assert np.linalg.eigvalsh(0.5 * (M + M.T))[0] >= 0.8     # delivered, not only planned


def test_excitation_makes_operating_data_good_enough(setup):
    """From a wrong model at a constant set point: with excitation the first re-identified model
    meets V_app(θ̂) ≤ 1/γ; without it (the same noise) no model does — a constant set point
    tells the static gain only — and the excitation's price is a larger tracking error."""
    cost, R = setup
    kw = dict(reference=1.0, steps=400, warmup=150, lambda0=LAMBDA0, cost=cost, gamma=GAMMA,
              requirement=R, horizon=10, window=200, reidentify_every=50, u_bounds=(-3, 3), seed=1)
    on = run_excitation_loop(TRUTH, INITIAL, excitation=True, **kw)
    off = run_excitation_loop(TRUTH, INITIAL, excitation=False, **kw)
    assert on.samples_to_requirement is not None and on.samples_to_requirement <= 250
    assert on.application_ok
    assert off.samples_to_requirement is None and not off.application_ok
    assert min(e["v_app"] for e in off.estimates) > 1.0 / GAMMA
    assert on.tracking_cost > off.tracking_cost


@pytest.mark.slow
def test_excitation_loop_meets_alpha_in_a_monte_carlo(setup):
    """30 noise realizations: the fraction of runs whose first re-identified model meets the
    requirement is ≥ α − 3 standard errors."""
    cost, R = setup
    ok = []
    for seed in range(30):
        run = run_excitation_loop(TRUTH, INITIAL, reference=1.0, steps=350, warmup=150, lambda0=LAMBDA0,
                                  cost=cost, gamma=GAMMA, requirement=R, horizon=10, window=200,
                                  reidentify_every=50, u_bounds=(-3, 3), seed=seed)
        ok.append(run.samples_to_requirement == 200)
    p = np.mean(ok)
    assert p >= 0.95 - 3 * np.sqrt(0.95 * 0.05 / 30)


def test_mpcx_linear_scenario_end_to_end(tmp_path):
    """idmpc mpc mpcx-linear: result.json's keys, the excitation cheaper than stopping for a
    separate PRBS experiment of the same information over the window it informs, the figures and
    the report; a bad field is an input error (exit 2) naming it."""
    import json

    from idmpc.cli import main

    out = tmp_path / "x"
    assert main(["mpc", "mpcx-linear", "--set", "validation.runs=2", "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    rid, ex = r["reidentification"], r["excitation"]
    assert rid["application_ok"] is True and rid["samples_to_requirement"] == 200
    assert rid["without_excitation"]["samples_to_requirement"] is None
    assert ex["cost"] > 0 and ex["tracking_cost_first_window"] < r["separate_experiment"]["tracking_cost"]
    assert r["validation"]["runs"] == 2
    for name in ("excitation.png", "report.html", "trajectory.csv"):
        assert (out / name).is_file()
    assert main(["mpc", "mpcx-linear", "--set", "initial.b=[0.3, 0.1]", "--out", str(tmp_path / "y")]) == 2
    assert main(["mpc", "mpcx-linear", "--method", "nmpc", "--out", str(tmp_path / "z")]) == 2


def test_requirement_follows_the_reidentified_model(tmp_path):
    """application.update_requirement: V''_app and λ̂ re-evaluated at each re-identified model;
    the requirement moves toward the truth's (whose V''_app is larger along f), every window
    meets it, and most re-identified models are good enough. (Each one is with probability
    ≥ α = 0.95; one run's last estimate is a single Bernoulli draw, so the α-claim itself is
    checked by Monte Carlo in test_excitation_loop_meets_alpha_in_a_monte_carlo.)"""
    import json

    from idmpc.cli import main

    out = tmp_path / "u"
    assert main(["mpc", "mpcx-linear", "--set", "validation.runs=0", "--set",
                 "application.update_requirement=true", "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    est = r["reidentification"]["estimates"]
    assert all("requirement" in e for e in est) and all(e["window_met"] for e in est)
    # 6 estimates, each good with probability ≥ 0.95: were they independent (the windows
    # overlap), 4 or fewer good would have probability < 0.033
    assert sum(e["v_app"] <= 1 / 3000.0 for e in est) >= 5
    R0 = np.array(r["requirement"]["matrix"])
    R_last = np.array(est[-1]["requirement"])
    assert R_last[1, 1] > 1.5 * R0[1, 1]
