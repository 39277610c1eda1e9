"""Asymmetric rate bounds du_lower ≤ u_k − u_{k−1} ≤ du_upper on every engine, from the API
and from TOML; symmetric half-widths keep their meaning."""

import numpy as np
import pytest

import idmpc
from idmpc.errors import InputError
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.plants import get_plant
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.scenario.mpc import nmpc_settings

LO, HI = -0.4, 1.5


def _settings(**kw):
    return idmpc.NMPCSettings(Ts=0.02, horizon=30, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                              target=[np.pi, 0, 0, 0], wrap=(0,), **kw)


def _steps(run):
    return np.diff(np.vstack([np.zeros((1, run.u.shape[1])), run.u]), axis=0)


@pytest.mark.parametrize("engine", ["kernel", "osqp", "ipopt"])
def test_asymmetric_rate_bounds_hold_on_every_engine(engine):
    plant = get_plant("reaction_wheel_pendulum")
    # OSQP's ADMM needs many iterations on tight rate bounds (seen: 4000 are not enough)
    s = _settings(du_bounds=[LO, HI], max_iter=40000)
    ctrl = IpoptMPC(plant, s) if engine == "ipopt" else idmpc.make_controller(plant, s, engine)
    run = idmpc.simulate_mpc(plant, ctrl, [np.pi - 0.3, 0.0, 0.0, 0.0], 100)
    du = _steps(run)
    tol = 1e-9 if engine == "kernel" else 1e-3 * HI     # (OSQP at eps 1e-5; IPOPT's own tolerance)
    assert du.min() >= LO - tol and du.max() <= HI + tol
    # both sides bind: the bound is used as given, not symmetrized
    assert du.min() <= LO + 1e-2 and du.max() >= 1.0


def test_symmetric_half_widths_and_pairs():
    s = _settings(du_bounds=[2.0])
    assert np.array_equal(s.du_bounds[0], [-2.0]) and np.array_equal(s.du_bounds[1], [2.0])
    s = _settings(du_bounds=([-1.0, -2.0], [3.0, 4.0]))
    assert np.array_equal(s.du_bounds[0], [-1.0, -2.0]) and np.array_equal(s.du_bounds[1], [3.0, 4.0])
    s = _settings(du_bounds=[0.0, 1.0])          # an input that may only rise
    assert s.du_bounds[0][0] == 0.0 and s.du_bounds[1][0] == 1.0
    for bad in ([-1.0], [1.0, -1.0], [0.0, 0.0], ([1.0], [2.0]), [[1.0, 2.0, 3.0]], [np.nan]):
        with pytest.raises(InputError, match="du_bounds"):
            _settings(du_bounds=bad)


def test_asymmetric_rate_bounds_from_toml():
    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.du_bounds": [-0.5, 2.0]})
    plant = get_plant(sc.plant.name)
    s = nmpc_settings(sc, plant)
    assert s.du_bounds[0][0] == -0.5 and s.du_bounds[1][0] == 2.0
    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.du_bounds": [[-0.5], [2.0]]})
    assert nmpc_settings(sc, plant).du_bounds[1][0] == 2.0
