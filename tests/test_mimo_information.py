"""The information of a multivariable experiment, affine in the input's matrix spectrum,
against the sample information (1/N) Σ ψ Λ⁻¹ ψᵀ of simulated experiments: exactly for a
multisine over whole periods, within Monte Carlo error bars (batch means, 4 standard
errors) for a moving-average input and for the noise's share."""

import numpy as np
import pytest
from tests.test_mimo_models import random_system

import idmpc
from idmpc.identification.mimo_information import line_information, mimo_information_basis
from idmpc.models.state_filter import predictor_sensitivities

LAM = np.array([[0.09, 0.03], [0.03, 0.16]])


def structure():
    """The canonical structure and its own model (the derivatives are in its basis)."""
    s, _ = idmpc.canonical_form(random_system(seed=2))
    m = s.matrices()
    return s, m.with_noise(m.K, LAM)


def sample_information(model, s, y, u, skip=200):
    """(1/N) Σ ψ_t Λ⁻¹ ψ_tᵀ over samples after ``skip``, and its per-entry standard error by
    batch means (20 batches)."""
    _, dy = predictor_sensitivities(model, s.derivatives(), y, u)
    Li = np.linalg.inv(np.linalg.cholesky(LAM))
    psi = np.einsum("ab,tbd->tad", Li, dy[skip:])             # whitened ψ, (N, ny, d)
    terms = np.einsum("tad,tae->tde", psi, psi)
    batches = np.array([b.mean(axis=0) for b in np.array_split(terms, 20)])
    return terms.mean(axis=0), batches.std(axis=0, ddof=1) / np.sqrt(20)


def test_line_information_is_the_sample_information_of_a_multisine():
    s, m = structure()
    rng = np.random.default_rng(0)
    P = 400
    k = np.array([3, 17, 41, 90])
    w = 2 * np.pi * k / P
    c = rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2))
    t = np.arange(20 * P)
    u = np.real(np.exp(1j * np.outer(t, w)) @ c)               # Σ_k Re(c_k e^{iω_k t})
    y = m.simulate(u)                                          # e = 0: ψ is the input's share only
    info, _ = sample_information(m, s, y, u, skip=10 * P)
    powers = np.einsum("ka,kb->kab", c, c.conj()) / 2
    expected = line_information(s, w, powers, noise_covariance=LAM) - \
        mimo_information_basis(s, 0, noise_covariance=LAM).noise
    np.testing.assert_allclose(info, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())
    # the input covariance the lines promise
    np.testing.assert_allclose(u.T @ u / u.shape[0], powers.sum(axis=0).real, rtol=1e-9)


def test_ma_basis_is_the_sample_information_of_filtered_noise():
    s, m = structure()
    rng = np.random.default_rng(1)
    h = np.array([[[1.0, 0.3], [0.0, 0.8]], [[0.5, -0.4], [0.6, 0.2]], [[-0.3, 0.0], [0.2, 0.4]]])
    M = h.shape[0] - 1
    R = np.array([sum(h[j + kk] @ h[j].T for j in range(M + 1 - kk)) for kk in range(M + 1)])
    N = 60_000
    wn = rng.standard_normal((N + M, 2))
    u = sum(wn[M - j:N + M - j] @ h[j].T for j in range(M + 1))
    np.testing.assert_allclose(u[: -1].T @ u[1:] / N, R[1].T, atol=0.03)   # R_1 = E u(t+1) u(t)ᵀ
    y = m.simulate(u)
    info, se = sample_information(m, s, y, u)
    basis = mimo_information_basis(s, M, noise_covariance=LAM)
    expected = basis.information(R) - basis.noise
    # (the K columns are zero in both, up to the rounding of ε = y − ŷ ≈ 1e-13 on noise-free data)
    floor = 1e-12 * np.abs(expected).max()
    assert np.all(np.abs(info - expected) <= 4 * se + floor), np.max(np.abs(info - expected) / (se + floor))


def test_noise_share_is_the_sample_information_of_the_innovations():
    s, m = structure()
    rng = np.random.default_rng(2)
    N = 60_000
    e = rng.standard_normal((N, 2)) @ np.linalg.cholesky(LAM).T
    u = np.zeros((N, 2))
    y = m.simulate(u, e)
    info, se = sample_information(m, s, y, u)
    noise = mimo_information_basis(s, 0, noise_covariance=LAM).noise
    floor = 1e-12 * np.abs(noise).max()
    assert np.all(np.abs(info - noise) <= 4 * se + floor), np.max(np.abs(info - noise) / (se + floor))
    # output error: no noise share
    oe, _ = idmpc.canonical_form(m.with_noise(None, LAM), noise=False)
    assert np.abs(mimo_information_basis(oe, 0, noise_covariance=LAM).noise).max() == 0


def test_information_is_affine_and_positive():
    s, _ = structure()
    basis = mimo_information_basis(s, 2, noise_covariance=LAM)
    R1 = np.array([np.eye(2), 0.3 * np.ones((2, 2)), np.zeros((2, 2))])
    R2 = np.array([[[2.0, 0.5], [0.5, 1.0]], np.zeros((2, 2)), [[0.1, 0.0], [0.2, 0.0]]])
    I1, I2, I12 = (basis.information(R) for R in (R1, R2, R1 + R2))
    np.testing.assert_allclose(I12 - basis.noise, (I1 - basis.noise) + (I2 - basis.noise), rtol=1e-12)
    # white noise of unit power on both inputs informs every canonical parameter
    assert np.linalg.eigvalsh(basis.information(np.array([np.eye(2), *np.zeros((2, 2, 2))])))[0] > 0
    with pytest.raises(idmpc.InputError, match="noise covariance"):
        mimo_information_basis(s, 1)
