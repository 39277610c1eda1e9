"""The command line: exit codes, files and messages."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.io import loadmat

from idmpc.cli import main


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "idmpc 0." in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "signal" in out and "identify" in out


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "idmpc.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("idmpc ")


@pytest.mark.parametrize("suffix", [".csv", ".npy", ".mat"])
def test_signal_files(tmp_path, capsys, suffix):
    out = tmp_path / f"u{suffix}"
    assert main(["signal", "prbs", "--length", "127", "--power", "0.25", "--seed", "3",
                 "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["power"] == pytest.approx(0.25) and info["order"] == 7
    if suffix == ".csv":
        lines = out.read_text().splitlines()
        assert lines[0] == "sample,u" and len(lines) == 128
        values = np.array([float(line.split(",")[1]) for line in lines[1:]])
    elif suffix == ".npy":
        values = np.load(out)
    else:
        values = loadmat(out)["u"][:, 0]
    np.testing.assert_allclose(np.abs(values), 0.5)
    # same seed, same signal
    out2 = tmp_path / f"v{suffix}"
    main(["signal", "prbs", "--length", "127", "--power", "0.25", "--seed", "3", "--out", str(out2)])
    assert out.read_bytes() == out2.read_bytes() or suffix == ".mat"


def test_signal_multisine_band(tmp_path, capsys):
    out = tmp_path / "m.npy"
    assert main(["signal", "multisine", "--length", "512", "--band", "0", "0.25", "--out", str(out)]) == 0
    u = np.load(out)
    assert np.mean(u**2) == pytest.approx(1.0)
    spec = np.abs(np.fft.rfft(u)) ** 2
    assert spec[70:].sum() < 1e-20 * spec.sum()


@pytest.mark.parametrize("args, message", [
    (["signal", "white", "--length", "0", "--out", "x.csv"], "--length must be ≥ 1"),
    (["signal", "white", "--length", "10", "--power", "-1", "--out", "x.csv"], "--power must be > 0"),
    (["signal", "rbs", "--length", "10", "--band", "0.6", "0.2", "--out", "x.csv"], "band must be"),
    (["signal", "white", "--length", "10", "--out", "x.txt"], "must end in .csv, .npy, .npz, .mat"),
    (["signal", "white", "--out", "x.csv"], "needs --length N"),
    (["identify", "dcmotr", "--mc", "0"], "did you mean 'dcmotor'"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_identify_writes_results(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["identify", "arx", "--input", "white", "--length", "400", "--mc", "50",
                 "--seed", "1", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["system"]["names"] == ["a1", "b1", "b2"]
    assert result["monte_carlo"]["runs"] == 50
    assert (out / "ellipse.png").stat().st_size > 1000
    assert (out / "input.csv").read_text().startswith("sample,u")


def test_signal_from_a_design_file(tmp_path, capsys):
    import idmpc
    from idmpc.design import ApplicationEllipsoid, Experiment, MovingAverage, design_input
    from idmpc.io import write_json

    res = design_input(idmpc.fir([0.5, 0.3]), Experiment(300, 0.1), MovingAverage(4),
                       [ApplicationEllipsoid(np.array([[1.0, 0.3], [0.3, 0.5]]), 50.0)])
    write_json(tmp_path / "result.json", {"design": res.summary()})
    out = tmp_path / "u.npy"
    assert main(["signal", "design", "--from", str(tmp_path / "result.json"), "--length", "50000",
                 "--seed", "1", "--out", str(out)]) == 0
    u = np.load(out)
    assert abs(np.mean(u**2) / res.input_power - 1) < 0.02
    assert main(["signal", "design", "--length", "10", "--out", str(out)]) == 2
    assert "needs --from" in capsys.readouterr().err


@pytest.mark.parametrize("realization", ["periodic", "filter"])
def test_signal_from_a_design_is_the_validated_input(tmp_path, capsys, realization):
    run = tmp_path / "run"
    assert main(["design", "fir-mpc-unconstrained", "--mc", "2", "--no-figures", "--seed", "5",
                 "--set", f"design.realization={realization}", "--set", "design.family=moving_average",
                 "--out", str(run)]) == 0
    validated = np.loadtxt(run / "input.csv", delimiter=",", skiprows=1)[:, 1]
    capsys.readouterr()
    for suffix in (".csv", ".mat", ".npz"):
        a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        for out in (a, b):
            assert main(["signal", "design", "--from", str(run / "result.json"), "--out", str(out)]) == 0
            info = json.loads(capsys.readouterr().out)
            assert info["reproduces_validated"] is True and info["length"] == validated.size
        assert a.read_bytes() == b.read_bytes()
        if suffix == ".csv":
            values = np.loadtxt(a, delimiter=",", skiprows=1)[:, 1]
        elif suffix == ".mat":
            mat = loadmat(a)
            values = mat["u"][:, 0]
            assert float(mat["amplitude"][0, 0]) == np.max(np.abs(validated))
        else:
            values = np.load(a)["u"]
        assert np.array_equal(values, validated)
    # a new realization only on request, its seed recorded and reproducible
    for out in (tmp_path / "n1.npy", tmp_path / "n2.npy"):
        assert main(["signal", "design", "--from", str(run / "result.json"), "--length", "400",
                     "--seed", "9", "--out", str(out)]) == 0
        info = json.loads(capsys.readouterr().out)
        assert info["reproduces_validated"] is False and info["seed"] == 9
    assert np.array_equal(np.load(tmp_path / "n1.npy"), np.load(tmp_path / "n2.npy"))
    # a record that does not match what the design gives is refused, never replaced
    res = json.loads((run / "result.json").read_text())
    res["signal"]["sha256"] = "0" * 64
    (run / "result.json").write_text(json.dumps(res))
    assert main(["signal", "design", "--from", str(run / "result.json"), "--out", str(tmp_path / "x.csv")]) == 2
    assert "differs from the validated signal" in capsys.readouterr().err


def test_mpc_command_writes_results(tmp_path, capsys):
    out = tmp_path / "pb"
    assert main(["mpc", "pendulum-balance", "--out", str(out), "--set", "task.duration=1.0"]) == 0
    res = json.loads((out / "result.json").read_text())
    for key in ("plant", "method", "dt", "horizon", "steps", "step_ms", "closed_loop_cost", "goal_reached",
                "max_constraint_violation", "qp_failures", "steady_state_offset"):
        assert key in res
    assert set(res["steady_state_offset"]) == {"theta_p", "omega_p", "theta_r", "omega_r"}
    assert res["steps"] == 50 and set(res["step_ms"]) == {"median", "p95", "max"}
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,theta_p,omega_p,theta_r,omega_r,current" and len(lines) == 52
    assert (out / "trajectory.png").stat().st_size > 5000
    assert (out / "animation.gif").read_bytes()[:3] == b"GIF"
    printed = capsys.readouterr().out
    assert f"pendulum-balance [slmpc, {res['engine']}]" in printed and res["engine"] in ("c", "kernel")


def test_mpc_command_errors(tmp_path, capsys):
    assert main(["mpc", "fir-mpc-constrained", "--out", str(tmp_path)]) == 2
    assert "is a 'design' scenario" in capsys.readouterr().err
    assert main(["mpc", "pendulum-balance", "--set", "mpc.horizon=0", "--out", str(tmp_path)]) == 2
    assert "mpc.horizon: must be ≥ 1" in capsys.readouterr().err


def test_cache_lists_and_clears_kernels_by_last_use(tmp_path, capsys, monkeypatch):
    import os
    import time

    monkeypatch.setenv("IDMPC_CACHE_DIR", str(tmp_path))
    k = tmp_path / "kernels"
    (k / "__pycache__").mkdir(parents=True)
    old, new = k / "arm_0123.py", k / "pendulum_4567.py"
    for f in (old, new, k / "__pycache__" / "arm_0123.lin-8.py311.nbi",
              k / "__pycache__" / "pendulum_4567.lin-8.py311.nbi"):
        f.write_text("x" * 100)
    c = tmp_path / "c"          # the C engine's libraries and their sources
    c.mkdir()
    old_lib, new_lib = c / "arm_0123_mpc_step_89ab.so", c / "pendulum_4567_mpc_step_cdef.so"
    for f in (old_lib, old_lib.with_suffix(".c"), new_lib, new_lib.with_suffix(".c")):
        f.write_text("y" * 50)
    week = time.time() - 7 * 86400
    os.utime(old, (week, week))
    os.utime(old_lib, (week, week))
    assert main(["cache"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert {e["plant"] for e in listing["kernels"]} == {"arm", "pendulum"}
    assert {e["library"] for e in listing["c_libraries"]} == {"arm_0123_mpc_step", "pendulum_4567_mpc_step"}
    assert listing["total_bytes"] == 400 + 200
    assert main(["cache", "--clear", "--older-than", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["removed"] == [str(old), str(old_lib)]
    assert not old.exists() and not (k / "__pycache__" / "arm_0123.lin-8.py311.nbi").exists()
    assert not old_lib.exists() and not old_lib.with_suffix(".c").exists()
    assert new.exists() and new_lib.exists()
    assert main(["cache", "--older-than", "3"]) == 2          # needs --clear
    assert "--clear" in capsys.readouterr().err
    assert main(["cache", "--clear"]) == 0 and not new.exists() and not new_lib.exists()


def _write_csv(path, t, u, y):
    path.write_text("time [s],voltage [V],angle [rad]\n" + "\n".join(
        f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)) + "\n")


def test_identify_from_measured_data(tmp_path, capsys):
    import idmpc
    from idmpc.identification import load_estimate

    rng = np.random.default_rng(0)
    true = idmpc.output_error([0.5, 0.3], [-1.2, 0.5])
    for name in ("est", "val"):
        u = rng.standard_normal(800)
        _write_csv(tmp_path / f"{name}.csv", 0.01 * np.arange(800), u,
                   true.simulate(u, 0.3 * rng.standard_normal(800)) + 2.0)
    out = tmp_path / "id"
    assert main(["identify", "--data", str(tmp_path / "est.csv"), "--u", "voltage", "--y", "angle",
                 "--model", "oe(nb=1:2, nf=1:2)", "--validation", str(tmp_path / "val.csv"),
                 "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["order_selection"]["best"] == "oe(nb=2, nf=2, nk=1)"
    assert len(res["order_selection"]["table"]) == 4
    est = res["estimate"]
    assert est["names"] == ["b1", "b2", "f1", "f2"] and np.shape(est["covariance"]) == (4, 4)
    assert all(abs(v - t) < 4 * s for v, t, s in zip(est["theta"], true.theta, est["std"].values(), strict=True))
    assert res["data"]["Ts"] == pytest.approx(0.01) and res["data"]["offsets"]["y"] == pytest.approx(2.0, abs=0.1)
    assert res["residuals"]["estimation"]["passed"] and res["fit"]["on"] == "validation"
    loaded = load_estimate(out / "model.json")
    np.testing.assert_array_equal(loaded.theta, est["theta"])
    assert loaded.model.Ts == pytest.approx(0.01)
    for fig in ("compare.png", "residuals.png"):
        assert (out / fig).stat().st_size > 5000
    # a too-small structure is reported by its residual tests (exit 0: an analysis, not a failure)
    capsys.readouterr()
    assert main(["identify", "--data", str(tmp_path / "est.csv"), "--u", "voltage", "--y", "angle",
                 "--model", "oe(nb=1, nf=1)", "--out", str(tmp_path / "small")]) == 0
    assert "REJECTED" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--data", "d.csv"], "needs --model"),
    (["--data", "d.csv", "--model", "oe(nb=2)"], "give nf=…"),
    (["--data", "none.csv", "--model", "oe(nb=2,nf=2)"], "no such file"),
    (["--data", "d.csv", "--model", "oe(nb=1,nf=1)", "--u", "volt"], "no variable 'volt' for the input"),
    (["arx", "--data", "d.csv", "--model", "oe(nb=1,nf=1)"], "not both"),
    (["arx", "--model", "oe(nb=1,nf=1)"], "--model applies to --data only"),
])
def test_identify_data_mistakes(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(1)
    _write_csv(tmp_path / "d.csv", 0.1 * np.arange(50), rng.standard_normal(50), rng.standard_normal(50))
    (tmp_path / "d.csv").write_text((tmp_path / "d.csv").read_text().replace("voltage [V]", "u").replace(
        "angle [rad]", "y"))
    assert main(["identify", *args]) == 2
    assert message in capsys.readouterr().err
