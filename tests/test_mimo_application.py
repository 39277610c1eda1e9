"""The thesis's loop for a plant with two inputs and two outputs, end to end: the quadruple
tank whose application is an offset-free MPC built on the identified model. V''_app by
central differences of closed-loop simulations, the least-power moving-average matrix
spectrum that meets the application ellipsoid, a realized signal, and the Monte Carlo proof:
the identified grey box is good enough (V_app(θ̂) ≤ 1/γ) in at least α − 3 SE of the runs,
and white noise of the same power is not."""

import numpy as np
import pytest

import idmpc
from idmpc.application import central_difference_hessian
from idmpc.application.mimo_cost import MIMOApplicationCost
from idmpc.control.mimo_mpc import MIMOMPC
from idmpc.design.mimo_ma import design_mimo_ma, realize_mimo_ma
from idmpc.identification.confidence import chi2_quantile
from idmpc.sim.mimo_loop import simulate_mimo_loop

T, HP, N, NOISE = 300, 20, 1000, 0.02


def _reference():
    r = np.zeros((T + HP, 2))
    r[20:, 0], r[150:, 1] = 0.5, -0.3
    return r


def test_the_mpc_tracks_without_offset_under_model_error():
    gb = idmpc.quadtank_greybox("minimum-phase")
    wrong = gb.with_theta(gb.theta * np.array([1.05, 0.95, 1.1, 0.9])).matrices()
    y, _ = simulate_mimo_loop(gb.matrices(), MIMOMPC(wrong, HP, [1.0, 1.0], [0.1, 0.1]), _reference())
    np.testing.assert_allclose(y[-1], [0.5, -0.3], atol=1e-4)


@pytest.mark.parametrize("point", ["minimum-phase", "non-minimum-phase"])
def test_designed_experiment_keeps_its_alpha_promise_and_white_noise_does_not(point):
    gb = idmpc.quadtank_greybox(point)
    cost = MIMOApplicationCost(gb, _reference(), HP, [1.0, 1.0], [0.1, 0.1])
    assert cost(gb.theta) == 0.0
    gamma, alpha, runs = 1e4, 0.95, 60
    H = central_difference_hessian(cost, gamma=gamma).matrix
    w, V = np.linalg.eigh(H)
    H = (V * np.maximum(w, 0)) @ V.T
    q, _ = chi2_quantile(alpha, "full", H)
    R = gamma * q / 2 * H
    design = design_mimo_ma(gb, N, 10, R + 1e-9 * np.trace(R) * np.eye(4),
                            noise_covariance=NOISE**2 * np.eye(2))
    assert design.margin >= -1e-6
    rng = np.random.default_rng(0)
    true = gb.matrices()
    good = {"design": 0, "white": 0}
    for k in range(runs):
        signals = {"design": realize_mimo_ma(design, N, seed=k),
                   "white": np.sqrt(design.total_power / 2) * rng.standard_normal((N, 2))}
        for name, u in signals.items():
            y = true.simulate(u) + NOISE * rng.standard_normal((N, 2))
            est = idmpc.pem_ss(gb, idmpc.IOData(u, y, Ts=gb.Ts), x0="zero")
            good[name] += cost(est.theta) <= 1 / gamma
    se = np.sqrt(alpha * (1 - alpha) / runs)
    assert good["design"] / runs >= alpha - 3 * se, good
    assert good["white"] / runs < good["design"] / runs - 3 * se, good
