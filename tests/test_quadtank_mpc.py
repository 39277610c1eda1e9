"""The quadruple tank's level MPC on the nonlinear plant (compiled engine, EKF on h1, h2):
both operating points reach their set points, never exceed the 0–20 cm rims, and cost
within 2 % of IPOPT's full nonlinear MPC on the same problem (independent solver)."""

import numpy as np
import pytest

from idmpc.plants import quadruple_tank
from idmpc.plants.quadtank import quadtank_equilibrium
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.studies.mpc import run_mpc


@pytest.mark.parametrize("name, point, v0, v1", [
    ("quadtank-levels", "minimum-phase", (3.0, 3.0), (3.75, 3.7)),
    ("quadtank-nmp-levels", "non-minimum-phase", (3.15, 3.15), (3.5, 3.5))])
def test_scenario_starts_and_ends_at_equilibria_of_its_plant(name, point, v0, v1):
    sc = load_mpc_scenario(name)
    plant = quadruple_tank(point)
    assert {k: plant.parameters[k] for k in sc.plant.parameters} == dict(sc.plant.parameters)
    np.testing.assert_allclose(sc.task.x0, quadtank_equilibrium(plant.parameters, v0), atol=1e-6)
    np.testing.assert_allclose(sc.task.target, quadtank_equilibrium(plant.parameters, v1), atol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["quadtank-levels", "quadtank-nmp-levels"])
def test_level_mpc_reaches_set_points_within_bounds_and_near_ipopt(name):
    runs = [run_mpc(name), run_mpc(name, method="nmpc")]
    for run in runs:
        run.raise_for_status()
    fast, ref = (run.summary for run in runs)
    for r in (fast, ref):
        assert r["goal_reached"], r["goal"]
        assert max(r["max_state_bound_violation"]) <= 1e-9
    assert fast["engine"] in ("c", "kernel")     # (the compiled engine "auto" takes)
    assert abs(fast["closed_loop_cost"] - ref["closed_loop_cost"]) <= 0.02 * ref["closed_loop_cost"]


@pytest.mark.slow
def test_quadtank_id_keeps_its_promise_around_the_operating_input():
    from idmpc.studies.plant_design import design_plant_experiment

    runs, alpha = 100, 0.95
    res = design_plant_experiment("quadtank-id", runs=runs, jobs=2)
    d, v = res.design, res.validation
    assert 0 <= d.margin <= 0.02 + 1e-9                 # calibrated to the requirement
    lower, upper = res.model.excitation_bounds
    assert np.all(d.excitation >= lower - 1e-12) and np.all(d.excitation <= upper + 1e-12)
    assert v.fraction_app_ok >= alpha - 3 * np.sqrt(alpha * (1 - alpha) / runs)
