"""Information matrices: closed forms, sample averages with Monte Carlo error bars."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import idmpc
from idmpc.identification import (
    arx_information,
    fir_information,
    information_basis,
    information_matrix,
    line_information_basis,
)
from idmpc.spectra import AutoregressiveSpectrum, LineSpectrum, MovingAverageSpectrum


def _ma(h):
    h = np.asarray(h, dtype=float)
    return np.array([h[: h.size - k] @ h[k:] for k in range(h.size)])


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("nb", [1, 3, 6])
@pytest.mark.parametrize("h", [[1.0], [1.0, 0.6], [0.5, -0.3, 0.8, 0.1]])
def test_fir_information_equals_toeplitz_closed_form(nb, h):
    c = _ma(h)
    model = idmpc.fir(np.linspace(1.0, 0.2, nb))
    general = information_matrix(model, MovingAverageSpectrum(c), lambda0=0.3)
    assert _rel(general, fir_information(c, nb)) < 1e-8


@pytest.mark.parametrize(
    "a, b, h, nk",
    [([-0.7], [1.0, 0.5], [1.0], 1), ([-1.2, 0.5], [0.3, -0.2, 0.4], [1.0, 0.5, -0.2], 1),
     ([0.4], [2.0], [0.7, 0.7], 2)],
)
def test_arx_information_equals_lyapunov_closed_form(a, b, h, nk):
    model = idmpc.arx(a, b, nk=nk)
    general = information_matrix(model, MovingAverageSpectrum(_ma(h)), lambda0=0.2)
    assert _rel(general, arx_information(a, b, 0.2, h, nk=nk)) < 1e-8


def test_arx_noise_alone_informs_the_a_parameters():
    # u = 0 (zero spectrum): I is zero on the b block but not on the a block.
    I = information_matrix(idmpc.arx([-0.7], [1.0, 0.5]), MovingAverageSpectrum([0.0]), 0.1)
    assert I[0, 0] == pytest.approx(0.1 / (1 - 0.49), rel=1e-12)  # E y² of the AR(1) noise
    np.testing.assert_allclose(I[1:, :], 0.0, atol=1e-15)


def _batch_mean_check(J, I, batches=25, k=4.5):
    """E ψψᵀ by batch means: every entry within k standard errors of I."""
    N, d = J.shape
    prods = (J[:, :, None] * J[:, None, :]).reshape(batches, N // batches, d, d).mean(axis=1)
    mean, se = prods.mean(axis=0), prods.std(axis=0, ddof=1) / np.sqrt(batches)
    z = np.abs(mean - I) / np.maximum(se, 1e-300)
    assert np.max(z) < k, f"max |mean − I| / se = {np.max(z):.2f}"
    return z


def _spring(theta):
    k, c = theta[0], theta[1]
    A = np.array([[0.0 * k, 1.0 + 0.0 * k], [-k, -c]])
    return A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))


SAMPLE_CASES = {
    "oe": idmpc.output_error([1.0, 0.5], [-0.7]),
    "armax": idmpc.armax([-0.5], [1.0, 0.3], [0.4]),
    "bj": idmpc.box_jenkins([0.8, 0.2], [0.3], [-0.6], [-0.5]),
    "greybox": idmpc.GreyBoxModel(_spring, [4.0, 0.8], ("k", "c"), 0.1),
}


@pytest.mark.parametrize("name", SAMPLE_CASES)
def test_information_equals_sample_psi_psi_of_long_data(name):
    model = SAMPLE_CASES[name]
    lam, N = 0.2, 100_000
    rng = np.random.default_rng(11)
    spectrum = AutoregressiveSpectrum([-0.5], 0.75)  # coloured input, R(0) = 1
    u = idmpc.realize(spectrum, N, seed=rng).values
    e = np.sqrt(lam) * rng.standard_normal(N)
    _, J = model.residual_jacobian(model.simulate(u, e), u)
    J = -J[1000:]  # ψ = −∂ε/∂θ, transient dropped
    J = J[: (J.shape[0] // 25) * 25]
    _batch_mean_check(J, information_matrix(model, spectrum, lam))


def test_information_is_affine_in_the_correlations():
    model = idmpc.box_jenkins([0.8, 0.2], [0.3], [-0.6], [-0.5])
    basis = information_basis(model, 0.2, 4)
    c1, c2 = _ma([1.0, 0.5, 0.2, 0.1]), _ma([0.3, -0.4, 0.0, 0.2])
    lhs = basis.evaluate(0.3 * c1 + 0.7 * c2) - basis.noise
    rhs = 0.3 * (basis.evaluate(c1) - basis.noise) + 0.7 * (basis.evaluate(c2) - basis.noise)
    assert _rel(lhs, rhs) < 1e-12


def test_line_spectrum_information_matches_periodic_input_exactly():
    # A multisine over whole periods has exact sample correlations: the sample
    # Σψψᵀ/N of the noise-free part equals the line formula (steady state).
    model = idmpc.output_error([1.0, 0.5], [-0.7])
    P = 64
    w = 2 * np.pi * np.array([0, 3, 10, 32]) / P
    a = np.array([0.2, 0.5, 0.2, 0.1])
    sig = idmpc.multisine(P * 40, w, a, period=P)
    _, J = model.residual_jacobian(model.simulate(sig.values), sig.values)
    J = J[P * 20 :]  # transient e^{−20·64·0.36} gone
    sample = J.T @ J / J.shape[0]
    formula = line_information_basis(model, 0.1, w).evaluate(a)
    assert _rel(sample, formula) < 1e-10


def test_integrator_makes_white_noise_information_infinite():
    with pytest.raises(idmpc.StabilityError, match="integrator"):
        information_matrix(idmpc.dc_motor(), idmpc.white_spectrum(1.0), 1e-4)
    # A line spectrum away from ω = 0 is fine.
    I = information_matrix(idmpc.dc_motor(), LineSpectrum([0.2, 0.5], [0.5, 0.5]), 1e-4)
    assert np.all(np.linalg.eigvalsh(I) >= -1e-12 * np.max(np.abs(I)))


@settings(max_examples=25, deadline=None)
@given(
    a1=st.floats(-0.9, 0.9), b=st.lists(st.floats(-2, 2), min_size=1, max_size=3),
    c1=st.floats(-0.9, 0.9), h=st.lists(st.floats(-1, 1), min_size=1, max_size=4),
)
def test_information_is_symmetric_psd(a1, b, c1, h):
    h = np.asarray(h)
    if np.sum(h**2) < 1e-3 or np.max(np.abs(b)) < 1e-3:
        return
    model = idmpc.armax([a1], b, [c1])
    I = information_matrix(model, MovingAverageSpectrum(_ma(h)), 0.5)
    np.testing.assert_allclose(I, I.T, atol=1e-12 * np.max(np.abs(I)))
    assert np.min(np.linalg.eigvalsh(I)) >= -1e-10 * np.max(np.abs(I))


def test_ar_spectrum_information_equals_ma_of_long_order():
    # The AR(1) spectrum's correlations 0.5^k truncated at high order give the same I.
    model = idmpc.output_error([1.0, 0.5], [-0.7])
    ar = AutoregressiveSpectrum([-0.5], 0.75)
    ma = MovingAverageSpectrum(ar.correlation(np.arange(60)))
    assert _rel(information_matrix(model, ar, 0.1), information_matrix(model, ma, 0.1)) < 1e-12
