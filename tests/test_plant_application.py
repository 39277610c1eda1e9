"""V_app of a plant's own MPC: the degradation when the MPC is built on θ instead of θ₀."""

import numpy as np
import pytest

from idmpc.application import central_difference_hessian
from idmpc.application.plant_cost import PlantApplicationCost
from idmpc.identification.plant import PlantModel
from idmpc.nmpc import NMPCSettings
from idmpc.plants import reaction_wheel_pendulum

RWP = reaction_wheel_pendulum()
MODEL = PlantModel(RWP, ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r"))
SETTINGS = NMPCSettings(Ts=0.02, horizon=40, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                        target=[np.pi, 0, 0, 0], wrap=(0,))


@pytest.fixture(scope="module")
def balance():
    return PlantApplicationCost(MODEL, SETTINGS, [np.pi - 0.35, 0, 0, 0], 200)


def test_balance_v_app_is_quadratic_near_theta0(balance):
    th0 = MODEL.theta
    assert balance(th0) == 0.0
    for i in range(3):
        e = np.eye(3)[i] * th0
        v1, v2 = balance(th0 + 1e-3 * e), balance(th0 + 2e-3 * e)
        assert v1 > 0 and v2 / v1 == pytest.approx(4.0, rel=1e-2)   # quadratic, up to an O(s) cubic term
    # the central-difference V'' predicts V_app at 1 % errors to a few per cent
    H = central_difference_hessian(balance, gamma=100.0).matrix
    assert np.linalg.eigvalsh(0.5 * (H + H.T)).min() > -1e-8 * np.abs(H).max()
    rng = np.random.default_rng(0)
    for _ in range(3):
        d = 1e-2 * th0 * rng.standard_normal(3)
        assert balance(th0 + d) == pytest.approx(0.5 * d @ H @ d, rel=0.05)


def test_model_semantics_and_errors(balance):
    model_sem = PlantApplicationCost(MODEL, SETTINGS, [np.pi - 0.35, 0, 0, 0], 200, semantics="model")
    th = MODEL.theta * np.array([1.02, 1.0, 1.0])
    assert model_sem(th) > 0 and model_sem(th) != balance(th)
    assert np.array_equal(balance.evaluate_many([MODEL.theta, th]), [0.0, balance(th)])
    with pytest.raises(ValueError, match="semantics must be"):
        PlantApplicationCost(MODEL, SETTINGS, [np.pi - 0.35, 0, 0, 0], 200, semantics="both")


def test_ad_hessian_equals_richardson_central_differences(balance):
    """V''_app by differentiating the MPC through its optimality conditions (active set of θ₀
    held) against Richardson-extrapolated central differences of the compiled closed loop:
    equal to 1e-5 relative (scale-free: entry over √(H_ii H_jj)); the same for the "model"
    semantics, where θ enters the true plant only."""
    from idmpc.application.plant_ad import ad_hessian

    ad = ad_hessian(balance)
    assert ad.info["replica_deviation"] < 1e-8 and ad.info["samples_with_active_bound"] > 0
    rich = central_difference_hessian(balance, gamma=1e4, richardson=True).matrix
    scale = np.sqrt(np.outer(np.diag(rich), np.diag(rich)))
    assert np.max(np.abs(ad.matrix - rich) / scale) < 1e-5
    model_sem = PlantApplicationCost(MODEL, SETTINGS, [np.pi - 0.35, 0, 0, 0], 120, semantics="model")
    ad_m = ad_hessian(model_sem).matrix
    rich_m = central_difference_hessian(model_sem, gamma=1e4, richardson=True).matrix
    scale = np.sqrt(np.outer(np.diag(rich_m), np.diag(rich_m)))
    assert np.max(np.abs(ad_m - rich_m) / scale) < 1e-5


def test_ad_hessian_refuses_what_it_does_not_cover():
    from idmpc.application.plant_ad import ad_hessian
    from idmpc.errors import UnsupportedError

    s = NMPCSettings(Ts=0.02, horizon=20, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                     rate_weight=[0.5], target=[np.pi, 0, 0, 0], wrap=(0,))
    cost = PlantApplicationCost(MODEL, s, [np.pi - 0.2, 0, 0, 0], 50)
    with pytest.raises(UnsupportedError, match="rate weight"):
        ad_hessian(cost)


def test_linear_plant_v_app_hessian_equals_the_lqr_engines():
    """Oracle: a mass-spring-damper written as a Plant, its unconstrained MPC with the DARE
    terminal weight (which is the LQR of the model), V''_app by automatic differentiation
    through that MPC, against the same quantity computed here from scratch: RK4 step matrices,
    scipy's DARE gain per θ, the closed loop in numpy, Richardson-extrapolated differences of
    its trajectory — equal to 1e-6 (scale-free)."""
    from scipy.linalg import solve_discrete_are

    from idmpc.application.plant_ad import ad_hessian
    from idmpc.plants import Plant

    def f(x, u, p):
        return [x[1], (-p["k"] * x[0] - p["c"] * x[1] + u[0]) / p["mass"]]

    msd = Plant("msd", ("q", "v"), ("F",), f, {"k": 2.0, "c": 0.4, "mass": 1.0}, ((-1e3,), (1e3,)))
    Ts, K = 0.05, 120
    s = NMPCSettings(Ts=Ts, horizon=20, state_weight=[1.0, 0.3], input_weight=[0.1], target=[0.0, 0.0],
                     eps=1e-12, max_iter=100000)
    x0 = np.array([1.0, 0.0])
    cost = PlantApplicationCost(PlantModel(msd, ("k", "c"), Ts=Ts, measured=("q",)), s, x0, K,
                                engine="osqp")
    H_ad = ad_hessian(cost).matrix

    def rk4(th, substeps):
        A = np.array([[0.0, 1.0], [-th[0], -th[1]]])
        B = np.array([[0.0], [1.0]])
        Ah, h = (Ts / substeps) * A, Ts / substeps
        Phi = np.eye(2) + Ah + Ah @ Ah / 2 + Ah @ Ah @ Ah / 6 + Ah @ Ah @ Ah @ Ah / 24
        Gam = h * (np.eye(2) + Ah / 2 + Ah @ Ah / 6 + Ah @ Ah @ Ah / 24) @ B
        Ad, Bd = np.eye(2), np.zeros((2, 1))
        for _ in range(substeps):
            Ad, Bd = Phi @ Ad, Phi @ Bd + Gam
        return Ad, Bd

    Q, R = np.diag([1.0, 0.09]), np.array([[0.01]])
    th0 = np.array([2.0, 0.4])
    A0, B0 = rk4(th0, 20)                                # the true plant's integration

    def loop(th):
        Ad, Bd = rk4(th, 2)                              # the MPC's model
        P = solve_discrete_are(Ad, Bd, Q + 1e-9 * np.eye(2), R + 1e-9)
        gain = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        x, xs = x0.copy(), []
        for _ in range(K):
            x = A0 @ x - B0 @ (gain @ x)
            xs.append(x.copy())
        return np.array(xs)

    def jac(h):
        cols = []
        for i in range(2):
            e = np.zeros(2)
            e[i] = h * th0[i]
            cols.append((loop(th0 + e) - loop(th0 - e)) / (2 * e[i]))
        return np.stack(cols, axis=-1)

    J = (4 * jac(5e-4) - jac(1e-3)) / 3 / np.asarray(msd.x_scale, float)[None, :, None]
    H_lqr = 2.0 / K * np.einsum("kid,kie->de", J, J)
    scale = np.sqrt(np.outer(np.diag(H_lqr), np.diag(H_lqr)))
    assert np.max(np.abs(H_ad - H_lqr) / scale) < 1e-6
