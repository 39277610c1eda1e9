"""Bad input gets a clear error that names the argument and the fix."""

import numpy as np
import pytest

import idmpc
from idmpc.errors import DimensionError, IdentifiabilityError, NotFiniteError, StabilityError


def test_wrong_theta_length_names_structure():
    with pytest.raises(DimensionError, match=r"theta must have na\+nb\+nc\+nd\+nf = 3"):
        idmpc.PolynomialModel(np.ones(2), na=1, nb=2)


def test_column_vector_is_not_broadcast():
    m = idmpc.fir([1.0])
    with pytest.raises(DimensionError, match=r"u must be 1-D .* got shape \(10, 1\).*ravel"):
        m.simulate(np.ones((10, 1)))
    with pytest.raises(DimensionError, match="e must have length 10"):
        m.simulate(np.ones(10), np.ones(9))


def test_non_finite_data_is_refused():
    u = np.ones(20)
    u[3] = np.nan
    with pytest.raises(NotFiniteError, match=r"u contains 1 non-finite values \(first at index \(3,\)\)"):
        idmpc.fir([1.0]).simulate(u)
    with pytest.raises(NotFiniteError, match="b contains 1 non-finite"):
        idmpc.fir([np.inf])


def test_unstable_noise_inverse_is_refused():
    m = idmpc.armax([-0.5], [1.0], [1.5])  # C = 1 + 1.5 q⁻¹: root at −1.5
    with pytest.raises(StabilityError, match=r"C .* root with \|z\| = 1.5 .* predictor is unstable"):
        m.residuals(np.ones(10), np.ones(10))


def test_too_short_data():
    m = idmpc.arx([0.1, 0.2], [1.0, 1.0])
    with pytest.raises(DimensionError, match="N = 4 samples .* cannot determine d = 4"):
        idmpc.identify(m, np.ones(4), np.ones(4))


def test_not_persistently_exciting_input():
    m = idmpc.fir([0.5, 0.3, 0.2])
    u = np.ones(200)  # a constant excites only the sum of the coefficients
    # (skip the start-up samples, whose zero initial conditions do excite the rest)
    with pytest.raises(IdentifiabilityError, match="not persistently exciting .* allow_singular"):
        idmpc.identify(m, m.simulate(u), u, skip=3)
    fit = idmpc.least_squares(m, m.simulate(u), u, skip=3, allow_singular=True,
                              theta_ref=[0.5, 0.3, 0.2])
    assert fit.rank == 1
    np.testing.assert_allclose(fit.theta, [0.5, 0.3, 0.2], atol=1e-9)
    with pytest.raises(ValueError, match="rank 1 < d = 3"):
        fit.ellipsoid()


def test_negative_variances_and_powers():
    with pytest.raises(ValueError, match=r"lambda0 must be > 0, got -1.0"):
        idmpc.information_matrix(idmpc.fir([1.0]), idmpc.white_spectrum(1.0), -1.0)
    with pytest.raises(ValueError, match="power must be > 0"):
        idmpc.white_noise(10, -2.0)
    with pytest.raises(ValueError, match=r"correlations\[0\] is the power and must be ≥ 0"):
        idmpc.MovingAverageSpectrum([-1.0, 0.0])
    with pytest.raises(ValueError, match="powers must be ≥ 0"):
        idmpc.LineSpectrum([0.1], [-1.0])


def test_bad_frequencies_and_bands():
    with pytest.raises(ValueError, match=r"frequencies\[0\] must lie in \[0, π\] rad/sample, got 4 \(divide Hz"):
        idmpc.LineSpectrum([4.0], [1.0])
    with pytest.raises(ValueError, match="band must be"):
        idmpc.random_binary(100, band=(0.5, 0.2))


def test_invalid_spectrum_cannot_be_realized():
    with pytest.raises(ValueError, match="do not form a spectrum"):
        idmpc.realize(idmpc.MovingAverageSpectrum([1.0, 1.0, 1.0]), 100)
    with pytest.raises(ValueError, match="not PSD"):
        idmpc.realize_correlations([1.0, 2.0], 100)


def test_unknown_dc_motor_parameter_and_system():
    with pytest.raises(ValueError, match=r"unknown DC motor parameter\(s\) \['kx'\]"):
        idmpc.dc_motor(free=("kx",))
    with pytest.raises(ValueError, match="did you mean 'dcmotor'"):
        idmpc.get_system("dcmotr")


def test_greybox_function_must_accept_complex_theta():
    def real_only(theta):
        k = float(theta[0])  # casts: breaks complex-step differentiation
        return np.array([[-k]]), np.array([[1.0]]), np.array([[1.0]]), np.zeros((1, 1))

    gb = idmpc.GreyBoxModel(real_only, [1.0], ("k",), 0.1)
    with pytest.raises(TypeError, match="must accept a complex theta"):
        gb.sensitivity(np.array([0.5]))
