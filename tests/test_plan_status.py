"""A step is "solved" only when its plan is one to act on: finite, inside the model's
region (records.plan_fault). The class: a linearization at a wild measurement gives an
exact QP solution predicting 1e60 K, and NaN from the sample after; every engine must say
so, fall back to the shifted plan, and recover once the measurements are right."""

import numpy as np
import pytest

import idmpc
from idmpc.nmpc.ctarget.build import c_compiler
from idmpc.nmpc.discretize import rk4_function
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.records import PLAN_BOUND, plan_fault
from idmpc.status import Status


def _reactor():
    """The exothermic CSTR (Seborg et al.; the built-in exothermic_cstr): concentration Ca
    [mol/L], temperature T [K], coolant temperature Tc [K]; Arrhenius rate k0 exp(−E/RT) Ca."""
    return idmpc.get_plant("exothermic_cstr")


def _run(controller, plant, steps=12, wrong_at=1):
    F = rk4_function(plant, 0.05, 20)
    x = np.array([0.6, 345.0])
    state = controller.initial_state(x, u_prev=[300.0])
    records, xs = [], [x]
    for k in range(steps):
        measured = x.copy()
        if k == wrong_at:
            measured[0] = 60.0          # one wrong concentration reading (100× the truth)
        u, state, rec = controller.step(state, measured)
        records.append(rec)
        x = np.asarray(F(x, u)).ravel()
        xs.append(x)
    return records, np.array(xs)


SETTINGS = dict(Ts=0.05, horizon=20, state_weight=[10.0, 1.0], input_weight=[0.01], target=[0.5, 350.0])


# the default compiled engine (C where a compiler exists; numba's is tested against it in
# tests/test_ctarget.py, same templates) and OSQP
@pytest.mark.parametrize("engine", ["c" if c_compiler() else "kernel", "osqp"])
def test_a_wild_measurement_is_not_solved_and_the_loop_recovers(engine):
    plant = _reactor()
    ctrl = idmpc.make_controller(plant, idmpc.NMPCSettings(**SETTINGS), engine)
    records, xs = _run(ctrl, plant)
    for k, rec in enumerate(records):
        if rec.status.ok:   # the property: "solved" only with a plan to act on
            assert plan_fault(rec.x_plan, rec.u_plan, plant.x_scale) == "", (k, rec.status)
    assert not records[1].status.ok and records[1].fallback
    assert all(r.status == Status.SOLVED for r in records[2:])      # recovered
    # the reactor stays near its operating point (it ran away before: Tc held at 250 K)
    assert np.all(np.abs(xs[:, 1] - 350.0) < 6.0) and np.all(np.abs(xs[:, 0] - 0.55) < 0.1)


def test_ipopt_never_calls_a_wild_plan_solved():
    pytest.importorskip("casadi")
    plant = _reactor()
    ctrl = IpoptMPC(plant, idmpc.NMPCSettings(**SETTINGS))
    records, xs = _run(ctrl, plant, steps=4)
    for rec in records:
        assert (not rec.status.ok) or plan_fault(rec.x_plan, rec.u_plan, plant.x_scale) == ""
    assert np.all(np.isfinite(xs))


def test_plan_fault_names_stage_and_state():
    X = np.zeros((4, 2))
    assert plan_fault(X, np.zeros((3, 1)), (1.0, 1.0)) == ""
    X[2, 1] = 2 * PLAN_BOUND * 10.0
    assert "x[1]" in plan_fault(X, np.zeros((3, 1)), (1.0, 10.0)) and "stage 2" in plan_fault(
        X, np.zeros((3, 1)), (1.0, 10.0))
    assert plan_fault(np.zeros((4, 2)), np.array([[0.0], [np.nan], [0.0]]), (1.0, 1.0)).startswith(
        "the planned input at stage 1")
    X[2, 1] = np.nan
    assert plan_fault(X, np.zeros((3, 1)), (1.0, 1.0))


def test_meets_alpha_gives_no_verdict_from_too_few_runs():
    from idmpc.studies.common import VERDICT_TOLERANCE, meets_alpha, verdict_runs

    assert meets_alpha(0.5, 0.95, 2) is None           # 1 good run of 2
    n = verdict_runs(0.95)
    # the tolerance at the fewest runs is within VERDICT_TOLERANCE, one run fewer beyond it
    assert 3 * (0.95 * 0.05 / n) ** 0.5 <= VERDICT_TOLERANCE < 3 * (0.95 * 0.05 / (n - 1)) ** 0.5
    assert meets_alpha(1.0, 0.95, n) is True and meets_alpha(0.5, 0.95, n) is False
    assert meets_alpha(0.95 - 3 * (0.95 * 0.05 / 400) ** 0.5 - 1e-9, 0.95, 400) is False
