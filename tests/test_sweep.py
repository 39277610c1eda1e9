"""Sweeps: the theory's scaling, tidy outputs, and resumption after a kill."""

import json

import numpy as np
import pytest

from idmpc.cli import main
from idmpc.scenario import ScenarioError, parse_scenario
from idmpc.scenario.overrides import parse_grid
from idmpc.studies.sweep import sweep

GIVEN = {"name": "given", "seed": 1,
         "model": {"structure": "fir", "b": [1.0, 0.5], "lambda0": 0.5},
         "application": {"controller": "hessian", "hessian": [[0.13, 0.05], [0.05, 0.18]]},
         "experiment": {"N": 300, "gamma": 50.0},
         "design": {"family": "partial_correlation", "order": 2},
         "validation": {"runs": 0}}


def test_power_is_exactly_proportional_to_gamma_over_N(tmp_path):
    """Under the application ellipsoid alone, I ⪰ (γλ₀χ²/2N) V'' is linear in γ/N, so the
    least power is c·γ/N."""
    rows = sweep(parse_scenario(GIVEN), parse_grid(["gamma=10,30,100,300", "N=200,500,1000"]), tmp_path)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows)
    c = [r["designed_power"] * r["point"]["experiment.N"] / r["point"]["experiment.gamma"] for r in rows]
    np.testing.assert_allclose(c, c[0], rtol=1e-6)
    csv = (tmp_path / "sweep.csv").read_text().splitlines()
    assert csv[0].startswith("experiment.gamma,experiment.N,status,input_power") and len(csv) == 13
    for fig in ("power_vs_gamma.png", "power_vs_N.png"):
        assert (tmp_path / fig).stat().st_size > 5000


def test_resume_refuses_a_changed_sweep_and_an_existing_folder(tmp_path):
    sweep(parse_scenario(GIVEN), parse_grid(["gamma=10,30"]), tmp_path)
    with pytest.raises(ScenarioError, match="pass --resume"):
        sweep(parse_scenario(GIVEN), parse_grid(["gamma=10,30"]), tmp_path)
    with pytest.raises(ScenarioError, match="belongs to another sweep"):
        sweep(parse_scenario(GIVEN), parse_grid(["gamma=10,30,100"]), tmp_path, resume=True)
    again = sweep(parse_scenario(GIVEN), parse_grid(["gamma=10,30"]), tmp_path, resume=True)
    assert len(again) == 2


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_killed_sweep_resumes_to_the_uninterrupted_result(tmp_path, sig):
    from killing import SCENARIO, run_and_kill

    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO.format(name="killme", seed=2))
    grid = ["--grid", "gamma=10,20,30,40,50,60", "--mc", "100"]
    ref_out = tmp_path / "ref"
    assert main(["sweep", str(scen), *grid, "--out", str(ref_out)]) == 0
    out = tmp_path / "cut"
    partial = run_and_kill(["sweep", str(scen), *grid, "--out", str(out)], out / "points.jsonl", 3, sig)
    assert 0 < partial < 6  # killed part-way
    assert main(["sweep", str(scen), *grid, "--out", str(out), "--resume"]) == 0
    ref = {json.dumps(r["point"]): r for r in json.loads((ref_out / "sweep.json").read_text())["rows"]}
    got = json.loads((out / "sweep.json").read_text())["rows"]
    assert len(got) == 6 and len({json.dumps(r["point"]) for r in got}) == 6  # nothing lost or twice
    for r in got:
        exp = ref[json.dumps(r["point"])]
        for k in ("designed_power", "fraction_app_ok", "white_fraction_app_ok"):
            assert r[k] == exp[k]
