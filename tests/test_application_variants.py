"""Design applications as users state them: an MPC that measures the plant's state, a
reference given by its samples, and a design with no application at all."""

import json

import numpy as np
import pytest

import idmpc
from idmpc.application import central_difference_hessian
from idmpc.cli import main


def _independent_state_mpc_cost(theta0, reference, horizon, lam):
    """V_app (controller semantics, mse) of a FIR(2) plant under the MPC that measures the
    plant's state (u_{k−1}, u_{k−2}), written from the definition: at every k solve
        min Σ_{j=1..T} (r_{k+j} − ŷ_{k+j})² + λ Σ_{j=0..T−1} u_{k+j}²,  ŷ = b₁ u_{·−1} + b₂ u_{·−2}
    by least squares and apply u_k; no disturbance estimate."""
    r = np.asarray(reference, float)
    N = r.size

    def loop(b_model):
        b1, b2 = b_model
        # ŷ_{k+j} = b1 u_{k+j−1} + b2 u_{k+j−2}: linear in U = (u_k … u_{k+T−1}) plus the state
        M = np.zeros((horizon, horizon))
        for j in range(1, horizon + 1):
            M[j - 1, j - 1] = b1
            if j >= 2:
                M[j - 1, j - 2] = b2
        A = np.vstack([M, np.sqrt(lam) * np.eye(horizon)])
        u = np.zeros(N + 2)           # u[i + 2] is u_i; u_{−1} = u_{−2} = 0
        y = np.zeros(N)
        for k in range(N):
            y[k] = theta0[0] * u[k + 1] + theta0[1] * u[k]     # the true plant
            free = np.zeros(horizon)
            free[0] = b2 * u[k + 1]                            # ŷ_{k+1} gets b2 u_{k−1}
            R = r[np.minimum(np.arange(k + 1, k + horizon + 1), N - 1)]
            U = np.linalg.lstsq(A, np.concatenate([R - free, np.zeros(horizon)]), rcond=None)[0]
            u[k + 2] = U[0]
        return y

    base = loop(theta0)
    return lambda theta: float(np.mean((loop(np.asarray(theta)) - base) ** 2))


def test_state_measuring_mpc_matches_an_independent_closed_loop():
    theta0 = np.array([1.0, 0.5])
    r = np.where((np.arange(60) // 10) % 2 == 0, 1.0, -1.0)
    settings = idmpc.MPCSettings(horizon=8, input_weight=0.05, estimator="state")
    cost = idmpc.ApplicationCost(idmpc.fir(theta0), settings, r)
    ref = _independent_state_mpc_cost(theta0, r, 8, 0.05)
    for theta in ([1.1, 0.45], [0.9, 0.6], [1.02, 0.5]):
        assert cost(theta) == pytest.approx(ref(theta), rel=1e-9, abs=1e-14)
    # V'' by the same difference scheme on both implementations (the independence is V_app's)
    est = central_difference_hessian(cost, gamma=50.0)
    H_ref = central_difference_hessian(ref, theta0, steps=est.info["steps"]).matrix
    np.testing.assert_allclose(est.matrix, H_ref, rtol=1e-6, atol=1e-6 * np.abs(H_ref).max())
    # and it is a different controller from the observer MPC (which estimates an output disturbance)
    observer = idmpc.ApplicationCost(idmpc.fir(theta0), idmpc.MPCSettings(horizon=8, input_weight=0.05), r)
    assert abs(observer([1.1, 0.45]) - cost([1.1, 0.45])) > 1e-3 * cost([1.1, 0.45])


def test_state_estimator_needs_a_model_whose_state_is_measured():
    oe = idmpc.output_error([0.5], [-0.8])
    with pytest.raises(idmpc.InputError, match="'state' needs a FIR or ARX model"):
        idmpc.MPCSettings(estimator="state").design(oe)
    with pytest.raises(idmpc.InputError, match="estimator must be"):
        idmpc.MPCSettings(estimator="kalman")


def test_a_scenario_with_the_state_measured_designs(tmp_path):
    out = tmp_path / "st"
    assert main(["design", "arx-mpc", "--mc", "50", "--no-figures", "--set", "application.estimator=state",
                 "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["scenario"]["application"]["estimator"] == "state"
    assert res["design"]["status"] == "optimal"


OE_VARIANCE = """  # the built-in oe-variance, with fewer runs
name = "oe-variance-test"
seed = 1
[model]
structure = "oe"
b = [0.5, 0.3]
f = [-1.2, 0.5]
lambda0 = 0.1
[application]
controller = "none"
[experiment]
N = 500
alpha = 0.95
[design]
family = "moving_average"
order = 10
[[design.constraints]]
kind = "variance"
bound = 0.01
[validation]
runs = 300
"""


def test_a_design_with_no_application_keeps_its_variance_bound(tmp_path):
    (tmp_path / "s.toml").write_text(OE_VARIANCE)
    out = tmp_path / "none"
    assert main(["design", str(tmp_path / "s.toml"), "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["hessian"] is None and res["design"]["active_constraints"] == ["frequency_variance"]
    check = res["validation"]["constraints"]["frequency_variance"]
    # the Monte Carlo variance of Ĝ at the worst frequency meets the bound within 3 standard errors
    assert check["max_ratio"] <= 1.0 + 3 * check["stderr"]
    assert res["validation"]["fraction_in_app_ellipsoid"] is None
    assert (out / "spectrum.png").exists() and not (out / "ellipses.png").exists()
    (tmp_path / "bad.toml").write_text(OE_VARIANCE.replace(
        '[[design.constraints]]\nkind = "variance"\nbound = 0.01\n', ""))
    assert main(["design", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "bad")]) == 2
    # and an estimate cannot be checked against an application that does not exist
    from idmpc.scenario.kinds import parse_scenario
    from idmpc.studies.check import check_against_scenario

    est = idmpc.identify(idmpc.output_error([0.5, 0.3], [-1.2, 0.5]), idmpc.IOData(
        np.random.default_rng(0).standard_normal(200), np.random.default_rng(1).standard_normal(200)))
    import tomllib

    with pytest.raises(idmpc.InputError, match="not a controller to simulate"):
        check_against_scenario(est, parse_scenario(tomllib.loads(OE_VARIANCE)), samples=10)
