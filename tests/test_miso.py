"""Multi-input output-error and Box–Jenkins models (one per output of a record with several
channels). Independent truths: the data-generating system recovered exactly from noise-free
data; with noise, the estimates within their standard errors over a Monte Carlo (coverage
with its binomial error bar); the analytic sensitivities against central differences; the
one-step predictor against y − ε; a single input equals the single-channel OE."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import idmpc
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.identification.miso_fit import identify_miso, miso_order_selection, miso_structures
from idmpc.models.miso import MISOPolynomial

# y = 0.5 q⁻¹/(1 − 0.8 q⁻¹) u₁ + (0.3 q⁻² + 0.2 q⁻³)/(1 − 1.2 q⁻¹ + 0.5 q⁻²) u₂ + e
TRUE = MISOPolynomial(np.array([0.5, 0.3, 0.2, -0.8, -1.2, 0.5]), (1, 2), (1, 2), (1, 2))


def _data(N=600, sigma=0.0, seed=0, model=TRUE, noise=None):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal((N, model.n_inputs)))
    e = sigma * rng.standard_normal(N)
    y = model.simulate(u) + (e if noise is None else lfilter(*noise, e))
    return IOData(u, y, 1.0)


def test_the_true_system_is_recovered_from_noise_free_data():
    est = identify_miso(TRUE.with_theta(np.zeros(6)), _data())
    np.testing.assert_allclose(est.theta, TRUE.theta, atol=1e-8)
    assert est.loss < 1e-16 * est.y_variance     # (the optimizer's tolerance)


def test_the_sensitivities_are_the_derivatives_of_the_prediction_error():
    m = MISOPolynomial(np.array([0.5, 0.3, 0.2, -0.7, -1.1, 0.4, 0.3, -0.5]), (1, 2), (1, 2), (1, 2), 1, 1)
    d = _data(200, 0.1, seed=4)
    eps, J = m.residual_jacobian(d.y, d.u)
    np.testing.assert_allclose(eps, m.residuals(d.y, d.u), rtol=1e-14)
    h = 1e-6
    for k in range(m.n_params):
        th = m.theta.copy()
        th[k] += h
        up = m.with_theta(th).residuals(d.y, d.u)
        th[k] -= 2 * h
        dn = m.with_theta(th).residuals(d.y, d.u)
        np.testing.assert_allclose(J[:, k], (up - dn) / (2 * h), atol=1e-6, err_msg=m.names[k])
    # the one-step predictor is y − ε; the k-step one tends to the simulation
    np.testing.assert_allclose(m.predict(d.y, d.u, 1), d.y - eps, atol=1e-12)
    np.testing.assert_allclose(m.predict(d.y, d.u, 400), m.simulate(d.u), atol=1e-10)


def test_the_estimates_are_within_their_standard_errors_over_a_monte_carlo():
    runs, inside = 40, 0
    for seed in range(runs):
        est = identify_miso(TRUE, _data(sigma=0.2, seed=seed + 10))
        se = np.sqrt(np.diag(est.covariance))
        inside += np.sum(np.abs(est.theta - TRUE.theta) <= 1.96 * se)
    coverage = inside / (runs * TRUE.n_params)
    # 95 % nominal; 240 draws (correlated within a run): ±3 binomial σ ≈ ±4 %
    assert 0.89 <= coverage <= 0.99, coverage


def test_box_jenkins_recovers_its_noise_model_and_predicts_better():
    bj_true = MISOPolynomial(np.array([*TRUE.theta, 0.6, -0.9]), TRUE.nb, TRUE.nf, TRUE.nk, 1, 1)
    noise = ([1.0, 0.6], [1.0, -0.9])                      # H = C/D
    est_d, val_d = _data(2000, 0.1, 1, noise=noise), _data(2000, 0.1, 2, noise=noise)
    est = identify_miso(bj_true.with_theta(np.zeros(8)), est_d)
    se = np.sqrt(np.diag(est.covariance))
    assert np.all(np.abs(est.theta - bj_true.theta) <= 4 * se), (est.theta, se)
    p1 = est.model.predict(val_d.y, val_d.u, 1)
    sim = est.model.simulate(val_d.u)
    assert np.std(val_d.y - p1) < 0.6 * np.std(val_d.y - sim)
    np.testing.assert_allclose(np.std(val_d.y - p1), 0.1, rtol=0.1)   # the innovations' σ


def test_one_input_is_the_single_channel_output_error_model():
    siso = idmpc.parse_structures("oe(nb=2,nf=2,nk=1)", Ts=1.0)[0]
    one = MISOPolynomial(np.array([0.3, 0.2, -1.2, 0.5]), (2,), (2,), (1,))
    d = _data(400, 0.1, 3, model=one)
    a = identify_miso(one.with_theta(np.zeros(4)), d)
    b = idmpc.identify(siso, d, theta_init="arx")
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-6)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-4)


def test_the_order_is_chosen_per_output_by_the_validation_fit():
    other = MISOPolynomial(np.array([1.0, -0.5, -0.6, 0.0]), (1, 1), (1, 1), (1, 1))   # a first-order pair
    rng = np.random.default_rng(5)

    def record(seed):
        r = np.random.default_rng(seed)
        u = np.sign(r.standard_normal((800, 2)))
        y = np.column_stack([TRUE.simulate(u), other.simulate(u)]) + 0.05 * r.standard_normal((800, 2))
        return IOData(u, y, 1.0)

    del rng
    sel = miso_order_selection("oe(nb=1:2,nf=1:2,nk=1)", record(1), record(2))
    assert [e.model.nf for e in sel.estimates] == [(2, 2), (1, 1)]
    assert sel.n_poles == 6 and len(sel.rows[0]) == 4
    y = sel.predict(record(3))
    assert y.shape == (800, 2)


def test_bad_requests_name_their_field():
    with pytest.raises(InputError, match="armax is single-channel only") as err:
        miso_structures("armax(na=1,nb=1,nc=1,nk=1)", 2, 1.0)
    assert err.value.field == "--linear"
    with pytest.raises(DimensionError, match="takes 2 inputs and one output"):
        identify_miso(TRUE, IOData(np.zeros((50, 3)), np.zeros(50), 1.0))
    with pytest.raises(DimensionError, match="one entry per input"):
        MISOPolynomial(np.zeros(3), (1, 1), (1,), (1, 1))
