"""The least-power multisine for several inputs against independent truth: on two decoupled
channels it is the sum of the SISO designs of idmpc's own single-input engine (a separate
code path: polynomial of grey-box information, its Multisine family and its application
ellipsoid), its information meets the requirement, and a coupled plant uses the inputs'
cross-spectrum."""


import numpy as np
import pytest

import idmpc
from idmpc.design import ApplicationEllipsoid, Experiment, Multisine, design_input
from idmpc.design.mimo_multisine import design_mimo_multisine
from idmpc.identification.confidence import chi2_quantile
from idmpc.models.mimo_greybox import MIMOGreyBox

TS, N, GAMMA = 0.1, 500, 50.0
LAM = (0.01, 0.04)


def _two_tanks(theta):
    a1, b1, a2, b2 = theta
    zero = 0 * a1
    A = np.array([[-a1, zero], [zero, -a2]])
    B = np.array([[b1, zero], [zero, b2]])
    return A, B, np.eye(2) + zero, np.zeros((2, 2)) + zero


def _one_tank(theta):
    a, b = theta
    return np.array([[-a]]), np.array([[b]]), np.array([[1.0 + 0 * a]]), np.array([[0.0 * a]])


def test_decoupled_channels_cost_the_sum_of_their_siso_designs():
    theta = np.array([1.0, 2.0, 0.5, 1.5])
    mimo = MIMOGreyBox(_two_tanks, theta, ("a1", "b1", "a2", "b2"), TS)
    H1 = np.array([[2.0, 0.5], [0.5, 1.0]])
    H2 = np.array([[1.0, -0.3], [-0.3, 3.0]])
    family = Multisine.grid(40, include_dc=False)
    lines = family.frequencies[family.frequencies < np.pi - 1e-9]
    family = Multisine(lines, period=40)
    siso_power = []
    R_blocks = []
    for c, (H, lam) in enumerate(((H1, LAM[0]), (H2, LAM[1]))):
        model = idmpc.GreyBoxModel(_one_tank, theta[2 * c:2 * c + 2], ("a", "b"), TS)
        need = ApplicationEllipsoid(H, GAMMA)
        res = design_input(model, Experiment(N, lam), family, [need], white_reference=False)
        siso_power.append(res.input_power)
        # the SISO requirement Ī ⪰ γ λ q H / (2N) is N Ī_mimo ⪰ γ q H / 2 per channel
        q, _ = chi2_quantile(need.alpha, need.dof, H)
        R_blocks.append(GAMMA * q * H / 2)
    R = np.block([[R_blocks[0], np.zeros((2, 2))], [np.zeros((2, 2)), R_blocks[1]]])
    d = design_mimo_multisine(mimo, N, lines, R, noise_covariance=np.diag(LAM))
    assert d.total_power == pytest.approx(sum(siso_power), rel=1e-5)
    np.testing.assert_allclose(d.channel_powers, siso_power, rtol=1e-4)
    assert d.margin >= -1e-6
    # decoupled: no cross-spectrum is worth paying for
    assert np.abs(d.powers[:, 0, 1]).max() <= 1e-6 * np.abs(d.powers).max()


def test_a_coupled_plant_uses_the_cross_spectrum_and_meets_its_requirement():
    gb = idmpc.quadtank_greybox("non-minimum-phase")
    lam = 0.0004 * np.eye(2)
    lines = 2 * np.pi * np.arange(1, 60) / 240
    # information wanted along γ₁ + γ₂ (which decides the side of the zero): the two pumps'
    # cross-spectrum reaches that direction, uncorrelated inputs only by brute power
    v = np.array([1.0, 1.0, 0.0, 0.0]) / np.sqrt(2)
    R = 2000.0 * np.outer(v, v) + np.eye(4)
    d = design_mimo_multisine(gb, 2000, lines, R, noise_covariance=lam)
    assert d.margin >= -1e-6
    np.testing.assert_allclose(np.linalg.eigvalsh(d.information - R).min(), 0, atol=1e-6 * np.abs(R).max())
    # restricting the inputs to be uncorrelated (diagonal line matrices) cannot be cheaper
    diag = design_mimo_multisine(gb, 2000, lines, R, cross_spectrum=False, noise_covariance=lam)
    assert d.total_power <= diag.total_power * (1 + 1e-6)
    assert np.abs(diag.powers[:, 0, 1]).max() <= 1e-9 * np.abs(diag.powers).max()
    # and here the correlation is used and pays: 1.55 times less power (measured)
    assert np.abs(d.powers[:, 0, 1]).max() > 0.1 * np.abs(d.powers).max()
    assert diag.total_power > 1.3 * d.total_power


def test_impossible_per_channel_powers_are_reported():
    gb = idmpc.quadtank_greybox("minimum-phase")
    lines = 2 * np.pi * np.arange(1, 20) / 80
    with pytest.raises(idmpc.SolverError, match="infeasible"):
        design_mimo_multisine(gb, 2000, lines, 1e6 * np.eye(4), channel_power=[1e-6, 1e-6],
                              noise_covariance=0.0004 * np.eye(2))


def test_ma_design_on_decoupled_channels_is_the_sum_of_siso_designs():
    """The matrix trace parametrization against the SISO engine's MovingAverage family (its
    own trace parametrization and information code), channel by channel."""
    from idmpc.design import MovingAverage
    from idmpc.design.mimo_ma import design_mimo_ma

    theta = np.array([1.0, 2.0, 0.5, 1.5])
    mimo = MIMOGreyBox(_two_tanks, theta, ("a1", "b1", "a2", "b2"), TS)
    H1 = np.array([[2.0, 0.5], [0.5, 1.0]])
    H2 = np.array([[1.0, -0.3], [-0.3, 3.0]])
    M = 4
    siso, blocks = [], []
    for c, (H, lam) in enumerate(((H1, LAM[0]), (H2, LAM[1]))):
        model = idmpc.GreyBoxModel(_one_tank, theta[2 * c:2 * c + 2], ("a", "b"), TS)
        need = ApplicationEllipsoid(H, GAMMA)
        res = design_input(model, Experiment(N, lam), MovingAverage(M + 1), [need], white_reference=False)
        siso.append(res.input_power)
        q, _ = chi2_quantile(need.alpha, need.dof, H)
        blocks.append(GAMMA * q * H / 2)
    R = np.block([[blocks[0], np.zeros((2, 2))], [np.zeros((2, 2)), blocks[1]]])
    d = design_mimo_ma(mimo, N, M, R, noise_covariance=np.diag(LAM))
    assert d.total_power == pytest.approx(sum(siso), rel=1e-4)
    np.testing.assert_allclose(np.diag(d.correlations[0]), siso, rtol=1e-3)
    assert d.margin >= -1e-6
    # exact positivity: Φu(ω) ⪰ 0 on a dense grid, and the Gram certificate is PSD
    phi = d.spectrum(np.linspace(0, np.pi, 2001))
    assert min(np.linalg.eigvalsh(p).min() for p in phi) >= -1e-12 * d.total_power
    assert np.linalg.eigvalsh(d.gram).min() >= -1e-12 * np.abs(d.gram).max()


def test_realized_ma_signal_has_the_designed_correlations():
    from idmpc.design.mimo_ma import design_mimo_ma, realize_mimo_ma

    gb = idmpc.quadtank_greybox("non-minimum-phase")
    v = np.array([1.0, 1.0, 0.0, 0.0]) / np.sqrt(2)
    d = design_mimo_ma(gb, 2000, 6, 2000.0 * np.outer(v, v) + np.eye(4), noise_covariance=0.0004 * np.eye(2))
    assert d.margin >= -1e-6
    n = 200_000
    u = realize_mimo_ma(d, n, seed=3)
    np.testing.assert_array_equal(u, realize_mimo_ma(d, n, seed=3))
    scale = np.trace(d.correlations[0])
    for k in range(d.order + 1):
        sample = u[k:].T @ u[: n - k] / n
        # sample correlations of a Gaussian MA process: standard error ≲ √((2M + 1)/n) × power
        assert np.abs(sample - d.correlations[k]).max() <= 4 * np.sqrt((2 * d.order + 1) / n) * scale, k
