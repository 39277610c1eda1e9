"""Identification: Monte Carlo covariance and coverage against λ0 (N I)⁻¹ and α."""

import numpy as np
import pytest
from scipy.stats import chi2

import idmpc
from idmpc.identification import information_matrix, line_information_basis

RUNS = 500
ALPHA = 0.95


def _periodic_input(P, periods, seed):
    """A multisine with all lines of period P (flat spectrum, random phases):
    its sample correlations over whole periods are exact, so N·I is known exactly."""
    k = np.arange(1, P // 2 + 1)
    a = np.full(k.size, 1.0 / k.size)
    sig = idmpc.multisine(P * periods, 2 * np.pi * k / P, a, period=P, phases="random", seed=seed)
    return sig, 2 * np.pi * k / P, a


def _mc(model, lam, u, skip, runs=RUNS, seed=0, **kw):
    est, covs = [], []
    children = np.random.SeedSequence(seed).spawn(runs)
    for child in children:
        e = np.sqrt(lam) * np.random.default_rng(child).standard_normal(u.size)
        fit = idmpc.identify(model, model.simulate(u, e), u, skip=skip, **kw)
        est.append(fit.theta)
        covs.append(fit.covariance)
    return np.array(est), np.array(covs)


def _check_covariance(est, theta0, predicted):
    """Whitened sample covariance W = L⁻¹ S L⁻ᵀ ≈ I: entries within 4.5 σ_MC,
    σ(W_ii) = √(2/M), σ(W_ij) = √(1/M) for Gaussian θ̂."""
    M, d = est.shape
    L = np.linalg.cholesky(predicted)
    z = np.linalg.solve(L, (est - theta0).T).T
    W = z.T @ z / M  # about θ₀: the estimator is (asymptotically) unbiased
    sd = np.where(np.eye(d, dtype=bool), np.sqrt(2.0 / M), np.sqrt(1.0 / M))
    dev = np.abs(W - np.eye(d)) / sd
    assert np.max(dev) < 4.5, f"whitened covariance\n{W}\ndeviation/σ\n{dev}"
    # unbiasedness: mean of z within 4.5 standard errors
    assert np.max(np.abs(z.mean(axis=0)) * np.sqrt(M)) < 4.5
    return z


def _check_coverage(z, covs, est, theta0):
    M, d = est.shape
    r2 = chi2.ppf(ALPHA, d)
    sigma = np.sqrt(ALPHA * (1 - ALPHA) / M)
    inside_si = np.mean(np.sum(z**2, axis=1) <= r2)  # E_SI around θ0, predicted covariance
    delta = est - theta0
    own = np.mean([dl @ np.linalg.solve(c, dl) <= r2 for dl, c in zip(delta, covs, strict=True)])
    assert abs(inside_si - ALPHA) <= 3 * sigma, f"E_SI coverage {inside_si} vs {ALPHA} ± {3 * sigma:.4f}"
    assert abs(own - ALPHA) <= 3 * sigma, f"own-ellipsoid coverage {own} vs {ALPHA} ± {3 * sigma:.4f}"


@pytest.mark.parametrize("case", ["fir", "arx", "oe"])
def test_monte_carlo_covariance_and_coverage(case):
    P, periods = 64, 12
    sig, w, a = _periodic_input(P, periods, seed=42)
    u = sig.values
    model = {"fir": idmpc.fir([0.5, 0.3, 0.2]), "arx": idmpc.arx([-0.7], [1.0, 0.5]),
             "oe": idmpc.output_error([1.0, 0.5], [-0.7])}[case]
    lam = 0.1
    skip = P  # first period: transient of the noise-free response (and of the regressors)
    est, covs = _mc(model, lam, u, skip)
    # Asymptotic information of the multisine's line spectrum (exact for whole periods
    # in steady state); N counts the samples in the criterion.
    I = line_information_basis(model, lam, w).evaluate(a)
    N = u.size - skip
    predicted = lam * np.linalg.inv(N * I)
    z = _check_covariance(est, model.theta, predicted)
    _check_coverage(z, covs, est, model.theta)


def test_fir_least_squares_covariance_is_exact_for_white_input():
    # For FIR, cov θ̂ = λ0 (ΦᵀΦ)⁻¹ exactly (given u); the asymptotic formula with
    # white noise is its limit. Compare the estimate's own covariance with both.
    model = idmpc.fir([0.5, 0.3, 0.2])
    u = idmpc.white_noise(5000, 1.0, seed=3).values
    fit = idmpc.identify(model, model.simulate(u), u)
    np.testing.assert_allclose(fit.theta, model.theta, atol=1e-12)  # noise-free: exact
    y = model.simulate(u, np.sqrt(0.1) * np.random.default_rng(1).standard_normal(5000))
    fit = idmpc.identify(model, y, u)
    asym = 0.1 * np.linalg.inv(5000 * information_matrix(model, idmpc.white_spectrum(1.0), 0.1))
    np.testing.assert_allclose(fit.covariance, asym, rtol=0.1, atol=0.05 * asym[0, 0])
    assert fit.lambda_hat == pytest.approx(0.1, rel=0.06)


@pytest.mark.parametrize("structure", ["armax", "bj"])
def test_pem_recovers_noise_models(structure):
    model = {"armax": idmpc.armax([-0.5], [1.0, 0.3], [0.4]),
             "bj": idmpc.box_jenkins([0.8, 0.2], [0.3], [-0.6], [-0.5])}[structure]
    u = idmpc.prbs(4000, seed=2).values
    y = model.simulate(u, np.sqrt(0.2) * np.random.default_rng(5).standard_normal(4000))
    fit = idmpc.pem(model, y, u, theta_init="arx")
    assert fit.converged
    z = (fit.theta - model.theta) / fit.std
    assert np.max(np.abs(z)) < 4.5, (fit.theta, model.theta, fit.std)


def test_dc_motor_grey_box_pem_coverage():
    true = idmpc.dc_motor()
    lam = 1e-4
    u = idmpc.prbs(1000, seed=1).values
    study = idmpc.identification_study(true, lam, u, 200, alpha=ALPHA, seed=9)
    assert study.failures == 0
    assert abs(study.coverage - ALPHA) <= 3 * study.stderr
    assert abs(study.coverage_true - ALPHA) <= 3 * study.stderr


def test_ellipsoid_geometry():
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    ell = idmpc.ConfidenceEllipsoid(np.array([1.0, -1.0]), cov, alpha=0.9)
    pts = ell.boundary(50)
    np.testing.assert_allclose(ell.mahalanobis2(pts), chi2.ppf(0.9, 2), rtol=1e-10)
    lengths, _dirs = ell.axes()
    np.testing.assert_allclose(lengths**2, np.linalg.eigvalsh(cov) * chi2.ppf(0.9, 2))
    assert ell.contains(np.array([1.0, -1.0])) and not ell.contains(np.array([10.0, 10.0]))
    # projection of a 3-D ellipsoid: the shadow contains every projected interior point
    c3 = np.array([[1.0, 0.3, 0.1], [0.3, 2.0, -0.4], [0.1, -0.4, 0.5]])
    e3 = idmpc.ConfidenceEllipsoid(np.zeros(3), c3, 0.95)
    inside = np.random.default_rng(0).multivariate_normal(np.zeros(3), c3, 2000)
    inside = inside[e3.contains(inside)]
    assert np.all(e3.projection(0, 2).contains(inside[:, [0, 2]]))
