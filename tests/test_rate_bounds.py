"""Asymmetric rate bounds du_lower ≤ u_k − u_{k−1} ≤ du_upper on every engine, from the API
and from TOML; symmetric half-widths keep their meaning."""

import numpy as np
import pytest

import idmpc
from idmpc.errors import InputError
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.plants import get_plant
from idmpc.scenario.kinds import load_mpc_scenario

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
    s = sc.mpc.settings
    assert s.du_bounds[0][0] == -0.5 and s.du_bounds[1][0] == 2.0
    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.du_bounds": [[-0.5], [2.0]]})
    assert sc.mpc.settings.du_bounds[1][0] == 2.0


def test_solver_settings_reach_the_engine_from_toml():
    """mpc.max_iter, mpc.osqp, mpc.trust_region and mpc.jit are scenario fields. The pendulum
    held upright with |Δu| ≤ 0.4 needs more OSQP iterations than the default 4000 at its
    first QP: the TOML cap decides whether that step is solved."""
    import idmpc

    statuses = {}
    for cap in (4000, 40000):
        sc = load_mpc_scenario("pendulum-balance", overrides={
            "mpc.du_bounds": [0.4], "mpc.engine": "osqp", "mpc.max_iter": cap,
            "mpc.osqp": {"adaptive_rho": True}, "mpc.trust_region": 0.5, "mpc.jit": False})
        plant = get_plant(sc.plant.name)
        s = sc.mpc.settings
        assert (s.max_iter, s.trust_region, s.jit) == (cap, 0.5, False)
        assert s.osqp == {"check_termination": 5, "adaptive_rho": True}
        ctrl = idmpc.make_controller(plant, s, engine="osqp")
        x0 = np.asarray(sc.task.x0, float)
        statuses[cap] = str(ctrl.step(ctrl.initial_state(x0), x0)[2].status)
    assert statuses == {4000: "max_iterations", 40000: "solved"}


@pytest.mark.parametrize("override, message", [
    ({"mpc.osqp": {"rhoo": 0.1}}, "mpc.osqp.rhoo: is not an OSQP setting; did you mean 'rho'"),
    ({"mpc.osqp": {"max_iter": 10}}, "set max_iter instead"),
    ({"mpc.osqp": {"rho": "big"}}, "must be a finite number"),
    ({"mpc.max_iter": 0}, "max_iter"),
    ({"mpc.jit": "yes"}, "mpc.jit"),
])
def test_bad_solver_settings_in_toml_are_named(override, message):
    from idmpc.scenario.base import ScenarioError

    with pytest.raises((ScenarioError, InputError), match=message):
        load_mpc_scenario("pendulum-balance", overrides=override)
