"""The MPC replayed along a record of the plant (shadow mode, ``idmpc mpc --replay``).

Independent truths: a record of the controller's own closed loop replays to its own inputs
(the replay is that loop when the record is the plant's), with and without input delays;
along another controller's record the MPC's rate bounds hold against the inputs the plant
received; through the EKF the estimates follow the recorded states.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.errors import DimensionError, InputError
from idmpc.identification.data import IOData
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.sim.replay import replay_channels, replay_mpc
from idmpc.studies.mpc import build_controller


def _record(plant, run, columns=None):
    return IOData(run.u, run.x[:-1] if columns is None else run.x[:-1, columns], run.t[1] - run.t[0],
                  input_name=plant.inputs,
                  output_name=plant.states if columns is None else tuple(plant.states[i] for i in columns))


@pytest.mark.parametrize("delay", [0, 2])
def test_the_controllers_own_loop_replays_to_its_own_inputs(delay):
    sc = load_mpc_scenario("pendulum-balance", overrides={"mpc.delay": delay})
    plant, ctrl = build_controller(sc, "slmpc", "auto")
    run = idmpc.simulate_mpc(plant, ctrl, np.asarray(sc.task.x0, float), 120)
    rep = replay_mpc(plant, ctrl, _record(plant, run))
    assert rep.steps_done == 120 and rep.error is None
    np.testing.assert_allclose(rep.u, run.u, atol=1e-9)
    np.testing.assert_allclose(rep.x_hat, run.x[:-1], atol=0)
    d = rep.to_dict()
    assert d["inputs"][0]["rms_difference"] < 1e-9 and d["fallbacks"] == 0


def test_along_another_controllers_record_the_rate_bound_holds_against_the_applied_input():
    sc = load_mpc_scenario("pendulum-balance")
    plant, ctrl = build_controller(sc, "slmpc", "auto")
    slow = load_mpc_scenario("pendulum-balance", overrides={"mpc.R": [[5.0]]})   # a gentler loop's record
    _, other = build_controller(slow, "slmpc", "auto")
    run = idmpc.simulate_mpc(plant, other, np.asarray(sc.task.x0, float), 120)
    du = 0.5
    bounded = idmpc.make_controller(plant, dataclasses.replace(ctrl.settings, du_bounds=[du]), "auto")
    rep = replay_mpc(plant, bounded, _record(plant, run))
    step = rep.u[1:] - rep.u_recorded[:-1]      # from the input the plant received, not the MPC's own
    assert np.max(np.abs(step)) <= du * (1 + 1e-9)
    assert rep.to_dict()["inputs"][0]["rms_difference"] > 0.1     # it would have acted otherwise


def test_through_the_ekf_the_replay_reads_the_measured_encoders():
    sc = load_mpc_scenario("pendulum-balance")
    plant, ctrl = build_controller(sc, "slmpc", "auto")
    x0 = np.asarray(sc.task.x0, float)
    run = idmpc.simulate_mpc(plant, ctrl, x0, 150)
    ekf = idmpc.ExtendedKalmanFilter(plant, ctrl.settings.Ts, ["theta_p", "theta_r"], 1e-3)
    assert replay_channels(plant, ekf) == (("current",), ("theta_p", "theta_r"))
    rec = _record(plant, run, [0, 2])
    rng = np.random.default_rng(4)
    noisy = IOData(rec.U, rec.Y + 1e-3 * rng.standard_normal(rec.Y.shape), rec.Ts, input_name=rec.input_names,
                   output_name=rec.output_names)
    rep = replay_mpc(plant, ctrl, noisy, estimator=ekf, x0_estimate=x0)
    err = rep.x_hat[50:] - run.x[50:-1]
    assert np.sqrt(np.mean(err[:, 0] ** 2)) < 3e-3           # θp from its encoder (σ = 1 mrad)
    assert np.sqrt(np.mean(err[:, 1] ** 2)) < 0.3            # ω_p, seen through the model
    with pytest.raises(DimensionError, match="the replay needs the inputs"):
        replay_mpc(plant, ctrl, _record(plant, run), estimator=ekf)
    with pytest.raises(InputError, match="sampled at Ts = 0.04"):
        replay_mpc(plant, ctrl, IOData(rec.U, rec.Y, 0.04, input_name=rec.input_names, output_name=rec.output_names),
                   estimator=ekf)


def test_the_cli_replays_a_csv_and_names_a_missing_column(tmp_path, capsys):
    sc = load_mpc_scenario("pendulum-balance")
    plant, ctrl = build_controller(sc, "slmpc", "auto")
    run = idmpc.simulate_mpc(plant, ctrl, np.asarray(sc.task.x0, float), 60)
    rows = np.column_stack([run.t[:-1], run.x[:-1], run.u])
    path = tmp_path / "rig.csv"
    path.write_text(",".join(["t", *plant.states, *plant.inputs]) + "\n"
                    + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows) + "\n")
    out = tmp_path / "rep"
    assert main(["mpc", "pendulum-balance", "--replay", str(path), "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["steps_done"] == 60 and res["inputs"][0]["rms_difference"] < 1e-9
    assert {p.name for p in out.iterdir()} >= {"replay.csv", "replay.png", "report.html", "result.json"}
    bad = tmp_path / "bad.csv"
    bad.write_text(path.read_text().replace("omega_r", "wheel_speed"))
    assert main(["mpc", "pendulum-balance", "--replay", str(bad), "--out", str(tmp_path / "no")]) == 2
    assert "omega_r" in capsys.readouterr().err
    assert not [p for p in (tmp_path / "no").iterdir() if not p.name.startswith(".")]   # nothing written
