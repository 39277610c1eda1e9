"""V_app and its Hessian estimators against closed forms (theory §9)."""

import warnings
from dataclasses import dataclass

import numpy as np
import pytest

import idmpc
from idmpc.application import (
    ApplicationCost,
    central_difference_hessian,
    choose_steps,
    classification_agreement,
    contour_figure,
    contour_grid,
    ellipsoid_hessian,
    quadratic_fit_hessian,
)
from idmpc.control import MPCSettings, PController

SQUARE = np.where((np.arange(100) // 10) % 2 == 0, 1.0, -1.0)


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize("nb", [2, 5, 10])
def test_p_control_fir_stationary_hessian_equals_closed_form(nb):
    """V = ((y∞(θ) − y∞(θ₀))/y∞(θ₀))², y∞ = KS/(1+KS), S = Σb ⇒ V'' = c 11ᵀ,
    c = 2 / (S² (1 + K S)²)."""
    b0 = np.linspace(0.6, 0.1, nb) / nb
    K = 1.5
    V = ApplicationCost(idmpc.fir(b0), PController(K), np.ones(10), semantics="model",
                        metric="stationary")
    S = b0.sum()
    c = 2.0 / (S**2 * (1 + K * S) ** 2)
    est = central_difference_hessian(V, gamma=100, richardson=True)
    assert _rel(est.matrix, c * np.ones((nb, nb))) < 1e-6
    assert est.evaluations >= 2 * nb**2 + 1
    np.testing.assert_allclose(est.eigenvalues[-1], c * nb, rtol=1e-6)  # rank one


@dataclass(frozen=True)
class Quadratic:
    Q: np.ndarray
    theta0: np.ndarray

    def __call__(self, theta):
        d = np.asarray(theta) - self.theta0
        return 0.5 * d @ self.Q @ d


def test_all_estimators_agree_on_a_quadratic():
    rng = np.random.default_rng(3)
    M = rng.standard_normal((4, 4))
    Q = M @ M.T + 0.5 * np.eye(4)
    f = Quadratic(Q, np.array([0.5, -1.0, 2.0, 0.1]))
    ests = [central_difference_hessian(f, gamma=50), central_difference_hessian(f, gamma=50, richardson=True),
            quadratic_fit_hessian(f, gamma=50, seed=1), ellipsoid_hessian(f, gamma=50, seed=2)]
    for est in ests:
        assert _rel(est.matrix, Q) < 1e-6, est.method
        assert est.evaluations > 0 and est.seconds >= 0


@pytest.fixture(scope="module")
def fir_mpc():
    return ApplicationCost(idmpc.fir([1.0, 0.5]), MPCSettings(horizon=10, input_weight=0.01), SQUARE)


def test_estimators_agree_on_fir_under_mpc(fir_mpc, tmp_path):
    gamma = 1e4  # a small application set, where V_app is nearly quadratic
    cd = central_difference_hessian(fir_mpc, gamma=gamma)
    rich = central_difference_hessian(fir_mpc, gamma=gamma, richardson=True)
    fit = quadratic_fit_hessian(fir_mpc, gamma=gamma, seed=1)
    ell = ellipsoid_hessian(fir_mpc, gamma=gamma, seed=2)
    # central vs Richardson: the truncation error of the central estimate
    assert _rel(cd.matrix, rich.matrix) < 1e-3
    # fit and ellipsoid sample the whole set V ≤ 1/γ: they see its non-quadratic part
    assert _rel(fit.matrix, rich.matrix) < 0.05
    assert _rel(ell.matrix, rich.matrix) < 0.1
    acc = classification_agreement(fir_mpc, rich, gamma, seed=4, n_points=300)
    assert acc["agreement"] > 0.9
    semi = np.sqrt(2 / (gamma * np.linalg.eigvalsh(rich.matrix))).max() * 1.5
    grid = contour_grid(fir_mpc, fir_mpc.theta0, [semi, semi], n=21)
    for suffix in ("png", "svg"):
        path = contour_figure(tmp_path / f"hessian.{suffix}", grid, [cd, fit, ell], gamma, fir_mpc.theta0)
        assert path.stat().st_size > 2000


def test_unstable_closed_loop_gives_inf_not_nan():
    V = ApplicationCost(idmpc.fir([0.5, 0.3]), PController(1.0), SQUARE, semantics="model")
    assert V([3.0, 3.0]) == np.inf  # 1 + K G(z) with b = (3, 3): a root outside the circle
    W = ApplicationCost(idmpc.fir([1.0, 0.5]), MPCSettings(horizon=10), SQUARE)
    assert W([-1.0, 0.5]) == np.inf  # the sign of the gain wrong: the MPC destabilizes the plant


def test_step_search_shrinks_on_instability():
    @dataclass(frozen=True)
    class Cliff:
        theta0: np.ndarray

        def __call__(self, theta):
            d = np.asarray(theta) - self.theta0
            return np.inf if np.max(np.abs(d)) > 1e-4 else float(d @ d)

    h, vals, _ = choose_steps(Cliff(np.array([1.0, 2.0])), target=1e-9)
    assert np.all(h <= 1e-4) and np.all(np.isfinite(vals))


def test_parallel_evaluation_is_identical_to_serial(fir_mpc):
    pts = fir_mpc.theta0 + 0.02 * np.random.default_rng(0).standard_normal((8, 2))
    np.testing.assert_array_equal(fir_mpc.evaluate_many(pts, jobs=1), fir_mpc.evaluate_many(pts, jobs=2))


def test_checks_warn_with_numbers():
    def offset(run, base):
        return 1.0 + float(np.mean((run.y - base.y) ** 2))

    def signed(run, base):
        return float(np.mean(run.y - base.y))

    model = idmpc.fir([1.0, 0.5])
    with pytest.warns(UserWarning, match=r"V_app\(θ₀\) = 1 ≠ 0"):
        ApplicationCost(model, MPCSettings(horizon=5), SQUARE, metric=offset).check()
    with pytest.warns(UserWarning, match="gradient of V_app at θ₀ is not ≈ 0"):
        ApplicationCost(model, PController(0.5), np.ones(30), semantics="model", metric=signed).check()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        info = ApplicationCost(model, MPCSettings(horizon=5), SQUARE).check()
    assert info["value"] == 0.0


def test_application_unstable_at_theta0_is_an_error():
    with pytest.raises(ValueError, match="unstable at θ₀"):
        ApplicationCost(idmpc.fir([1.0, 1.0]), PController(1.5), np.ones(20), semantics="model")


def test_constrained_mpc_application_is_finite_and_zero_at_theta0():
    V = ApplicationCost(idmpc.fir([1.0, 0.5]),
                        MPCSettings(horizon=10, u_bounds=(-1.2, 1.2), du_bounds=(-0.8, 0.8)), SQUARE)
    assert V(V.theta0) == 0.0
    assert 0 < V([1.05, 0.5]) < np.inf


def test_checkpointed_hessian_resumes_without_reevaluating(tmp_path):
    from idmpc.application.checkpoint import CheckpointedCost

    cost = ApplicationCost(idmpc.fir([1.0, 0.5]), MPCSettings(horizon=8), SQUARE)
    ref = central_difference_hessian(cost, gamma=50)
    log = tmp_path / "h.jsonl"
    first = central_difference_hessian(CheckpointedCost(cost, log), gamma=50)
    n_logged = len(log.read_text().splitlines())
    assert n_logged == len({line for line in log.read_text().splitlines()})  # no duplicates

    class Counting:
        def __init__(self, c):
            self.c, self.calls = c, 0

        def __call__(self, theta):
            self.calls += 1
            return self.c(theta)

        def __getattr__(self, name):
            return getattr(self.c, name)

    counting = Counting(cost)
    again = central_difference_hessian(CheckpointedCost(counting, log), gamma=50)
    assert counting.calls == 0  # everything came from the log
    np.testing.assert_array_equal(first.matrix, ref.matrix)
    np.testing.assert_array_equal(again.matrix, ref.matrix)


@pytest.mark.parametrize("method", ["central", "richardson", "fit", "ellipsoid"])
def test_hessian_settings_estimate_a_quadratics_hessian_by_each_method(method):
    """HessianSettings names each estimator: on ½ΔᵀQΔ every one of them returns Q (the
    analytic Hessian), each with the settings it reads."""
    from idmpc.application import HESSIAN_METHODS, HessianSettings

    rng = np.random.default_rng(5)
    M = rng.standard_normal((3, 3))
    Q = M @ M.T + 0.5 * np.eye(3)
    f = Quadratic(Q, np.array([0.5, -1.0, 2.0]))
    own = {"level": 0.02} if "level" in HESSIAN_METHODS[method] else {"points": 80, "seed": 4}
    est = HessianSettings(method=method, **own).estimate(f, gamma=50)
    assert _rel(est.matrix, Q) < 1e-6, method


def test_hessian_settings_refuse_a_setting_the_method_ignores():
    from idmpc.application import HessianSettings
    from idmpc.errors import InputError

    with pytest.raises(InputError, match="does not apply to method 'fit'") as err:
        HessianSettings(method="fit", level=0.2)
    assert err.value.field == "level"
    with pytest.raises(InputError, match="seed does not apply"):
        HessianSettings(method="central", seed=3)
