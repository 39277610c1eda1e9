"""Multivariable models: exact simulation and prediction against plain loops, frequency
responses against python-control, the canonical form's invariance and its derivatives,
exact grey-box and predictor sensitivities against finite differences, the quadruple
tank's linearization against CasADi's Jacobian."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import idmpc
from idmpc.errors import DimensionError, InputError
from idmpc.models.canonical import canonical_form, generic_indices
from idmpc.models.innovations import InnovationsModel, innovations_from_control
from idmpc.models.state_filter import predictor_sensitivities

RNG = np.random.default_rng(11)


def random_system(n=4, nu=2, ny=2, seed=0, radius=0.9):
    """A random stable innovations model whose K is a Kalman gain (stable predictor)."""
    rng = np.random.default_rng(seed)
    V = rng.standard_normal((n, n))
    lam = radius * rng.uniform(0.3, 1.0, n) * np.sign(rng.standard_normal(n))
    A = V @ np.diag(lam) @ np.linalg.inv(V)
    B, C = rng.standard_normal((n, nu)), rng.standard_normal((ny, n))
    P = solve_discrete_are(A.T, C.T, 0.2 * np.eye(n), np.eye(ny))
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + np.eye(ny))
    return InnovationsModel(A, B, C, np.zeros((ny, nu)), K=K)


def loop(model, u, e, x0):
    x, out = np.array(x0, float), []
    for t in range(u.shape[0]):
        out.append(model.C @ x + model.D @ u[t] + e[t])
        x = model.A @ x + model.B @ u[t] + (model.K @ e[t] if model.K is not None else 0)
    return np.array(out)


def test_simulation_and_prediction_equal_the_plain_recursions():
    m = random_system(seed=1)
    u, e = RNG.standard_normal((400, 2)), 0.3 * RNG.standard_normal((400, 2))
    x0 = RNG.standard_normal(4)
    y = m.simulate(u, e, x0=x0)
    ref = loop(m, u, e, x0)
    assert np.abs(y - ref).max() <= 1e-11 * np.abs(ref).max()
    # the true model's one-step prediction errors are the innovations, exactly
    eps = y - m.predict(y, u, x0=x0)
    assert np.abs(eps - e).max() < 1e-10


def test_frequency_response_and_round_trips_through_python_control():
    control = pytest.importorskip("control")
    m = random_system(seed=2)
    w = np.array([0.01, 0.3, 1.0, 3.0])
    G, H = m.freqresp(w)
    sys_gh = m.to_control("GH")
    for k, wk in enumerate(w):
        resp = control.evalfr(sys_gh, np.exp(1j * wk))
        np.testing.assert_allclose(G[k], resp[:, :2], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(H[k], resp[:, 2:], rtol=1e-12, atol=1e-12)
    back = innovations_from_control(m.to_control("G"), K=m.K)
    np.testing.assert_allclose(back.freqresp(w)[0], G, rtol=1e-12)
    sp = innovations_from_control(m.to_scipy())
    np.testing.assert_allclose(sp.freqresp(w)[0], G, rtol=1e-12)
    with pytest.raises(InputError, match="continuous-time"):
        innovations_from_control(control.ss(-np.eye(2), np.eye(2), np.eye(2), 0))


def test_transmission_zeros_equal_python_control():
    control = pytest.importorskip("control")
    for point in ("minimum-phase", "non-minimum-phase"):
        m = idmpc.quadtank_greybox(point).matrices()
        ours = np.sort_complex(m.zeros())
        theirs = np.sort_complex(control.ss(m.A, m.B, m.C, m.D, m.Ts).zeros())
        np.testing.assert_allclose(ours, theirs, rtol=1e-8)
        # the non-minimum-phase point has its zero outside the unit circle, the other not
        assert (np.abs(ours).max() > 1) == (point == "non-minimum-phase")


def test_canonical_form_keeps_g_and_h_and_round_trips():
    m = random_system(n=5, seed=3)
    s, _ = canonical_form(m)
    assert s.indices == generic_indices(5, 2) == (3, 2) and s.n_params == 5 * 2 + 5 * 2 + 5 * 2
    w = np.linspace(0.05, 3.0, 7)
    for a, b in zip(m.freqresp(w), s.matrices().freqresp(w), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)
    s2, T2 = canonical_form(s.matrices())
    np.testing.assert_allclose(s2.theta, s.theta, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(T2, np.eye(5), atol=1e-10)
    with pytest.raises(InputError, match="order n = 1 must be at least"):
        generic_indices(1, 2)


def _fd(fn, theta, h=1e-6):
    cols = []
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        step = h * max(1.0, abs(theta[i]))
        tp[i] += step
        tm[i] -= step
        cols.append((fn(tp) - fn(tm)) / (2 * step))
    return np.stack(cols, axis=-1)


def test_predictor_sensitivities_equal_finite_differences():
    m = random_system(seed=4)
    s, _ = canonical_form(m)
    u, e = RNG.standard_normal((150, 2)), 0.3 * RNG.standard_normal((150, 2))
    x0 = RNG.standard_normal(4)
    y = m.simulate(u, e, x0=x0)
    smat = s.matrices()
    _, dy = predictor_sensitivities(smat, s.derivatives(), y, u, x0, np.eye(4))

    def yhat_theta(th):
        return s.with_theta(th).matrices().predict(y, u, x0=x0)

    def yhat_x0(x):
        return smat.predict(y, u, x0=x)

    np.testing.assert_allclose(dy[:, :, :s.n_params], _fd(yhat_theta, s.theta.copy()), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(dy[:, :, s.n_params:], _fd(yhat_x0, x0.copy()), rtol=1e-6, atol=1e-7)


def test_greybox_sensitivities_equal_finite_differences_and_the_plant_jacobian():
    casadi = pytest.importorskip("casadi")
    gb = idmpc.quadtank_greybox("non-minimum-phase", noise=True)
    theta = gb.theta.copy()
    theta[4:] = 0.01 * RNG.standard_normal(8)
    gb = gb.with_theta(theta)
    for k, name in enumerate(("A", "B", "C", "D", "K")):
        exact = np.stack([d[k] for d in gb.derivatives()], axis=-1)
        fd = _fd(lambda th, name=name: getattr(gb.with_theta(th).matrices(), name), theta)
        np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-9)
    # the analytic linearization is the nonlinear plant's Jacobian at the equilibrium
    from idmpc.models.quadtank import quadtank_matrices
    from idmpc.plants.quadtank import OPERATING_POINTS, quadtank_equilibrium

    for point, op in OPERATING_POINTS.items():
        plant = idmpc.quadruple_tank(point)
        h0 = quadtank_equilibrium(plant.parameters, op["v0"])
        np.testing.assert_allclose(plant(h0, np.array(op["v0"])), 0, atol=1e-12)
        x, u, f = plant.symbolic()
        J = casadi.Function("J", [x, u], [casadi.jacobian(f, x), casadi.jacobian(f, u)])
        Ax, Bu = (np.asarray(v) for v in J(h0, op["v0"]))
        A, B, _, _ = quadtank_matrices([op["gamma1"], op["gamma2"], op["k1"], op["k2"]], h0)
        np.testing.assert_allclose(A, Ax, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(B, Bu, rtol=1e-12, atol=1e-15)
        # the published levels are the equilibrium rounded to about a millimetre
        np.testing.assert_allclose(h0, op["h0"], atol=0.2)


def test_bad_multivariable_models_are_named():
    with pytest.raises(InputError, match="positive semidefinite"):
        InnovationsModel(np.eye(2) * 0.5, np.ones((2, 2)), np.eye(2), np.zeros((2, 2)),
                         noise_covariance=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(InputError, match="symmetric"):
        InnovationsModel(np.eye(2) * 0.5, np.ones((2, 2)), np.eye(2), np.zeros((2, 2)),
                         noise_covariance=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(DimensionError, match="D"):
        InnovationsModel(np.eye(2) * 0.5, np.ones((2, 2)), np.eye(2), np.zeros((3, 2)))
    m = random_system(seed=5)
    with pytest.raises(DimensionError, match="u must have 2 columns"):
        m.simulate(np.ones((10, 3)))
    with pytest.raises(DimensionError, match="x0 must be 4"):
        m.simulate(np.ones((10, 2)), x0=[1.0, 2.0])


def _richardson(fn, theta, h=2e-6):
    """Central differences extrapolated (error O(h⁴)): the canonical form's low-frequency
    response is steep, where plain central differences carry 1e-5 of truncation error."""
    return (4 * _fd(fn, theta, h / 2) - _fd(fn, theta, h)) / 3


def test_frequency_sensitivities_equal_finite_differences():
    from idmpc.models.innovations import frequency_sensitivities

    w = np.array([0.05, 0.4, 2.0])
    s, _ = canonical_form(random_system(seed=6))
    gb = idmpc.quadtank_greybox("minimum-phase", noise=True)
    gb = gb.with_theta(np.concatenate([gb.theta[:4], 0.02 * RNG.standard_normal(8)]))
    for structure in (s, gb):
        dG, dH = frequency_sensitivities(structure, w)
        theta = structure.theta.copy()
        fdG = _richardson(lambda th, st=structure: st.with_theta(th).matrices().freqresp(w)[0], theta)
        fdH = _richardson(lambda th, st=structure: st.with_theta(th).matrices().freqresp(w)[1], theta)
        np.testing.assert_allclose(dG, fdG, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(dH, fdH, rtol=1e-5, atol=1e-7)
