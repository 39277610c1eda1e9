"""The Dask backend of the one parallel map: identical numbers to serial and joblib."""

import numpy as np
import pytest

distributed = pytest.importorskip("dask.distributed")

from idmpc.application import ApplicationCost, central_difference_hessian  # noqa: E402
from idmpc.control import MPCSettings  # noqa: E402
from idmpc.models import fir  # noqa: E402
from idmpc.scenario import parse_scenario  # noqa: E402
from idmpc.studies import design_experiment  # noqa: E402


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                       dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


SQUARE = np.where((np.arange(60) // 10) % 2 == 0, 1.0, -1.0)


def test_hessian_batch_identical_serial_joblib_dask(client):
    cost = ApplicationCost(fir([1.0, 0.5]), MPCSettings(horizon=8, u_bounds=(-1.2, 1.2)), SQUARE)
    serial = central_difference_hessian(cost, gamma=50, jobs=1).matrix
    procs = central_difference_hessian(cost, gamma=50, jobs=2).matrix
    dask = central_difference_hessian(cost, gamma=50, jobs=client).matrix
    np.testing.assert_array_equal(serial, procs)
    np.testing.assert_array_equal(serial, dask)


def test_validation_identical_serial_joblib_dask(client):
    data = {"name": "d", "seed": 5, "model": {"structure": "fir", "b": [1.0, 0.5], "lambda0": 0.5},
            "application": {"controller": "mpc", "horizon": 8,
                            "reference": {"kind": "square", "period": 20, "length": 60}},
            "experiment": {"N": 300, "gamma": 50.0},
            "design": {"family": "partial_correlation", "order": 2},
            "validation": {"runs": 80, "power_runs": 0, "sweep_runs": 0}}   # the Monte Carlo alone
    s = parse_scenario(data)
    runs = [design_experiment(s, jobs=j).validation for j in (1, 2, client)]
    for v in runs[1:]:
        np.testing.assert_array_equal(v.estimates, runs[0].estimates)
        np.testing.assert_array_equal(v.v_app, runs[0].v_app)
        assert v.fraction_app_ok == runs[0].fraction_app_ok
