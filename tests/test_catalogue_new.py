"""The bad-input catalogue for what came after the first one: measured data files, the model
grammar, `check` against another structure, a tampered design result, estimator settings,
MPC constraint matrices, terminal weights, plant-design and MPC-X fields — each a clear
error naming the field (exit 2/3, at most three lines, no traceback) — and valid variants
that must run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.io import savemat

from test_catalogue import _check, _in_process

D = "fir-mpc-unconstrained"
M = "pendulum-balance"
P = "pendulum-balance-id"
X = "mpcx-linear"
XN = "mpcx-nonlinear"


def _rows(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    rng = np.random.default_rng(0)
    u = rng.standard_normal(200)
    y = np.convolve(u, [0.0, 1.0, 0.5])[:200] + 0.1 * rng.standard_normal(200)
    good = [(0.1 * i, u[i], y[i]) for i in range(200)]
    _rows(d / "good.csv", "t,u,y", good)
    (d / "empty.csv").write_text("")
    (d / "header.csv").write_text("t,u,y\n")
    _rows(d / "text.csv", "t,u,y", [*good[:5], (0.5, "abc", 1.0), *good[6:]])
    _rows(d / "nanrow.csv", "t,u,y", [*good[:7], (0.7, "nan", "nan"), *good[8:]])
    _rows(d / "ragged.csv", "t,u,y", [*good[:3], (0.3, 1.0), *good[4:]])
    _rows(d / "one.csv", "t,u,y", good[:1])
    _rows(d / "gap.csv", "time (s),u,y", good[:50] + good[51:])
    _rows(d / "backwards.csv", "t,u,y", good[::-1])
    _rows(d / "nounit.csv", "time [parsec],u,y", good)
    _rows(d / "numbers.csv", "1,2,3", good)
    savemat(d / "wrong.mat", {"a": u, "b": y})
    savemat(d / "badts.mat", {"u": u, "y": y, "Ts": -0.1})
    savemat(d / "matrix.mat", {"u": np.column_stack([u, u, u]), "y": y})
    np.savez(d / "short.npz", u=u, y=y[:150])
    (d / "binary.csv").write_bytes(bytes(range(256)) * 4)
    (d / "folder.csv").mkdir()
    (d / "data.xyz").write_text("1 2 3\n")
    # an FIR(nb=3) estimate (the design scenario is FIR nb=2) and an ARX one
    for name, spec in (("fir3", "fir(nb=3)"), ("arx", "arx(na=1,nb=2)"), ("fir2", "fir(nb=2)")):
        r = _in_process(["identify", "--data", str(d / "good.csv"), "--model", spec, "--detrend", "none",
                         "--out", str(d / f"id-{name}")], d)
        assert r.returncode == 0, r.stderr
    # a design result, then tampered copies of it
    r = _in_process(["design", D, "--mc", "0", "--no-figures", "--out", str(d / "design")], d)
    assert r.returncode == 0, r.stderr
    res = json.loads((d / "design" / "result.json").read_text())
    bad = json.loads(json.dumps(res))
    bad["design"]["parameters"][0] *= 1.5
    (d / "tampered.json").write_text(json.dumps(bad))
    bad = json.loads(json.dumps(res))
    del bad["signal"]
    (d / "nosignal.json").write_text(json.dumps(bad))
    (d / "notjson.json").write_text("{ this is not json")
    (d / "list.json").write_text("[1, 2, 3]")
    return d


def _data(name, *extra):
    return ["identify", "--data", "{d}/" + name, "--model", "fir(nb=2)", *extra]


#: (id, argv, exit code, text the message must contain)
CASES = [
    # -- data files
    ("data-empty", _data("empty.csv"), 2, "empty"),
    ("data-header-only", _data("header.csv"), 2, "header.csv"),
    ("data-text-cell", _data("text.csv"), 2, "'abc' is not a number"),
    ("data-nan-row", _data("nanrow.csv"), 2, "non-finite"),
    ("data-ragged", _data("ragged.csv"), 2, "fields"),
    ("data-one-sample", _data("one.csv"), 2, "one.csv"),
    ("data-gap", _data("gap.csv"), 2, "not uniform"),
    ("data-backwards", _data("backwards.csv"), 2, "does not increase"),
    ("data-bad-time-unit", _data("nounit.csv"), 2, "not a time unit"),
    ("data-no-header", _data("numbers.csv"), 2, "header"),
    ("data-wrong-mat-vars", _data("wrong.mat"), 2, "no variable"),
    ("data-mat-bad-ts", _data("badts.mat"), 2, "Ts"),
    ("data-mat-matrix", _data("matrix.mat"), 2, "linearly dependent"),
    ("data-npz-unequal", _data("short.npz"), 2, "short.npz"),
    ("data-binary", _data("binary.csv"), 2, "binary.csv"),
    ("data-folder", _data("folder.csv"), 2, "folder.csv"),
    ("data-unknown-format", _data("data.xyz"), 2, "unknown data format"),
    ("data-missing", _data("nope.csv"), 2, "no such file"),
    ("data-missing-column", _data("good.csv", "--u", "voltage"), 2, "voltage"),
    ("data-two-inputs", _data("good.csv", "--u", "u,t"), 2, "'t' is the record's time"),
    ("data-ts-contradicts", _data("good.csv", "--Ts", "0.5"), 2, "must agree"),
    ("data-ts-negative", _data("good.csv", "--Ts", "-1"), 2, "Ts"),
    ("data-ts-nan", _data("good.csv", "--Ts", "nan"), 2, "Ts"),
    # -- the model grammar
    ("spec-empty-value", ["identify", "--data", "{d}/good.csv", "--model", "oe(nb=2,nf=)"], 2, "nf"),
    ("spec-empty-range", ["identify", "--data", "{d}/good.csv", "--model", "arx(na=1:0,nb=1)"], 2, "na"),
    ("spec-negative-nk", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=2,nk=-1)"], 2, "nk"),
    ("spec-import", ["identify", "--data", "{d}/good.csv", "--model", "__import__('os')"], 2, "model"),
    ("spec-unknown-structure", ["identify", "--data", "{d}/good.csv", "--model", "narmax(nb=2)"], 2,
     "narmax"),
    ("spec-unbalanced", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=2"], 2, "model"),
    ("spec-float-order", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=2.5)"], 2, "nb"),
    ("spec-zero-order", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=0)"], 2, "nb"),
    ("spec-unknown-key", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=2,nx=3)"], 2, "nx"),
    ("spec-huge-order", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=5000)"], 2, "parameters"),
    # -- check with an estimate that is not the scenario's structure
    ("check-other-size", ["check", "--estimate", "{d}/id-fir3/result.json", "--scenario", D, "--samples", "0"],
     2, "estimate"),
    ("check-other-structure", ["check", "--estimate", "{d}/id-arx/result.json", "--scenario", D,
                               "--samples", "0"], 2, "estimate"),
    ("check-missing-estimate", ["check", "--estimate", "{d}/nope.json", "--scenario", D], 2, "nope.json"),
    ("check-not-json", ["check", "--estimate", "{d}/notjson.json", "--scenario", D], 2, "notjson.json"),
    ("check-json-list", ["check", "--estimate", "{d}/list.json", "--scenario", D], 2, "list.json"),
    ("check-mpc-scenario", ["check", "--estimate", "{d}/id-fir2/result.json", "--scenario", M,
                            "--samples", "0"], 2, "scenario"),
    ("check-negative-samples", ["check", "--estimate", "{d}/id-fir2/result.json", "--scenario", D,
                                "--samples", "-5"], 2, "--samples"),
    # -- signal design --from a design result
    ("signal-tampered", ["signal", "design", "--from", "{d}/tampered.json", "--out", "{d}/s1.csv"], 2,
     "SHA-256"),
    ("signal-no-signal", ["signal", "design", "--from", "{d}/nosignal.json", "--out", "{d}/s2.csv"], 2,
     "signal"),
    ("signal-not-json", ["signal", "design", "--from", "{d}/notjson.json", "--out", "{d}/s3.csv"], 2,
     "notjson.json"),
    ("signal-list-json", ["signal", "design", "--from", "{d}/list.json", "--out", "{d}/s4.csv"], 2,
     "list.json"),
    ("signal-missing", ["signal", "design", "--from", "{d}/nope.json", "--out", "{d}/s5.csv"], 2, "nope.json"),
    ("signal-estimate-as-design", ["signal", "design", "--from", "{d}/id-fir2/result.json", "--out",
                                   "{d}/s6.csv"], 2, "design"),
    # -- estimator settings
    ("ekf-unknown-state", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                           "estimator.measured=['phi']", "--set", "simulation.measurement_noise=[0.01]"], 2,
     "estimator.measured"),
    ("ekf-no-measured", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf"], 2, "estimator.measured"),
    ("ekf-negative-noise", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                            "estimator.measured=['theta_p']", "--set", "estimator.process_noise=[-1,0,0,0]", "--set",
                            "simulation.measurement_noise=[0.01]"], 2,
     "process_noise"),
    ("ekf-noise-length", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                          "estimator.measured=['theta_p']", "--set", "estimator.process_noise=[1e-3]", "--set",
                          "simulation.measurement_noise=[0.01]"], 2,
     "process_noise"),
    ("ekf-duplicate-state", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                             "estimator.measured=['theta_p','theta_p']", "--set",
                             "simulation.measurement_noise=[0.01,0.01]"], 2, "estimator.measured"),
    ("ekf-kind-bad", ["mpc", M, "--steps", "5", "--set", "estimator.kind=particle"], 2, "estimator.kind"),
    # -- MPC constraint matrices, terminal weights
    ("mpc-C-ragged", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[1,0,0,0],[1,0]]", "--set", "mpc.c_upper=[1,1]"],
     2, "mpc.C"),
    ("mpc-C-columns", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[1,0]]", "--set", "mpc.c_upper=[1]"], 2,
     "mpc.C"),
    ("mpc-D-columns", ["mpc", M, "--steps", "5", "--set", "mpc.D=[[1,2]]", "--set", "mpc.c_upper=[1]"], 2,
     "mpc.D"),
    ("mpc-c-sides-length", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[1,0,0,0]]", "--set",
                            "mpc.c_upper=[1,2]"], 2, "mpc.C"),
    ("mpc-C-no-sides", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[1,0,0,0]]"], 2, "mpc.C"),
    ("mpc-c-nan", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[1,0,0,0]]", "--set", "mpc.c_upper=[nan]"], 2,
     "mpc.c_upper"),
    ("mpc-P-not-psd", ["mpc", M, "--steps", "5", "--set",
                       "mpc.P=[[1,0,0,0],[0,-1,0,0],[0,0,1,0],[0,0,0,1]]"], 2, "mpc.P"),
    ("mpc-P-asymmetric", ["mpc", M, "--steps", "5", "--set",
                          "mpc.P=[[1,1,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"], 2, "mpc.P"),
    ("mpc-P-size", ["mpc", M, "--steps", "5", "--set", "mpc.P=[[1,0],[0,1]]"], 2, "mpc.P"),
    ("mpc-Q-not-psd", ["mpc", M, "--steps", "5", "--set", "mpc.Q=[[-1,0,0,0]]"], 2, "mpc.Q"),
    ("mpc-x-bounds-crossed", ["mpc", M, "--steps", "5", "--set", "mpc.x_lower=[0,1,0,0]", "--set",
                              "mpc.x_upper=[0,0,0,0]"], 2, "mpc.x"),
    ("mpc-x-bounds-length", ["mpc", M, "--steps", "5", "--set", "mpc.x_lower=[0,1]"], 2, "mpc.x_lower"),
    ("mpc-terminal-crossed", ["mpc", M, "--steps", "5", "--set", "mpc.terminal_lower=[1,0,0,0]", "--set",
                              "mpc.terminal_upper=[0,0,0,0]"], 2, "mpc.terminal"),
    ("mpc-du-asym-wrong", ["mpc", M, "--steps", "5", "--set", "mpc.du_bounds=[[1.0],[2.0]]"], 2,
     "mpc.du_bounds"),
    ("mpc-du-ragged-pair", ["mpc", M, "--steps", "5", "--set", "mpc.du_bounds=[[-1.0,-1.0],[1.0]]"], 2,
     "mpc.du_bounds"),
    ("data-empty-channel", _data("good.csv", "--u", ","), 2, "empty column name"),
    ("mpc-du-three", ["mpc", M, "--steps", "5", "--set", "mpc.du_bounds=[[-1.0],[2.0],[3.0]]"], 2,
     "mpc.du_bounds"),
    ("mpc-penalty-bad", ["mpc", M, "--steps", "5", "--set", "mpc.state_bound_penalty=soft"], 2,
     "state_bound_penalty"),
    ("mpc-horizon-zero", ["mpc", M, "--steps", "5", "--set", "mpc.horizon=0"], 2, "mpc.horizon"),
    ("mpc-Ts-negative", ["mpc", M, "--steps", "5", "--set", "mpc.Ts=-0.01"], 2, "mpc.Ts"),
    ("mpc-wrap-bad", ["mpc", M, "--steps", "5", "--set", "mpc.wrap=[9]"], 2, "wrap"),
    # -- plant-design fields
    ("plant-unknown-theta", ["design", P, "--mc", "0", "--set", "model.free=['J','mass']"], 2, "model.free"),
    ("plant-no-theta", ["design", P, "--mc", "0", "--set", "model.free=[]"], 2, "model.free"),
    ("plant-unknown-measured", ["design", P, "--mc", "0", "--set", "model.measured=['nope']"], 2,
     "model.measured"),
    ("plant-noise-length", ["design", P, "--mc", "0", "--set", "model.noise_std=[0.1,0.2,0.3,0.4,0.5]"], 2,
     "model.noise_std"),
    ("plant-noise-negative", ["design", P, "--mc", "0", "--set", "model.noise_std=[-0.1]"], 2,
     "model.noise_std"),
    ("plant-gamma-zero", ["design", P, "--mc", "0", "--set", "experiment.gamma=0"], 2, "experiment.gamma"),
    ("plant-feedback-bad", ["design", P, "--mc", "0", "--set", "experiment.feedback=pid"], 2,
     "experiment.feedback"),
    ("plant-hessian-bad", ["design", P, "--mc", "0", "--set", "hessian.method=fit"], 2, "hessian.method"),
    ("plant-levels-negative", ["design", P, "--mc", "0", "--set", "design.levels=[-0.1]"], 2, "design.levels"),
    ("plant-kinds-bad", ["design", P, "--mc", "0", "--set", "design.kinds=['sawtooth']"], 2, "design.kinds"),
    ("plant-unknown-plant", ["design", P, "--mc", "0", "--set", "plant.name=segway"], 2, "plant.name"),
    ("plant-from-a-file", ["mpc", M, "--steps", "5", "--set", "plant.name=my_plant.py"], 2, 'file = "my_plant.py"'),
    # -- MPC-X fields
    ("mpcx-kappa-zero", ["mpc", X, "--set", "application.kappa=0"], 2, "application.kappa"),
    ("mpcx-kappa-negative", ["mpc", X, "--set", "application.kappa=-1"], 2, "application.kappa"),
    ("mpcx-window-long", ["mpc", X, "--set", "mpc.window=100000"], 2, "window"),
    ("mpcx-every-zero", ["mpc", X, "--set", "mpc.reidentify_every=0"], 2, "mpc.reidentify_every"),
    ("mpcx-u-bounds-crossed", ["mpc", X, "--set", "mpc.u_bounds=[3.0, -3.0]"], 2, "mpc.u_bounds"),
    ("mpcx-warmup-long", ["mpc", X, "--set", "operation.warmup=100000"], 2, "operation"),
    ("mpcx-runs-negative", ["mpc", X, "--set", "validation.runs=-1"], 2, "validation.runs"),
    ("mpcx-plant-kappa", ["mpc", XN, "--set", "application.kappa=0"], 2, "application.kappa"),
    ("mpcx-plant-window", ["mpc", XN, "--set", "excitation.window=100000"], 2, "window"),
    ("mpcx-plant-theta-length", ["mpc", XN, "--set", "initial.theta=[1.0]"], 2, "initial.theta"),
]


@pytest.fixture(scope="module")
def results(files):
    out = {}
    for case in CASES:
        argv = [a.replace("{d}", str(files)) for a in case[1]]
        cwd = files / "cwd" / case[0]
        cwd.mkdir(parents=True, exist_ok=True)
        out[case[0]] = _in_process(argv, cwd)
    return out


def test_the_new_catalogue_is_large():
    assert len(CASES) >= 80 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_new_bad_input(case, results):
    _check(case, results[case[0]])


#: Valid variants: each must run (exit 0, or 1 for a check that answers "no").
VALID = [
    ("data-time-units", _data("gap.csv".replace("gap", "good"), "--Ts", "0.1"), (0,)),
    ("data-u-list-of-one", _data("good.csv", "--u", "u"), (0,)),
    ("data-mat-struct", ["identify", "--data", "{d}/struct.mat", "--model", "fir(nb=2)"], (0,)),
    ("spec-range", ["identify", "--data", "{d}/good.csv", "--model", "fir(nb=1:3)"], (0,)),
    ("spec-spaces", ["identify", "--data", "{d}/good.csv", "--model", " arx( na = 1 , nb = 2 ) "], (0,)),
    ("check-same-structure", ["check", "--estimate", "{d}/id-fir2/result.json", "--scenario", D,
                              "--samples", "50"], (0, 1)),
    ("signal-from-design", ["signal", "design", "--from", "{d}/design/result.json", "--out", "{d}/ok.csv"],
     (0,)),
    ("mpc-terminal-equality", ["mpc", M, "--steps", "20", "--no-animation", "--set",
                               "mpc.terminal_lower=[-1e9,0,-1e9,-1e9]", "--set",
                               "mpc.terminal_upper=[1e9,0,1e9,1e9]", "--set",
                               "mpc.state_bound_penalty=hard"], (0,)),
    ("mpc-du-asymmetric", ["mpc", M, "--steps", "20", "--no-animation", "--set", "mpc.du_bounds=[-2.0, 3.0]"],
     (0,)),
    ("mpc-du-pair", ["mpc", M, "--steps", "20", "--no-animation", "--set", "mpc.du_bounds=[[-2.0],[3.0]]"],
     (0,)),
    ("mpc-du-one-sided", ["mpc", M, "--steps", "20", "--no-animation", "--set", "mpc.du_bounds=[[-2.0],[inf]]"],
     (0,)),
    ("mpc-ekf", ["mpc", M, "--steps", "20", "--no-animation", "--set", "estimator.kind=ekf", "--set",
                 "estimator.measured=['theta_p','theta_r']", "--set", "simulation.measurement_noise=[1e-3,1e-3]"],
     (0,)),
    ("design-multisine-long-grid", ["design", D, "--mc", "0", "--no-figures", "--set", "design.family=multisine",
                                    "--set", "design.period=1024"], (0,)),
    ("design-given-hessian", ["design", D, "--mc", "0", "--no-figures", "--set", "application.controller=hessian",
                              "--set", "application.hessian=[[2.0,0.1],[0.1,1.0]]"], (0,)),
]


@pytest.mark.parametrize("case", VALID, ids=[c[0] for c in VALID])
def test_valid_variants_run(case, files):
    if case[0] == "data-mat-struct":
        g = np.loadtxt(files / "good.csv", delimiter=",", skiprows=1)
        savemat(files / "struct.mat", {"data": {"u": g[:, 1], "y": g[:, 2], "Ts": 0.1, "InputName": "v"}})
    argv = [a.replace("{d}", str(files)) for a in case[1]]
    if argv[0] in ("mpc", "design"):
        argv += ["--out", str(files / "valid" / case[0])]
    if argv[0] == "check":
        argv += ["--out", str(files / "valid" / case[0])]
    if argv[0] == "identify":
        argv += ["--out", str(files / "valid" / case[0])]
    cwd = files / "cwd-valid" / case[0]
    cwd.mkdir(parents=True, exist_ok=True)
    r = _in_process(argv, cwd)
    assert "Traceback" not in r.stderr + r.stdout
    assert r.returncode in case[2], r.stderr[-1500:]
