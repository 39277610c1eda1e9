"""Signals: exact powers and spectra against textbook facts and Monte Carlo statistics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import idmpc
from idmpc.signals import (
    PRBS_TAPS,
    caratheodory_fejer,
    max_entropy_spectrum,
    multisine,
    prbs,
    random_binary,
    realize,
    realize_correlations,
    sample_correlation,
    spectral_factor,
    welch_spectrum,
    white_noise,
)
from idmpc.spectra import AutoregressiveSpectrum, LineSpectrum, MovingAverageSpectrum


@pytest.mark.parametrize("order", sorted(o for o in PRBS_TAPS if o <= 16))
def test_prbs_is_maximum_length_with_textbook_autocorrelation(order):
    P = 2**order - 1
    a = 0.7
    s = prbs(P, order=order, amplitude=a, seed=order)
    v = s.values
    assert s.period == P
    assert np.sum(v > 0) == 2 ** (order - 1) - 1  # m-sequence balance: one more −a than +a
    r = np.fft.irfft(np.abs(np.fft.rfft(v)) ** 2, P) / P  # periodic autocorrelation, all lags
    assert r[0] == pytest.approx(a**2, rel=1e-12)
    np.testing.assert_allclose(r[1:], -(a**2) / P, atol=1e-12)  # R(k) = −a²/P: no shorter period
    assert s.sample_power == pytest.approx(a**2)
    assert s.spectrum.power == pytest.approx(a**2, rel=1e-12)
    np.testing.assert_allclose(s.spectrum.correlation(np.arange(min(5, P))), r[:5], atol=1e-12)


def test_prbs_hold_repeats_bits_and_seed_reproduces():
    s = prbs(300, order=5, hold=3, seed=4)
    assert s.period == 93
    v = s.values[:93].reshape(31, 3)
    assert np.all(v == v[:, :1])
    np.testing.assert_array_equal(prbs(300, order=5, hold=3, seed=4).values, s.values)
    assert not np.array_equal(prbs(300, order=5, hold=3, seed=5).values, s.values)


def test_multisine_power_and_lines_are_exact():
    P = 256
    k = np.array([0, 1, 5, 17, 64, 128])
    a = np.array([0.1, 0.3, 0.2, 0.25, 0.05, 0.1])
    s = multisine(P * 3, 2 * np.pi * k / P, a, period=P)
    assert s.sample_power == pytest.approx(a.sum(), rel=1e-12)
    X = np.fft.rfft(s.values[:P])
    lines = np.abs(X) ** 2 / P**2
    lines[1 : P // 2] *= 2
    expected = np.zeros(P // 2 + 1)
    expected[k] = a
    np.testing.assert_allclose(lines, expected, atol=1e-12)


def test_crest_factor_minimization_beats_schroeder_and_random():
    P = 512
    w = 2 * np.pi * np.arange(1, 60) / P
    a = np.linspace(1.0, 0.2, w.size)
    a /= a.sum()
    cf = {ph: multisine(P, w, a, phases=ph, seed=1).crest_factor for ph in ("crest", "schroeder", "random")}
    assert cf["crest"] <= cf["schroeder"] <= cf["random"]
    assert cf["crest"] < 1.6


def test_multisine_off_grid_frequency_is_refused():
    with pytest.raises(ValueError, match="multiples of 2π/period"):
        multisine(100, [0.123], [1.0])


def test_random_binary_power_exact_and_spectrum_by_arcsine_law():
    n, runs, a = 512, 400, 1.5
    est = []
    for seed in range(runs):
        s = random_binary(n, band=(0.0, 0.25), amplitude=a, seed=seed)
        assert s.sample_power == pytest.approx(a**2)
        est.append(sample_correlation(s.values, 4, periodic=True))
    est = np.array(est)
    mean, se = est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(runs)
    expected = s.spectrum.correlation(np.arange(5))
    assert expected[0] == pytest.approx(a**2, rel=1e-10)
    assert np.all(np.abs(mean[1:] - expected[1:]) < 4 * se[1:])
    # the expected spectrum puts (almost) no power above the band
    w, p = s.spectrum.frequencies, s.spectrum.powers
    assert p[w > 0.25 * np.pi].sum() < 0.2 * p.sum()


def test_white_noise_welch_and_correlations():
    s = white_noise(200_000, 2.5, seed=3)
    r = sample_correlation(s.values, 3)
    se = 2.5 / np.sqrt(200_000)
    assert abs(r[0] - 2.5) < 4 * 2.5 * np.sqrt(2 / 200_000)
    assert np.all(np.abs(r[1:]) < 4 * se)
    w, phi = welch_spectrum(s.values, nperseg=256)
    assert w[0] == 0 and w[-1] == pytest.approx(np.pi)
    assert np.mean(phi) == pytest.approx(2.5, rel=0.02)


def test_welch_convention_matches_ar_density():
    spec = AutoregressiveSpectrum([-0.6], 1.0)
    s = realize(spec, 400_000, seed=8)
    w, phi = welch_spectrum(s.values, nperseg=512)
    inner = (w > 0.05) & (w < np.pi - 0.05)
    np.testing.assert_allclose(phi[inner], spec.density(w[inner]), rtol=0.1)


@settings(max_examples=40, deadline=None)
@given(h=st.lists(st.floats(-2, 2), min_size=1, max_size=6))
def test_spectral_factor_reproduces_correlations(h):
    h = np.asarray(h)
    if np.sum(h**2) < 1e-2:
        return
    c = np.array([h[: h.size - k] @ h[k:] for k in range(h.size)])
    g = spectral_factor(c)
    cg = np.array([g[: g.size - k] @ g[k:] for k in range(g.size)])
    np.testing.assert_allclose(cg, c, atol=1e-6 * np.linalg.norm(c))
    # minimum phase: roots of g inside (or on) the unit circle
    if g.size > 1 and abs(g[0]) > 1e-12:
        assert np.max(np.abs(np.roots(g))) <= 1 + 1e-4


def test_spectral_factor_with_zeros_on_the_unit_circle():
    # (1 + q⁻¹)²: Φ has a double zero at ω = π
    c = np.array([6.0, 4.0, 1.0])
    g = spectral_factor(c)
    cg = np.array([g[: g.size - k] @ g[k:] for k in range(g.size)])
    np.testing.assert_allclose(cg, c, atol=1e-7)


def _within_3sigma(x, c, n_lags):
    """Sample correlations of a realized signal within ~4σ (Bartlett) of the design."""
    N = x.size
    r = sample_correlation(x, n_lags)
    rho = c / c[0]
    bart = np.sqrt((1 + 2 * np.sum(rho[1:] ** 2)) / N) * c[0] * np.sqrt(2)
    return np.max(np.abs(r[: c.size] - c)) < 4 * bart


def test_realized_ma_signal_has_design_power_and_correlations():
    h = np.array([1.2, 0.5, -0.3, 0.1])
    c = np.array([h[: 4 - k] @ h[k:] for k in range(4)])
    c *= 2.0 / c[0]
    s = realize(MovingAverageSpectrum(c), 100_000, seed=5)
    assert s.power == 2.0
    assert abs(s.sample_power - 2.0) / 2.0 < 0.01  # power within 1 %
    assert _within_3sigma(s.values, c, 3)
    assert abs(sample_correlation(s.values, 6)[5]) < 4 * 2.0 * np.sqrt(3 / 100_000)  # beyond M: zero


def test_realized_partial_correlations_max_entropy():
    c = np.array([1.0, 0.6, 0.1])
    spec = max_entropy_spectrum(c)
    np.testing.assert_allclose(spec.correlation(np.arange(3)), c, atol=1e-12)
    s = realize_correlations(c, 100_000, seed=6)
    assert s.kind == "realized-ar"
    assert abs(s.sample_power - 1.0) < 0.01
    assert _within_3sigma(s.values, c, 2)


def test_singular_partial_correlations_become_lines():
    # A DC level (all correlations equal) and a sinusoid: rank-deficient Toeplitz.
    lines = caratheodory_fejer(0.4 + 0.6 * np.cos(0.7 * np.arange(5)))
    np.testing.assert_allclose(lines.frequencies, [0.0, 0.7], atol=1e-8)
    np.testing.assert_allclose(lines.powers, [0.4, 0.6], atol=1e-8)
    s = realize_correlations(np.ones(3), 1000, seed=1)
    assert s.kind == "realized-lines"
    np.testing.assert_allclose(s.values, 1.0)


def test_line_spectrum_realization_is_a_multisine():
    P = 100
    spec = LineSpectrum(2 * np.pi * np.array([2, 7]) / P, [0.3, 0.7])
    s = realize(spec, 300, period=P)
    assert s.kind == "multisine" and s.sample_power == pytest.approx(1.0)


def test_signals_carry_exact_power():
    assert white_noise(10, 3.0, seed=1).power == 3.0
    assert prbs(10, amplitude=2.0).power == 4.0
    assert idmpc.white_spectrum(2.0).density([0.0, 1.0]).tolist() == [2.0, 2.0]


@pytest.mark.parametrize("a", [[-1.2, 0.5, 0.1], [0.3], [-0.5, -0.2], []])
def test_ar_correlation_is_the_impulse_response_autocorrelation(a):
    from scipy.signal import lfilter

    spec = AutoregressiveSpectrum(a, 0.7)
    h = lfilter([1.0], spec.polynomial, np.r_[1.0, np.zeros(4000)])
    expected = 0.7 * np.array([h[: h.size - k] @ h[k:] for k in range(15)])
    np.testing.assert_allclose(spec.correlation(np.arange(15)), expected, atol=1e-13)


def test_ar_correlation_next_to_the_unit_circle_is_exact_and_immediate():
    """AR(1) with φ = 1 − 1e-9 (a maximum-entropy extension on the positivity boundary):
    R(k) = σ² φ^k / (1 − φ²); an impulse response would need ~1e10 samples."""
    phi = 1.0 - 1e-9
    spec = AutoregressiveSpectrum([-phi], 1.0)
    k = np.arange(10)
    np.testing.assert_allclose(spec.correlation(k), phi**k / (1.0 - phi**2), rtol=1e-6)
