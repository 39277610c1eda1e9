"""Models: exact simulation, frequency responses and sensitivities against independent truth."""

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim, lfilter

import idmpc
from idmpc.models import dc_motor_matrices, dc_motor_speed_gain, zoh

OMEGA = np.linspace(0.01, np.pi - 0.01, 37)

MODELS = {
    "fir": idmpc.fir([0.5, 0.3, 0.2]),
    "arx": idmpc.arx([-0.7, 0.1], [1.0, 0.5], nk=2),
    "oe": idmpc.output_error([1.0, 0.5], [-1.2, 0.5]),
    "armax": idmpc.armax([-0.5], [1.0, 0.3], [0.4, 0.2]),
    "bj": idmpc.box_jenkins([0.8], [0.3], [-0.6], [-0.5]),
    # an integrating plant with its pole at z = 1 known (not a parameter)
    "oe-integrator": idmpc.output_error([1.0, 0.5], [-0.5], integrators=1),
}


def _fd(fun, theta, i, h=1e-6):
    tp, tm = theta.copy(), theta.copy()
    step = h * max(1.0, abs(theta[i]))
    tp[i] += step
    tm[i] -= step
    return (fun(tp) - fun(tm)) / (2 * step)


@pytest.mark.parametrize("name", MODELS)
def test_polynomial_simulation_is_the_difference_equation(name):
    m = MODELS[name]
    rng = np.random.default_rng(1)
    u, e = rng.standard_normal(300), rng.standard_normal(300)
    y = m.simulate(u, e)
    # Independent: A F̄ D y = B D u + C F̄ e (F̄ = F (1 − q⁻¹)^integrators), solved by an
    # explicit recursion.
    F = m.F
    for _ in range(m.integrators):
        F = np.convolve(F, [1.0, -1.0])
    lhs = np.convolve(np.convolve(m.A, F), m.D)
    rhs = np.convolve(m.B, m.D)
    rhs = np.convolve(rhs, u)[:300] + np.convolve(np.convolve(m.C, F), e)[:300]
    yy = np.zeros(300)
    for t in range(300):
        yy[t] = rhs[t] - sum(lhs[k] * yy[t - k] for k in range(1, min(len(lhs), t + 1)))
    np.testing.assert_allclose(y, yy, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", MODELS)
def test_polynomial_sensitivities_match_finite_differences(name):
    m = MODELS[name]
    dG, dH = m.sensitivity(OMEGA)
    for i in range(m.n_params):
        np.testing.assert_allclose(dG[:, i], _fd(lambda th: m.with_theta(th).freqresp(OMEGA)[0], m.theta.copy(), i), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(dH[:, i], _fd(lambda th: m.with_theta(th).freqresp(OMEGA)[1], m.theta.copy(), i), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", MODELS)
def test_residual_jacobian_matches_finite_differences(name):
    m = MODELS[name]
    rng = np.random.default_rng(2)
    u = rng.standard_normal(200)
    y = m.simulate(u, 0.3 * rng.standard_normal(200))
    eps, J = m.residual_jacobian(y, u)
    np.testing.assert_allclose(eps, m.residuals(y, u))
    for i in range(m.n_params):
        fd = _fd(lambda th: m.with_theta(th).residuals(y, u), m.theta.copy(), i)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))


@pytest.mark.parametrize("name", MODELS)
def test_residuals_of_true_model_are_the_noise(name):
    m = MODELS[name]
    rng = np.random.default_rng(3)
    u, e = rng.standard_normal(400), rng.standard_normal(400)
    np.testing.assert_allclose(m.residuals(m.simulate(u, e), u), e, atol=1e-9)


def test_freqresp_is_the_dtft_of_the_impulse_response():
    m = MODELS["oe"]
    imp = np.zeros(2000)
    imp[0] = 1.0
    g = m.simulate(imp)
    w = np.array([0.2, 1.0, 2.5])
    dtft = np.exp(-1j * np.outer(w, np.arange(2000))) @ g
    np.testing.assert_allclose(m.freqresp(w)[0], dtft, rtol=1e-10)


def test_dc_motor_zoh_matches_cont2discrete():
    model = idmpc.dc_motor()
    A, B, C, D = model.continuous_matrices()
    Ad, Bd, _Cd, _Dd, _ = cont2discrete((A, B, C, D), 0.05, method="zoh")
    ss, _ = model.discrete_sensitivities()  # our Van Loan exponential
    np.testing.assert_allclose(ss.A, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ss.B, Bd, rtol=1e-12, atol=1e-16)
    d = model.discretize()
    np.testing.assert_allclose(d.A, Ad, rtol=1e-12, atol=1e-14)


def test_dc_motor_poles_match_plants_md():
    A = dc_motor_matrices(idmpc.DCMotorParameters())[0]
    eig = np.linalg.eigvals(A)
    osc = eig[np.abs(eig.imag) > 1e-9]
    wn = np.abs(osc[0])
    zeta = -osc[0].real / wn
    real = np.sort(eig[np.abs(eig.imag) <= 1e-9].real)
    assert wn == pytest.approx(9.2, abs=0.05)  # PLANTS.md: resonance 9.2 rad/s, ζ = 0.12
    assert zeta == pytest.approx(0.12, abs=0.005)
    assert real[0] == pytest.approx(-3.0, abs=0.05) and abs(real[1]) < 1e-9


def test_dc_motor_step_response_settles_to_analytic_speed_gain():
    model = idmpc.dc_motor()
    y = model.simulate(np.ones(4000))  # 200 s; slowest mode e^{−1.08 t}
    speed = np.diff(y) / model.Ts
    assert speed[-1] == pytest.approx(dc_motor_speed_gain(), rel=1e-9)
    # Speed gain from the continuous equilibrium: solve A x_dot = 0 with φ̇ = ω, independent.
    A, B, _, _ = dc_motor_matrices(idmpc.DCMotorParameters())
    # unknowns: Δ = φ1 − φ2 and ω; rows 1 and 3 of A x + B u = 0 with x = (Δ, ω, 0, ω)
    M = np.array([[A[1, 0], A[1, 1] + A[1, 3]], [A[3, 0], A[3, 1] + A[3, 3]]])
    delta_omega = np.linalg.solve(M, -np.array([B[1, 0], B[3, 0]]))
    assert speed[-1] == pytest.approx(delta_omega[1], rel=1e-9)


def _spring_mass(theta):
    k, c = theta[0], theta[1]
    A = np.array([[0.0 * k, 1.0 + 0.0 * k], [-k, -c]])
    return A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))


def test_greybox_sensitivity_matches_finite_differences():
    gb = idmpc.GreyBoxModel(_spring_mass, [4.0, 0.6], ("k", "c"), 0.1)
    # Away from the DC motor's integrator, where central differences are accurate.
    omega = OMEGA[OMEGA > 0.1]
    for model in (gb, idmpc.dc_motor()):
        dG, dH = model.sensitivity(omega)
        assert not np.any(dH)
        for i in range(model.n_params):
            fd = _fd(lambda th, m=model: m.with_theta(th).freqresp(omega)[0], model.theta.copy(), i, h=1e-7)
            np.testing.assert_allclose(dG[:, i], fd, rtol=1e-5, atol=1e-9 * np.max(np.abs(fd)))


def test_greybox_residual_jacobian_matches_loop_simulation():
    model = idmpc.dc_motor()
    ss, derivs = model.discrete_sensitivities()
    rng = np.random.default_rng(4)
    u = rng.standard_normal(600)
    y = model.simulate(u) + 1e-3 * rng.standard_normal(600)
    _eps, J = model.residual_jacobian(y, u)
    n = ss.order
    for i, (dA, dB, dC, dD) in enumerate(derivs):
        Aa = np.block([[ss.A, np.zeros((n, n))], [dA, ss.A]])
        _, yy, _ = dlsim((Aa, np.vstack([ss.B, dB]), np.hstack([dC, ss.C]), dD, 1.0), u)
        np.testing.assert_allclose(-J[:, i], yy[:, 0], rtol=1e-9, atol=1e-11 * np.max(np.abs(yy)))


def test_statespace_simulation_and_freqresp():
    A = np.array([[0.5, 0.2], [-0.1, 0.7]])
    B, C, D, K = np.array([[1.0], [0.5]]), np.array([[1.0, -1.0]]), np.array([[0.2]]), np.array([[0.3], [0.1]])
    m = idmpc.StateSpaceModel(A, B, C, D, Ts=0.1, K=K)
    rng = np.random.default_rng(5)
    u, e = rng.standard_normal(100), rng.standard_normal(100)
    x = np.zeros(2)
    y = np.zeros(100)
    for t in range(100):
        y[t] = C[0] @ x + D[0, 0] * u[t] + e[t]
        x = A @ x + B[:, 0] * u[t] + K[:, 0] * e[t]
    np.testing.assert_allclose(m.simulate(u, e), y, atol=1e-12)
    w = np.array([0.3, 1.7])
    g, _h = m.freqresp(w)
    z = np.exp(1j * w)
    g_ref = [(C @ np.linalg.solve(zi * np.eye(2) - A, B))[0, 0] + 0.2 for zi in z]
    np.testing.assert_allclose(g, g_ref)
    num, den = m.transfer_functions()[1]
    np.testing.assert_allclose(lfilter(num, den, e), m.simulate(np.zeros(100), e), atol=1e-12)


def test_zoh_of_integrator_is_exact():
    Ad, Bd, _Cd, _Dd = zoh([[0.0]], [[2.0]], [[1.0]], [[0.0]], 0.25)
    assert Ad[0, 0] == 1.0 and Bd[0, 0] == pytest.approx(0.5)


def test_models_are_immutable():
    m = idmpc.fir([1.0, 2.0])
    with pytest.raises(ValueError):
        m.theta[0] = 3.0
    assert m.names == ("b1", "b2")
    assert idmpc.arx([0.1], [1.0]).names == ("a1", "b1")
    assert idmpc.box_jenkins([1.0], [0.1], [0.2], [0.3]).names == ("b1", "c1", "d1", "f1")
