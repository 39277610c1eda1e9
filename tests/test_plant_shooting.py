"""Multiple shooting widens the basin of a nonlinear plant's fit: on the reaction-wheel
pendulum measured by its encoders only, started away from rest (x(0) estimated with θ), a prior
that output error leaves in another minimum reaches the global one, and the estimate (the
output-error polish of the shooting minimum) keeps its meaning: θ within its standard errors."""

import dataclasses
import itertools

import numpy as np
import pytest

from idmpc.bench.basin import encoder_record, run
from idmpc.errors import InputError
from idmpc.identification.plant_fit import identify_plant
from idmpc.identification.plant_shooting import shooting_nodes


@pytest.fixture(scope="module")
def record():
    truth, u, y = encoder_record(seed=0)
    best = identify_plant(truth, u, y, n_starts=0, x0="estimate", criterion="output-error")
    return truth, u, y, best


def test_segments_cover_the_record_once():
    for N, L in ((500, 25), (503, 25), (512, 25), (10, 25), (30, 7)):
        nodes = shooting_nodes(N, L)
        assert nodes[0][0] == 0 and nodes[-1][1] == N
        assert all(b == a2 for (_, b), (a2, _) in itertools.pairwise(nodes))
        assert all(L // 2 <= b - a < 2 * L for a, b in nodes[:-1]) and nodes[-1][1] - nodes[-1][0] >= min(N, L // 2)


def test_shooting_reaches_the_minimum_output_error_misses(record):
    truth, u, y, best = record
    prior = dataclasses.replace(truth, x0=None).with_theta(truth.theta * np.array([1.3, 0.75, 1.25]))
    oe = identify_plant(prior, u, y, n_starts=0, x0="estimate", criterion="output-error")
    assert oe.loss > 100 * best.loss                 # output error stops in another minimum
    ms = identify_plant(prior, u, y, n_starts=0, x0="estimate", criterion="multiple-shooting")
    assert ms.loss == pytest.approx(best.loss, rel=1e-6)
    assert ms.method == "ms+oe-nls"
    assert np.all(np.abs(ms.theta - truth.theta) < 4 * ms.std)
    assert np.allclose(ms.model.x0, truth.x0, atol=4 * np.sqrt(best.lambda_hat) * 10)
    assert ms.covariance == pytest.approx(best.covariance, rel=1e-3)   # the same minimum, the same cov


def test_criterion_is_checked(record):
    truth, u, y, _ = record
    with pytest.raises(InputError, match="criterion"):
        identify_plant(truth, u, y, n_starts=0, criterion="ms")
    with pytest.raises(InputError, match="segment_length"):
        identify_plant(truth, u, y, n_starts=0, segment_length=1)


@pytest.mark.slow
def test_basin_of_multiple_shooting_against_output_error():
    """20 priors per spread: shooting reaches the global minimum from ≥ 90 % of them at ±30 % and
    ±50 % (measured: 20/20 both), output error from at most 70 % (measured 9/20, 12/20)."""
    res = run(starts=20)["results"]
    for spread in ("30", "50"):
        assert res[f"multiple-shooting ±{spread}%"]["fraction"] >= 0.9
        assert res[f"output-error ±{spread}%"]["fraction"] <= 0.7
