"""From a design to a stand-in rig and back: the proved signal, data files, identification,
coverage of the confidence ellipsoid and the application check, as a user would run them."""

import json

import numpy as np
import pytest
from scipy.io import savemat

import idmpc
from idmpc.cli import main
from idmpc.identification import load_data
from idmpc.scenario.kinds import load_scenario

SCENARIO = "fir-mpc-unconstrained"
TRUE_B = (1.03, 0.47)        # the rig differs from the design's model b = (1.0, 0.5)


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    assert main(["design", SCENARIO, "--mc", "200", "--no-figures", "--out", str(out / "run")]) == 0
    assert main(["signal", "design", "--from", str(out / "run" / "result.json"),
                 "--out", str(out / "u.csv")]) == 0
    return out


def _rig(u, rng, lam):
    return idmpc.fir(TRUE_B).simulate(u, np.sqrt(lam) * rng.standard_normal(u.size))


def test_round_trip_through_files_and_commands(design, tmp_path, capsys):
    u = load_data(design / "u.csv", y="u").u        # the file holds the input only
    lam = load_scenario(SCENARIO).model.lambda0
    rng = np.random.default_rng(2024)              # the rig's noise: the test's own seed
    y = _rig(u, rng, lam)
    (tmp_path / "rig.csv").write_text("sample,u,y\n" + "\n".join(
        f"{i},{a!r},{b!r}" for i, (a, b) in enumerate(zip(u.tolist(), y.tolist(), strict=True))) + "\n")
    savemat(tmp_path / "rig.mat", {"u": u[:, None], "y": y[:, None], "Ts": 1.0})
    for name in ("rig.csv", "rig.mat"):
        out = tmp_path / f"id-{name}"
        assert main(["identify", "--data", str(tmp_path / name), "--model", "fir(nb=2)", "--detrend", "none",
                     "--out", str(out)]) == 0
        res = json.loads((out / "result.json").read_text())
        ell = idmpc.ConfidenceEllipsoid(res["estimate"]["theta"], res["estimate"]["covariance"], 0.95)
        assert ell.mahalanobis2(np.array(TRUE_B)) < 20      # a sane estimate (χ²₂ 99.995 % ≈ 20)
        code = main(["check", "--estimate", str(out / "result.json"), "--scenario", SCENARIO,
                     "--samples", "200", "--out", str(tmp_path / f"check-{name}")])
        chk = json.loads((tmp_path / f"check-{name}" / "result.json").read_text())["check"]
        assert chk["verdict"] in ("yes", "no") and 0 <= chk["probability"]["value"] <= 1
        assert code == (0 if chk["verdict"] == "yes" else 1)      # the answer is the exit status
    csv_theta = json.loads((tmp_path / "id-rig.csv" / "result.json").read_text())["estimate"]["theta"]
    mat_theta = json.loads((tmp_path / "id-rig.mat" / "result.json").read_text())["estimate"]["theta"]
    assert csv_theta == mat_theta                     # the two files hold the same numbers
    assert "verdict" in capsys.readouterr().out


def test_coverage_and_verdicts_keep_the_designs_promise(design):
    """Over repeated rig experiments with the validated input: the true θ lies in the 95 %
    ellipsoid of θ̂ in ≈ 95 % of runs, and the check says yes in at least the fraction the
    design promised (α), within 3 binomial standard errors."""
    from idmpc.studies.check import check_against_scenario

    u = load_data(design / "u.csv", y="u").u
    s = load_scenario(SCENARIO, overrides={"design.application_set": "ellipsoid"})
    lam = s.model.lambda0
    design_result = json.loads((design / "run" / "result.json").read_text())
    promised = design_result["validation"]["fraction_app_ok"]
    rng = np.random.default_rng(99)
    structure = idmpc.fir([0.0, 0.0])
    runs, covered, yes = 300, 0, []
    for i in range(runs):
        est = idmpc.identify(structure, idmpc.IOData(u, _rig(u, rng, lam)))
        covered += bool(est.ellipsoid(0.95).contains(np.array(TRUE_B)))
        if i < 40:
            yes.append(check_against_scenario(est, s, samples=150, seed=i).ok)
    se = np.sqrt(0.95 * 0.05 / runs)
    assert abs(covered / runs - 0.95) <= 3 * se, covered / runs
    frac = float(np.mean(yes))
    se_yes = np.sqrt(promised * (1 - promised) / len(yes)) + 1 / len(yes)
    assert frac >= min(promised, 0.95) - 3 * se_yes, (frac, promised)


def test_a_short_record_is_not_good_enough_and_the_factor_says_how_much_more(design, tmp_path, capsys):
    """Too few samples: exit 1 and a factor f; a record f times longer (same input power)
    passes the design's test (the covariance scales as 1/N), one much shorter does not."""
    from idmpc.studies.check import check_against_scenario

    u_full = load_data(design / "u.csv", y="u").u
    lam = load_scenario(SCENARIO).model.lambda0
    rng = np.random.default_rng(5)
    short = u_full[:60]
    y = _rig(short, rng, lam)
    (tmp_path / "short.csv").write_text("sample,u,y\n" + "\n".join(
        f"{i},{a!r},{b!r}" for i, (a, b) in enumerate(zip(short.tolist(), y.tolist(), strict=True))) + "\n")
    out = tmp_path / "id"
    assert main(["identify", "--data", str(tmp_path / "short.csv"), "--model", "fir(nb=2)", "--detrend",
                 "none", "--out", str(out)]) == 0
    s = load_scenario(SCENARIO, overrides={"design.application_set": "ellipsoid"})
    code = main(["check", "--estimate", str(out / "result.json"), "--scenario", SCENARIO, "--set",
                 "design.application_set=ellipsoid", "--samples", "0", "--out", str(tmp_path / "chk")])
    chk = json.loads((tmp_path / "chk" / "result.json").read_text())["check"]
    assert code == 1 and chk["verdict"] == "no"
    f = chk["data_factor"]
    assert f > 1 and "× the samples" in capsys.readouterr().out
    # the same input, repeated to 2 f times the length: the test passes in most records
    n_long = int(np.ceil(2 * f * short.size))
    long_u = np.resize(u_full, n_long)
    passed = 0
    for _ in range(20):
        est = idmpc.identify(idmpc.fir([0.0, 0.0]), idmpc.IOData(long_u, _rig(long_u, rng, lam)))
        passed += check_against_scenario(est, s, samples=0, seed=0).contained
    assert passed >= 15, passed
