"""A plant of one's own from a Python file named in the scenario: it runs the MPC from the
CLI as a built-in does (the same closed loop as the plant built in Python), and a mistake in
the file is reported as the user's — the file, the line and the error — with the field."""

import json
import textwrap

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.scenario import ScenarioError
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.studies.mpc import run_mpc

TANK = '''
import casadi as ca
import idmpc

def _rhs(x, u, p):
    # a tank with an outflow through a valve: dh/dt = (q_in − a √(2 g max(h, 0))) / A
    return [(u[0] - p["a"] * ca.sqrt(2 * p["g"] * ca.fmax(x[0], 0))) / p["A"]]

def plant():
    return idmpc.Plant("tank", ("h",), ("q",), _rhs, {"a": 0.3, "g": 981.0, "A": 30.0},
                       ((0.0,), (60.0,)), x_scale=(10.0,))
'''

SCENARIO = '''
name = "my-tank"
kind = "mpc"

[plant]
file = "tank.py"
parameters = { A = 25.0 }

[task]
x0 = [5.0]
target = [8.0]
duration = 60.0
hold = 20.0
tolerance = [0.05]

[mpc]
Ts = 1.0
horizon = 20
state_weight = [1.0]
input_weight = [1e-3]
engine = "osqp"
jit = false
'''


def _files(tmp_path, source=TANK, scenario=SCENARIO):
    (tmp_path / "tank.py").write_text(textwrap.dedent(source))
    path = tmp_path / "my-tank.toml"
    path.write_text(scenario)
    return path


def test_plant_file_runs_the_mpc_like_the_plant_built_in_python(tmp_path, monkeypatch):
    path = _files(tmp_path)
    monkeypatch.chdir(tmp_path.parent)            # the file is found beside the scenario, not here
    sc = load_mpc_scenario(path)
    plant = sc.plant.build()
    assert plant.parameters["A"] == 25.0 and plant.name == "tank"
    res = run_mpc(sc)
    res.raise_for_status()
    assert res.summary["goal_reached"]
    # the same plant written here: the same closed loop
    ns = {}
    exec(textwrap.dedent(TANK), ns)
    mine = ns["plant"]().with_parameters(A=25.0)
    ctrl = idmpc.make_controller(mine, res.settings, "osqp")
    run = idmpc.simulate_mpc(mine, ctrl, np.array([5.0]), res.run.u.shape[0])
    np.testing.assert_allclose(run.x, res.run.x, rtol=1e-9, atol=1e-9)
    out = tmp_path / "out"
    assert main(["mpc", str(path), "--out", str(out)]) == 0
    assert json.loads((out / "result.json").read_text())["goal_reached"]


@pytest.mark.parametrize("source, field, words", [
    ("def plant(:\n    pass\n", "plant.file", ["tank.py line 1", "SyntaxError"]),
    ("import idmpc\n\ndef plant():\n    return idmpc.Plant('t', ('h',), ('q',), lambda x, u, p: [u[0] - k * x[0]], {},"
     " ((0.0,), (1.0,)))\n", "plant.file", ["tank.py line 4", "'k' is not defined"]),
    ("x = 1\n", "plant.name", ["defines no 'plant'"]),
    ("def plant():\n    return 3\n", "plant.name", ["must be an idmpc.Plant"]),
    ("def plant():\n    raise RuntimeError('no license')\n", "plant.file", ["tank.py line 2", "no license"]),
])
def test_mistakes_in_the_plant_file_are_the_users_with_file_and_line(tmp_path, source, field, words):
    path = _files(tmp_path, source)
    with pytest.raises(ScenarioError) as err:
        load_mpc_scenario(path)
    assert err.value.field == field
    for w in words:
        assert w in str(err.value), str(err.value)


def test_missing_file_and_unknown_parameter_are_named(tmp_path):
    path = _files(tmp_path, scenario=SCENARIO.replace('"tank.py"', '"nowhere.py"'))
    with pytest.raises(ScenarioError) as err:
        load_mpc_scenario(path)
    assert err.value.field == "plant.file" and "nowhere.py" in str(err.value)
    path = _files(tmp_path, scenario=SCENARIO.replace("A = 25.0", "B = 1.0"))
    with pytest.raises(ScenarioError) as err:
        load_mpc_scenario(path)
    assert err.value.field == "plant.parameters"


def test_a_plant_from_a_file_reaches_parallel_workers(tmp_path):
    from idmpc.parallel import parallel_map
    from idmpc.plants.user import load_user_plant

    _files(tmp_path)
    plant = load_user_plant(tmp_path / "tank.py")
    rate = _Rate(plant)
    xs = [1.0, 4.0, 9.0]
    assert parallel_map(rate, xs, jobs=2) == [rate(x) for x in xs]


class _Rate:
    def __init__(self, plant):
        self.plant = plant

    def __call__(self, h):
        return float(self.plant(np.array([h]), np.array([10.0]))[0])
