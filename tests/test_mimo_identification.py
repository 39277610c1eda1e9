"""Multivariable identification against independent truth: Monte Carlo coverage of the
reported confidence ellipsoids (within 3 binomial standard errors of α), reported against
sample variances, the subspace order from the singular values, poles within their
uncertainty, agreement with an independent N4SID (nfoursid), the quadruple tank's physical
parameters and its non-minimum-phase zero, and the bad inputs of several channels."""

import numpy as np
import pytest
from scipy.stats import binom, chi2
from tests.test_mimo_models import random_system

import idmpc
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData

ALPHA = 0.95


def coverage_bounds(runs: int, alpha: float = ALPHA) -> float:
    """α − 3 binomial standard errors: the lowest coverage a correct ellipsoid shows."""
    return alpha - 3 * np.sqrt(alpha * (1 - alpha) / runs)


def tank_record(gb, rng, N=1000, noise=0.02):
    """A PRBS-like experiment on both pumps (±0.5 V held 5 samples), level noise 0.02 V."""
    u = np.repeat(0.5 * np.sign(rng.standard_normal((N // 5 + 1, 2))), 5, axis=0)[:N]
    return IOData(u, gb.matrices().simulate(u) + noise * rng.standard_normal((N, 2)), Ts=gb.Ts,
                  input_name=("v1", "v2"), output_name=("y1", "y2"))


@pytest.mark.parametrize("point", ["minimum-phase",
                                   pytest.param("non-minimum-phase", marks=pytest.mark.slow)])
def test_quadtank_greybox_ellipsoids_cover_the_truth(point):
    """200 simulated experiments: the 95 % ellipsoid holds θ₀ in ≥ 0.95 − 3 SE of them, and
    the reported variances are the sample variances within 20 % (the non-minimum-phase
    point is the slow sibling: the same code, 20 s more)."""
    gb = idmpc.quadtank_greybox(point)
    rng = np.random.default_rng(2024)
    runs, hits, thetas, stds = 200, 0, [], []
    start = gb.with_theta(gb.theta * np.array([0.9, 1.1, 1.1, 0.9]))
    for _ in range(runs):
        est = idmpc.pem_ss(start, tank_record(gb, rng), x0="zero")
        hits += est.contains(gb.theta, ALPHA)
        thetas.append(est.theta)
        stds.append(est.std)
    assert hits / runs >= coverage_bounds(runs), hits
    ratio = np.mean(np.square(stds), axis=0) / np.var(thetas, axis=0, ddof=1)
    assert np.all(np.abs(ratio - 1) <= 0.2), ratio
    assert np.abs(np.mean(thetas, axis=0) - gb.theta).max() < 3 * np.std(thetas, axis=0).max()


def test_quadtank_recovers_gammas_pumps_and_the_zero_side_from_two_levels():
    """From data that do not start at rest (x₀ estimated), both operating points: γ₁, γ₂,
    k₁, k₂ within 3 standard errors, and the estimated model's zero outside the unit
    circle exactly when the plant is non-minimum phase."""
    rng = np.random.default_rng(7)
    for point in ("minimum-phase", "non-minimum-phase"):
        gb = idmpc.quadtank_greybox(point)
        d = tank_record(gb, rng, N=1500)
        x0 = np.array([1.0, -0.8, 0.5, 0.6])
        y = gb.matrices().simulate(d.U, x0=x0) + 0.02 * rng.standard_normal((1500, 2))
        d = IOData(d.U, y, Ts=gb.Ts)
        start = gb.with_theta(gb.theta * np.array([0.8, 1.25, 1.2, 0.85]))
        est = idmpc.pem_ss(start, d)
        assert np.all(np.abs(est.theta - gb.theta) <= 3 * est.std), (point, est.theta, est.std)
        np.testing.assert_allclose(est.x0[0], x0, atol=0.15)
        zeros = est.model.zeros()
        assert (np.abs(zeros).max() > 1) == (point == "non-minimum-phase"), zeros
        # starting at rest instead leaves a transient the predictor cannot explain
        biased = idmpc.pem_ss(start, d, x0="zero")
        assert biased.cost > est.cost + 0.05


def _canonical_run(true, s_true, seed, N=1000):
    rng = np.random.default_rng(seed)
    u, e = rng.standard_normal((N, 2)), 0.5 * rng.standard_normal((N, 2))
    d = IOData(u, true.simulate(u, e))
    sub = idmpc.n4sid(d, order=4)
    start, _ = idmpc.canonical_form(sub.model)
    return idmpc.pem_ss(start, d, x0="zero"), sub


def _coverage(runs):
    true = random_system(seed=2)
    s_true, _ = idmpc.canonical_form(true)
    m2, hits = [], 0
    for r in range(runs):
        est, _ = _canonical_run(true, s_true, 1000 + r)
        delta = est.theta - s_true.theta
        m2.append(float(delta @ np.linalg.solve(est.covariance, delta)))
        hits += est.contains(s_true.theta, ALPHA)
    return np.array(m2), hits, s_true.n_params


def test_canonical_state_space_ellipsoids_cover_the_truth():
    """A random stable 2 × 2 order-4 system in its canonical form (24 parameters): 40 runs
    in CI (the 200-run study is the slow sibling). The Mahalanobis distances are χ²(24): their
    mean within 3 standard errors of 24 and the coverage within 3 binomial SE of 0.95."""
    m2, hits, d = _coverage(40)
    assert hits / 40 >= coverage_bounds(40)
    assert abs(m2.mean() - d) <= 3 * np.sqrt(2 * d / 40), m2.mean()


@pytest.mark.slow
def test_canonical_state_space_ellipsoids_cover_the_truth_200_runs():
    m2, hits, d = _coverage(200)
    assert hits / 200 >= coverage_bounds(200)
    assert abs(m2.mean() - d) <= 3 * np.sqrt(2 * d / 200), m2.mean()
    # the distribution, not just its mean: the fraction inside each χ² quantile
    for q in (0.5, 0.9):
        inside = np.mean(m2 <= chi2.ppf(q, d))
        assert abs(inside - q) <= 3 * np.sqrt(q * (1 - q) / 200), (q, inside)


def test_subspace_reads_the_order_and_finds_the_poles():
    """The singular values fall off after the true order; the subspace poles lie within 3
    standard errors (PEM's pole covariance) of the true poles and of PEM's."""
    true = random_system(seed=2)
    s_true, _ = idmpc.canonical_form(true)
    est, sub = _canonical_run(true, s_true, 5, N=2000)
    assert sub.suggested_order == 4
    assert sub.singular_values[3] / sub.singular_values[4] > 3
    poles, cov = est.pole_covariance()
    for p_true in true.poles():
        k = int(np.argmin(np.abs(poles - p_true)))
        sd = np.sqrt(np.trace(cov[k]))
        assert abs(poles[k] - p_true) <= 3 * sd + 1e-12
        assert np.min(np.abs(sub.model.poles() - p_true)) <= 3 * sd
    # the subspace estimate alone is already a sound model of the innovations
    lam = sub.model.noise_covariance
    np.testing.assert_allclose(np.diag(lam), 0.25, rtol=0.15)


def test_subspace_agrees_with_an_independent_n4sid():
    """nfoursid (a separate implementation, MOESP-style weights) on the same data finds the
    same poles within their uncertainty."""
    pd = pytest.importorskip("pandas")
    nfoursid = pytest.importorskip("nfoursid.nfoursid")
    true = random_system(seed=2)
    rng = np.random.default_rng(3)
    N = 2000
    u, e = rng.standard_normal((N, 2)), 0.5 * rng.standard_normal((N, 2))
    y = true.simulate(u, e)
    ours = idmpc.n4sid(IOData(u, y), order=4)
    frame = pd.DataFrame({"u1": u[:, 0], "u2": u[:, 1], "y1": y[:, 0], "y2": y[:, 1]})
    other = nfoursid.NFourSID(frame, output_columns=["y1", "y2"], input_columns=["u1", "u2"],
                              num_block_rows=10)
    other.subspace_identification()
    ss, _ = other.system_identification(rank=4)
    est = idmpc.pem_ss(idmpc.canonical_form(ours.model)[0], IOData(u, y), x0="zero")
    poles, cov = est.pole_covariance()
    for p in np.linalg.eigvals(ss.a):
        k = int(np.argmin(np.abs(poles - p)))
        assert abs(poles[k] - p) <= 4 * np.sqrt(np.trace(cov[k])), (p, poles[k])
        assert np.min(np.abs(ours.model.poles() - p)) <= 4 * np.sqrt(np.trace(cov[k]))


def test_arx_least_squares_covariance_matches_monte_carlo():
    """A 2 × 2 ARX(2, 2, 1) with correlated innovations: coverage of the 95 % ellipsoid of
    all 16 coefficients over 200 runs, and variances within 20 % of the sample variances."""
    A1 = np.array([[-0.5, 0.1], [0.2, -0.3]])
    A2 = np.array([[0.1, 0.0], [0.0, 0.05]])
    B1 = np.array([[1.0, 0.5], [-0.3, 0.8]])
    B2 = np.array([[0.2, 0.0], [0.1, -0.4]])
    L = np.linalg.cholesky(np.array([[0.04, 0.02], [0.02, 0.05]]))
    truth = np.concatenate([np.r_[A1[i], A2[i], B1[i, 0], B2[i, 0], B1[i, 1], B2[i, 1]] for i in range(2)])
    rng = np.random.default_rng(9)
    runs, N, hits, est_all, var_all = 200, 400, 0, [], []
    for _ in range(runs):
        u, e = rng.standard_normal((N, 2)), rng.standard_normal((N, 2)) @ L.T
        y = np.zeros((N, 2))
        for t in range(N):
            y[t] = e[t]
            if t >= 1:
                y[t] += -A1 @ y[t - 1] + B1 @ u[t - 1]
            if t >= 2:
                y[t] += -A2 @ y[t - 2] + B2 @ u[t - 2]
        est = idmpc.arx_mimo(IOData(u, y), 2, 2, 1)
        delta = est.theta - truth
        hits += float(delta @ np.linalg.solve(est.covariance, delta)) <= chi2.ppf(ALPHA, truth.size)
        est_all.append(est.theta)
        var_all.append(est.std ** 2)
    assert hits / runs >= coverage_bounds(runs)
    ratio = np.mean(var_all, axis=0) / np.var(est_all, axis=0, ddof=1)
    assert np.all(np.abs(ratio - 1) <= 0.2), ratio
    # the realization reproduces the ARX equation: its one-step errors are the LS residuals
    m = est.model
    eps = y - m.predict(y, u)
    assert abs(np.var(eps[2:], axis=0) - np.diag(est.noise_covariance)).max() < 0.01


def test_residual_tests_keep_their_false_alarm_rate_and_catch_a_wrong_order():
    """On the true model the per-output tests reject at most their rate 1 − level (+3 SE) on
    fresh data; an order-2 model of the order-4 system fails them."""
    true = random_system(seed=2)
    rng = np.random.default_rng(17)
    rejects, tests, runs = 0, 0, 60
    for _ in range(runs):
        u, e = rng.standard_normal((800, 2)), 0.5 * rng.standard_normal((800, 2))
        v = idmpc.validate_mimo(true.with_noise(true.K, 0.25 * np.eye(2)), IOData(u, true.simulate(u, e)),
                                level=0.95)
        p = np.concatenate([v.whiteness_p, v.independence_p.ravel()])
        rejects += int(np.sum(p < 0.05))
        tests += p.size
    assert rejects / tests <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / tests), rejects / tests
    u, e = rng.standard_normal((2000, 2)), 0.5 * rng.standard_normal((2000, 2))
    d = IOData(u, true.simulate(u, e))
    low = idmpc.n4sid(d, order=2)
    assert not idmpc.validate_mimo(low, d).passed
    good = idmpc.validate_mimo(idmpc.n4sid(d, order=4), d)
    assert good.to_dict()["outputs"]["y1"]["simulation_fit_percent"] > 80


def test_multivariable_bad_inputs_are_named():
    true = random_system(seed=2)
    rng = np.random.default_rng(1)
    u = rng.standard_normal((500, 2))
    d = IOData(u, true.simulate(u, 0.1 * rng.standard_normal((500, 2))))
    s, _ = idmpc.canonical_form(true)
    one_out = IOData(u, d.Y[:, 0])
    with pytest.raises(DimensionError, match="2 inputs and 2 outputs but the data have 2 .* and 1"):
        idmpc.pem_ss(s, one_out)
    const = IOData(np.column_stack([u[:, 0], np.ones(500)]), d.Y)
    with pytest.raises(InputError, match="input 'u2' is constant"):
        idmpc.n4sid(const)
    with pytest.raises(InputError, match="b\\[1,2\\]\\(1\\).*zero|linearly dependent"):
        idmpc.arx_mimo(IOData(np.column_stack([u[:, 0], np.zeros(500)]), d.Y), 1, 1, 1)
    twin = IOData(np.column_stack([u[:, 0], 2 * u[:, 0]]), d.Y)
    with pytest.raises(InputError, match="linearly dependent"):
        idmpc.n4sid(twin)
    with pytest.raises(InputError, match="linearly dependent"):
        idmpc.arx_mimo(twin, 1, 1, 1)
    with pytest.raises(DimensionError, match="nb must be one number or an 2 × 2 table"):
        idmpc.arx_mimo(d, 1, [1, 2, 3], 1)
    with pytest.raises(InputError, match="x0 must be one of"):
        idmpc.pem_ss(s, d, x0="guess")
    with pytest.raises(InputError, match="too few for horizon"):
        idmpc.n4sid(d[:60])


def test_binomial_bound_is_what_it_says():
    # the bound used above is the 3-SE normal approximation, at most 0.3 % one-sided
    assert binom.cdf(np.floor(coverage_bounds(200) * 200), 200, ALPHA) < 0.01


def test_input_delays_are_read_from_a_long_fir_and_applied_by_shifting():
    """A 2 × 2 plant whose inputs act after 3 and 7 samples: the delays are found per pair,
    and once the inputs are shifted a delay-free order-4 model predicts as well as the truth."""
    from idmpc.identification.delays import estimate_delays, shift_inputs

    true = random_system(seed=2)
    rng = np.random.default_rng(4)
    N, delays = 3000, np.array([3, 7])
    u = rng.standard_normal((N, 2))
    late = np.zeros_like(u)
    for j, dj in enumerate(delays):
        late[dj:, j] = u[: N - dj, j]
    y = true.simulate(late, 0.3 * rng.standard_normal((N, 2)))
    d = IOData(u, y)
    # the plant's own first Markov parameter C B is not zero: the first lag after the delay
    # (one sample of the sampled dynamics) is where each pair responds
    found = estimate_delays(d, max_delay=12)
    np.testing.assert_array_equal(found, np.tile(delays + 1, (2, 1)))
    shifted = shift_inputs(d, found.min(axis=0) - 1)
    sub = idmpc.n4sid(shifted, order=4)
    assert sub.suggested_order == 4
    np.testing.assert_allclose(np.diag(sub.model.noise_covariance), 0.09, rtol=0.15)
    with pytest.raises(DimensionError, match="delays must be 2 whole numbers"):
        shift_inputs(d, [1.5, 2])


def _probe_data():
    rng = np.random.default_rng(0)
    return IOData(rng.standard_normal((300, 2)), rng.standard_normal((300, 2)))


@pytest.mark.parametrize("call, message", [
    (lambda d: idmpc.pem_ss("ss", d), "pem_ss takes a multivariable structure"),
    (lambda d: idmpc.canonical_form(np.eye(2)), "canonical_form takes an InnovationsModel"),
    (lambda d: idmpc.pem_ss(idmpc.quadtank_greybox(), d), "sampled at Ts = 2 s, the data at 1 s"),
    (lambda d: idmpc.n4sid(d, order=40), "order 40 needs horizon"),
    (lambda d: idmpc.n4sid([d.U, d.Y]), "n4sid takes an IOData"),
    (lambda d: idmpc.arx_mimo(d, 1, 1.5, 1), "nb must hold whole numbers"),
    (lambda d: idmpc.validate_mimo(idmpc.quadtank_greybox().matrices(), IOData(d.U, d.Y[:, 0])),
     "channel counts must match"),
    (lambda d: idmpc.line_information(idmpc.quadtank_greybox(), [0.1], np.eye(2)[None]), "noise covariance"),
    (lambda d: idmpc.line_information(idmpc.quadtank_greybox(), [4.0], np.eye(2)[None],
                                      noise_covariance=np.eye(2)), "in \\(0, π\\)"),
    (lambda d: idmpc.design_mimo_multisine(idmpc.quadtank_greybox(), 100, [0.1, 0.2], -np.eye(4),
                                           noise_covariance=np.eye(2)), "positive semidefinite"),
    (lambda d: idmpc.design_mimo_multisine(idmpc.quadtank_greybox(), 100, [0.1, 0.2], np.eye(4),
                                           noise_covariance=-np.eye(2)), "positive semidefinite"),
    (lambda d: idmpc.MIMOGreyBox(lambda th: 1 / 0, [1.0], ("a",), 1.0), "ZeroDivisionError"),
    (lambda d: d.remove_levels([1, 2, 3], 0), "u level needs 2 values"),
    (lambda d: IOData(d.U, d.Y, input_name=("a", "a")), "names a channel twice"),
    (lambda d: idmpc.InnovationsModel.from_dict({"A": 1}), "not an innovations model"),
])
def test_careless_calls_of_the_multivariable_api_are_named(call, message):
    with pytest.raises(idmpc.IdmpcError, match=message):
        call(_probe_data())


def test_an_optimizer_stopped_by_its_cap_is_not_called_converged():
    gb = idmpc.quadtank_greybox()
    d = tank_record(gb, np.random.default_rng(5), N=500)
    assert not idmpc.pem_ss(gb.with_theta(gb.theta * 0.7), d, max_nfev=2).converged
    assert idmpc.pem_ss(gb, d).converged
