"""Models in and out of python-control and scipy.signal: the same system both ways."""

import numpy as np
import pytest
import scipy.signal as ss

import idmpc
from idmpc.errors import InputError, InputTypeError, UnsupportedError
from idmpc.models.feedback import LinearFeedback, as_feedback
from idmpc.models.interop import as_model, from_control, from_scipy

control = pytest.importorskip("control")

W = np.linspace(1e-3, np.pi - 1e-3, 97)

MODELS = {
    "oe": idmpc.output_error([0.5, 0.2], [-1.2, 0.5], nk=2),
    "arx": idmpc.arx([-0.7, 0.12], [1.0, 0.5]),
    "armax": idmpc.armax([-0.6], [0.3, 0.1], [0.4]),
    "bj": idmpc.box_jenkins([0.2, 0.1], [0.5], [-0.3], [-0.8, 0.2], nk=1),
    "fir": idmpc.fir([0.4, -0.2, 0.1], nk=0),
    "dcmotor": idmpc.dc_motor(),
}


def _independent_freqresp(num_q, den_q, w):
    """Σ b_k e^{−ikω} / Σ a_k e^{−ikω}: the q⁻¹ definition, evaluated directly."""
    z1 = np.exp(-1j * w)
    return (np.polyval(np.asarray(num_q)[::-1], z1) / np.polyval(np.asarray(den_q)[::-1], z1))


def _condition(num, den, w):
    """Relative condition number of evaluating num/den (z-coefficients) at e^{iω}."""
    z = np.exp(1j * w)
    absz = np.abs(z)
    return (np.polyval(np.abs(num), absz) / np.abs(np.polyval(num, z))
            + np.polyval(np.abs(den), absz) / np.abs(np.polyval(den, z)))


@pytest.mark.parametrize("name", MODELS)
def test_to_control_and_scipy_give_the_models_frequency_response(name):
    m = MODELS[name]
    g, h = m.freqresp(W)
    z = np.exp(1j * W)
    # 1e-12 relative, scaled by the transfer function's own evaluation condition number
    # (≈ 1 away from poles; the DC motor's integrator makes it ~10⁵ at ω = 10⁻³). A
    # polynomial model's coefficients pass unchanged (pointwise); a state-space model's
    # come from its eigenvalues (ss2tf), exact to rounding relative to max |G|.
    sys = m.to_control()
    kappa = _condition(sys.num[0][0], sys.den[0][0], W)
    scale = np.abs(g) if name != "dcmotor" else np.max(np.abs(g))
    assert np.all(np.abs(sys(z) - g) <= 1e-12 * kappa * scale)
    assert np.all(np.abs(ss.dfreqresp(m.to_scipy(), W)[1] - g) <= 1e-12 * kappa * scale)
    np.testing.assert_allclose(m.to_control("H")(z), h, rtol=1e-12)
    np.testing.assert_allclose(m.to_control(form="ss")(z), g, rtol=1e-12 if name == "dcmotor" else 1e-10)
    Ts = getattr(m, "Ts", None)
    assert m.to_control().dt == (Ts if Ts else True)


@pytest.mark.parametrize("name", ["oe", "arx", "armax", "bj", "fir", "dcmotor"])
def test_step_response_and_poles_agree_with_python_control(name):
    m = MODELS[name]
    sys = m.to_control()
    n = 60
    _, y_ctrl = control.step_response(sys, T=np.arange(n) * (sys.dt if sys.dt is not True else 1.0))
    np.testing.assert_allclose(m.simulate(np.ones(n)), np.ravel(y_ctrl), rtol=1e-12, atol=1e-12)
    (_, den), _ = m.transfer_functions()
    poles = np.sort_complex(np.roots(den)) if np.size(den) > 1 else np.zeros(0)
    ctrl_poles = control.poles(control.minreal(sys, verbose=False)) if name != "fir" else np.zeros(0)
    nonzero = lambda p: np.sort_complex(p[np.abs(p) > 1e-9])  # noqa: E731 - poles at 0 are the delay
    np.testing.assert_allclose(nonzero(np.asarray(ctrl_poles)), nonzero(poles), atol=1e-8)


@pytest.mark.parametrize("which", ["control", "scipy"])
def test_systems_come_in_as_models_with_the_same_response(which):
    num_z, den_z = [0.5, 0.2], [1.0, -1.2, 0.5]   # (0.5 z + 0.2) / (z² − 1.2 z + 0.5)
    sys = control.tf(num_z, den_z, 0.1) if which == "control" else ss.dlti(num_z, den_z, dt=0.1)
    m = from_control(sys) if which == "control" else from_scipy(sys)
    assert m.structure == "oe" and m.nk == 1 and m.Ts == 0.1
    np.testing.assert_allclose(m.theta, [0.5, 0.2, -1.2, 0.5], atol=1e-15)
    # against the z-domain definition, independently of idmpc's own conversion
    z = np.exp(1j * W)
    direct = np.polyval(num_z, z) / np.polyval(den_z, z)
    np.testing.assert_allclose(m.freqresp(W)[0], direct, rtol=1e-12)
    # a state-space system with a direct term, and a noise model (Box–Jenkins)
    A, B, C, D = np.array([[0.9, 0.2], [0.0, 0.7]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), [[0.3]]
    sys2 = control.ss(A, B, C, D, 1.0) if which == "control" else ss.dlti(A, B, C, D, dt=1.0)
    noise = control.tf([1.0, 0.5], [1.0, -0.3], 1.0) if which == "control" else ss.dlti([1, 0.5], [1, -0.3], dt=1.0)
    m2 = (from_control if which == "control" else from_scipy)(sys2, noise)
    assert m2.structure == "bj" and m2.nk == 0
    g_direct = np.array([(C @ np.linalg.solve(zi * np.eye(2) - A, B))[0, 0] + 0.3 for zi in z])
    np.testing.assert_allclose(m2.freqresp(W)[0], g_direct, rtol=1e-12)
    np.testing.assert_allclose(m2.freqresp(W)[1], (z + 0.5) / (z - 0.3), rtol=1e-12)
    # round trip idmpc → system → idmpc keeps θ
    for name in ("oe", "bj"):
        back = (from_control(MODELS[name].to_control(), MODELS[name].to_control("H")) if which == "control"
                else from_scipy(MODELS[name].to_scipy(), MODELS[name].to_scipy("H")))
        np.testing.assert_allclose(back.freqresp(W)[0], MODELS[name].freqresp(W)[0], rtol=1e-12)
        np.testing.assert_allclose(back.freqresp(W)[1], MODELS[name].freqresp(W)[1], rtol=1e-12)


def test_continuous_systems_are_sampled_by_zoh():
    sys = control.tf([2.0], [1.0, 3.0, 2.0])
    with pytest.raises(InputError, match="continuous-time: pass Ts"):
        from_control(sys)
    m = from_control(sys, Ts=0.05)
    ref = control.sample_system(sys, 0.05, method="zoh")
    np.testing.assert_allclose(m.freqresp(W)[0], ref(np.exp(1j * W)), rtol=1e-12)
    ms = from_scipy(ss.lti([2.0], [1.0, 3.0, 2.0]), Ts=0.05)
    np.testing.assert_allclose(ms.freqresp(W)[0], m.freqresp(W)[0], rtol=1e-10)


def test_bad_systems_are_refused_with_a_reason():
    with pytest.raises(UnsupportedError, match="single-input"):
        from_control(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), 1.0))
    with pytest.raises(InputError, match="improper"):
        from_scipy(ss.dlti([1.0, 0.0, 0.0], [1.0, 0.5], dt=1.0))
    with pytest.raises(InputError, match="monic"):
        from_control(control.tf([1.0], [1.0, 0.5], 1.0), control.tf([1.0], [1.0, 0.5], 1.0))
    with pytest.raises(InputTypeError, match="python-control / scipy.signal"):
        as_model("oe(2,2)")


def test_systems_work_where_models_do():
    sys = control.tf([0.5, 0.2], [1.0, -1.2, 0.5], 1.0)
    m = as_model(sys)
    spectrum = idmpc.white_spectrum(1.0)
    np.testing.assert_allclose(idmpc.information_matrix(sys, spectrum, 0.1),
                               idmpc.information_matrix(m, spectrum, 0.1), rtol=1e-12)
    rng = np.random.default_rng(0)
    u = rng.standard_normal(400)
    y = m.simulate(u, 0.1 * rng.standard_normal(400))
    est = idmpc.identify(ss.dlti([0.4, 0.1], [1.0, -1.0, 0.4], dt=1.0), y, u)
    assert np.all(np.abs(est.theta - m.theta) < 5 * est.std)
    cost = idmpc.ApplicationCost(sys, idmpc.PController(0.3), np.ones(50))
    assert cost(m.theta) == pytest.approx(0.0, abs=1e-14)


def test_controllers_of_closed_loop_experiments():
    model = idmpc.output_error([0.5], [-0.8])
    assert np.array_equal(as_feedback(idmpc.PController(0.7)).num, [0.7])
    k = control.tf([0.4, -0.1], [1.0, -0.5], 1.0)       # u = −K y + r
    fb = as_feedback(k)
    np.testing.assert_allclose(fb.freqresp(W), k(np.exp(1j * W)), rtol=1e-12)
    # an unconstrained linear MPC is an LTI controller: its C(q) reproduces its own steps on any y
    mpc = idmpc.MPCSettings(horizon=8, input_weight=0.05, rate_weight=0.02).design(model)
    fb = as_feedback(mpc)
    rng = np.random.default_rng(1)
    y = rng.standard_normal(80)
    mem, u = mpc.initial_state(), []
    for yk in y:
        uk, mem, _ = mpc.step(mem, yk, np.zeros(8))
        u.append(uk)
    np.testing.assert_allclose(u, -ss.lfilter(fb.num, fb.den, y), atol=1e-12)
    # a closed-loop experiment takes them all
    from idmpc.design import Experiment

    exp = Experiment(300, 0.1, mpc)
    assert isinstance(exp.controller, LinearFeedback)
    with pytest.raises(InputError, match="not a linear controller"):
        as_feedback(idmpc.MPCSettings(horizon=8, u_bounds=(-1, 1)).design(model))
    for bad in ("p", model):          # a model is not a controller
        with pytest.raises(InputTypeError, match="LinearFeedback, PController"):
            as_feedback(bad)
