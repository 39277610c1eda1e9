"""A plant's declared outputs (Plant.outputs, output_units, output_noise): measured records are
matched to them by name, the identification weighs each by its sensor's σ, the Kalman filter
measures with those σ, and the results carry the units the RMS errors are in."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import idmpc
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.studies.identify_plant_data import identify_plant_data

SIGMA = (0.02, 0.08)          # the two level sensors' noise [V]


def _cascade(**kw):
    def rhs(x, u, p):
        q1 = p["a1"] * ca.sqrt(2 * 981.0 * ca.fmax(x[0], 0))
        q2 = p["a2"] * ca.sqrt(2 * 981.0 * ca.fmax(x[1], 0))
        return [(u[0] - q1) / 30.0, (q1 - q2) / 30.0]

    def sensors(x, p):        # level transmitters: 0.2 V per cm
        return [0.2 * x[0], 0.2 * x[1]]

    return idmpc.Plant("cascade", ("h1", "h2"), ("q",), rhs, {"a1": 0.25, "a2": 0.2}, ((0.0,), (80.0,)),
                       x_scale=(10.0, 10.0), output=sensors, **kw)


def _plant():
    return _cascade(outputs=("s1", "s2"), output_units=("V", "V"), output_noise=SIGMA)


def _records(plant, names=("s1", "s2")):
    x_op = np.array([(30.0 / 0.25) ** 2 / (2 * 981.0), (30.0 / 0.2) ** 2 / (2 * 981.0)])
    out = []
    for seed, dx in ((1, (1.5, -2.0)), (2, (-1.0, 1.2))):
        rng = np.random.default_rng(seed)
        dq = 18.0 * np.sign(rng.standard_normal(20)).repeat(25)[:, None]
        model = idmpc.PlantModel(plant, ("a1", "a2"), Ts=2.0, measured="output", x0=tuple(x_op + dx), u_op=(30.0,))
        y = model.simulate(dq) + np.asarray(SIGMA) * rng.standard_normal((500, 2))
        out.append(IOData(30.0 + dq[:, 0], y, 2.0, input_name="q", output_name=names))
    return out, x_op


def test_a_plant_checks_what_it_declares_of_its_outputs():
    with pytest.raises(DimensionError, match="outputs must have 2 entries") as err:
        _cascade(outputs=("s1",))
    assert err.value.field == "outputs"
    with pytest.raises(InputError, match="output_noise must be 2 standard deviations > 0"):
        _cascade(output_noise=(0.1, -1.0))
    with pytest.raises(InputError, match="distinct names"):
        _cascade(outputs=("s", "s"))
    with pytest.raises(InputError, match="has no output map"):
        idmpc.Plant("p", ("x",), ("u",), lambda x, u, p: [u[0]], {}, ((-1.0,), (1.0,)), outputs=("y",))
    p = _plant()
    assert p.ny == 2 and p.output_label(1) == "s2 [V]"


def test_records_are_matched_to_the_declared_outputs_by_name():
    plant = _plant()
    (est, val), x_op = _records(plant)
    res = identify_plant_data(est, plant, ("a1", "a2"), validation=val, u_op=(30.0,), x_op=tuple(x_op),
                              linear=[], n_starts=1)
    m = res.estimate.model
    assert m.measured == "output"
    # the identification weighs each output by its sensor's 1/σ² (the plant's, none given)
    np.testing.assert_allclose(m.weights, 1 / np.square(SIGMA))
    assert res.to_dict()["outputs"] == [{"name": "s1", "unit": "V", "noise_std": SIGMA[0]},
                                        {"name": "s2", "unit": "V", "noise_std": SIGMA[1]}]
    theta, std = res.estimate.theta, np.sqrt(np.diag(res.estimate.covariance))
    assert np.all(np.abs(theta - [0.25, 0.2]) <= 4 * std), (theta, std)
    (swapped, _), _ = _records(plant, names=("s2", "s1"))
    with pytest.raises(InputError, match="in another order; give them in its order: --y s1,s2"):
        identify_plant_data(swapped, plant, ("a1", "a2"), u_op=(30.0,), linear=[], n_starts=1)
    (wrong, _), _ = _records(plant, names=("s1", "flow"))
    with pytest.raises(InputError, match=r"\['flow'\] are neither states"):
        identify_plant_data(wrong, plant, ("a1", "a2"), u_op=(30.0,), linear=[], n_starts=1)


def test_the_kalman_filter_measures_the_declared_outputs_with_their_noise():
    plant = _plant()
    ekf = idmpc.ExtendedKalmanFilter(plant, 2.0, "output", None)
    np.testing.assert_allclose(ekf.sigma_v, SIGMA)
    with pytest.raises(InputError, match="measurement_noise is required"):
        idmpc.ExtendedKalmanFilter(_cascade(), 2.0, "output", None)
