"""Model validation: k-step prediction, residual tests with their false-alarm rate, order selection."""

import numpy as np
import pytest

import idmpc
from idmpc.identification.data import IOData
from idmpc.identification.validate import compare, order_selection, predict, residual_analysis
from idmpc.models.spec import parse_structures

LEVEL = 0.99


def _data(model, n, rng, lam=0.1):
    u = rng.standard_normal(n)
    return IOData(u, model.simulate(u, np.sqrt(lam) * rng.standard_normal(n)))


def test_k_step_prediction_against_the_recursion():
    """ARX(1): ŷ(t|t−k) iterates y(t) = −a y(t−1) + b u(t−1) from the measured y(t−k)."""
    a, b = -0.8, 0.5
    m = idmpc.arx([a], [b])
    d = _data(m, 200, np.random.default_rng(0))
    for k in (1, 3, 7):
        ref = np.zeros(200)
        for t in range(200):
            yk = d.y[t - k] if t - k >= 0 else 0.0
            for s in range(max(t - k + 1, 0), t + 1):   # the unknown samples t−k+1 … t, noise-free
                yk = -a * yk + b * (d.u[s - 1] if s >= 1 else 0.0)
            ref[t] = yk
        np.testing.assert_allclose(predict(m, d, k), ref, atol=1e-12)
    np.testing.assert_allclose(predict(m, d, 1), d.y - m.residuals(d.y, d.u), atol=1e-12)
    np.testing.assert_allclose(predict(m, d), m.simulate(d.u), atol=1e-12)
    # output error: H = 1, every horizon is the simulation
    oe = idmpc.output_error([0.5], [-0.7])
    np.testing.assert_allclose(predict(oe, d, 2), oe.simulate(d.u), atol=1e-12)


def test_fit_is_nrmse():
    m = idmpc.output_error([0.5, 0.3], [-1.2, 0.5])
    d = _data(m, 500, np.random.default_rng(1), lam=0.01)
    c = compare(m, d)
    y, yh = d.y, m.simulate(d.u)
    assert c.fit_percent == pytest.approx(100 * (1 - np.linalg.norm(y - yh) / np.linalg.norm(y - y.mean())))
    assert 80 < c.fit_percent < 100
    assert compare(idmpc.output_error([0.0001], [0.0]), d).fit_percent < 1


def _rates(true, fitted, runs, seed, n=600, init=None):
    rng = np.random.default_rng(seed)
    white = indep = 0
    for _ in range(runs):
        d = _data(true, n, rng)
        est = idmpc.identify(fitted, d, **({"theta_init": init} if init else {}))
        ra = residual_analysis(est, d, level=LEVEL)
        white += not ra.white
        indep += not ra.independent
    return white / runs, indep / runs


@pytest.mark.parametrize("true, fitted, init, runs", [
    (idmpc.arx([-1.2, 0.5], [1.0, 0.5]), idmpc.arx([0, 0], [0, 0]), None, 400),
    (idmpc.output_error([0.5, 0.3], [-1.2, 0.5]), idmpc.output_error([0.4, 0.2], [-1.1, 0.4]), None, 300),
    (idmpc.armax([-0.8], [1.0], [0.6]), idmpc.armax([0], [0], [0]), "arx", 300),
])
def test_true_structure_is_accepted_at_the_stated_false_alarm_rate(true, fitted, init, runs):
    """With the fitted parameters' share taken out, each test's rejection rate for the true
    structure is 1 − level (binomial standard error √(p(1−p)/runs), ±3 of them)."""
    p = 1 - LEVEL
    se = np.sqrt(p * (1 - p) / runs)
    white, indep = _rates(true, fitted, runs, seed=11)
    assert abs(white - p) <= 3 * se, (white, se)
    assert abs(indep - p) <= 3 * se, (indep, se)


def test_wrong_orders_are_rejected():
    arx = idmpc.arx([-1.2, 0.5], [1.0, 0.5])
    assert _rates(arx, idmpc.arx([0], [0]), 60, seed=2)[0] >= 0.95
    oe = idmpc.output_error([0.5, 0.3], [-1.2, 0.5])
    assert min(_rates(oe, idmpc.output_error([0.4], [-0.8]), 60, seed=3)) >= 0.95
    armax = idmpc.armax([-0.8], [1.0], [0.6])       # ARX misses the MA noise: residuals coloured
    assert _rates(armax, idmpc.arx([0], [0]), 60, seed=4)[0] >= 0.95


def test_order_selection_finds_the_true_orders():
    rng = np.random.default_rng(5)
    true = idmpc.arx([-1.2, 0.5], [1.0, 0.5])
    est_data, val_data = _data(true, 2000, rng), _data(true, 2000, rng)
    grid = parse_structures("arx(na=1:3, nb=1:3)")
    assert len(grid) == 9
    rows, best = order_selection(grid, est_data, criterion="bic")
    assert rows[best]["structure"] == "arx(na=2, nb=2, nk=1)"
    rows, best = order_selection(grid, est_data, val_data)
    assert rows[best]["d"] >= 4 and rows[best]["fit_validation"] >= max(
        r["fit_validation"] for r in rows) - 1e-12
    under = next(r for r in rows if r["structure"] == "arx(na=1, nb=1, nk=1)")
    assert under["fit_validation"] < rows[best]["fit_validation"] - 1.0


@pytest.mark.parametrize("spec, message", [
    ("oee(nb=2)", "did you mean 'oe'"),
    ("oe(nb=2)", "give nf=…"),
    ("oe(nb=2, nf=3:1)", "is empty"),
    ("oe(nb=0, nf=1)", "nb must be ≥ 1"),
    ("arx(na=2, nb=2, nx=1)", "not 'nx'"),
    ("arx(2, 2)", "must be key=value"),
    ("dcmotor(Ts=abc)", "Ts='abc' must be a sampling period"),
])
def test_model_specs_are_checked(spec, message):
    with pytest.raises(idmpc.InputError, match=message):
        parse_structures(spec)
