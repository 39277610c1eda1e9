"""``idmpc identify --data`` with several channels: the quadruple tank measured as a rig
would record it (CSV with a time column and units, levels around their operating point),
identified black-box and grey-box, results per output, and the multichannel mistakes."""

import json

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.models.innovations import InnovationsModel

N = 1200


def _tank_csv(path, seed, point="non-minimum-phase", header="time [s],v1 [V],v2 [V],y1 [V],y2 [V]"):
    gb = idmpc.quadtank_greybox(point)
    rng = np.random.default_rng(seed)
    u = np.repeat(0.5 * np.sign(rng.standard_normal((N // 5 + 1, 2))), 5, axis=0)[:N]
    y = gb.matrices().simulate(u) + 0.02 * rng.standard_normal((N, 2))
    rows = [",".join(repr(float(v)) for v in (2.0 * k, *u[k], *y[k])) for k in range(N)]
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return gb


def test_identify_quadtank_black_box_and_grey_box(tmp_path, capsys):
    gb = _tank_csv(tmp_path / "est.csv", 1)
    _tank_csv(tmp_path / "val.csv", 2)
    out = tmp_path / "ss"
    assert main(["identify", "--data", str(tmp_path / "est.csv"), "--validation", str(tmp_path / "val.csv"),
                 "--u", "v1,v2", "--y", "y1,y2", "--model", "ss(n=3:4)", "--detrend", "none", "--x0", "zero",
                 "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["order_selection"]["best"] == "ss(n=4)"          # the validation fit picks the true order
    assert [c["name"] for c in res["data"]["inputs"]] == ["v1", "v2"]
    assert res["data"]["inputs"][0]["unit"] == "V" and res["data"]["Ts"] == pytest.approx(2.0)
    outs = res["validation"]["outputs"]
    assert set(outs) == {"y1", "y2"} and all(o["simulation_fit_percent"] > 85 for o in outs.values())
    model = InnovationsModel.from_dict(json.loads((out / "model.json").read_text()))
    # the black box found the plant's non-minimum-phase zero, outside the unit circle
    assert np.abs(model.zeros()).max() > 1
    true_zero = np.abs(gb.matrices().zeros()).max()
    assert abs(np.abs(model.zeros()).max() - true_zero) < 0.02
    for fig in ("compare.png", "singular_values.png"):
        assert (out / fig).stat().st_size > 5000
    printed = capsys.readouterr().out
    assert "y1: simulation fit" in printed and "y2: simulation fit" in printed
    # the grey box in (γ1, γ2, k1, k2): the published values within 3 standard errors
    out = tmp_path / "gb"
    assert main(["identify", "--data", str(tmp_path / "est.csv"), "--u", "v1,v2", "--y", "y1,y2",
                 "--model", "quadtank(point=non-minimum-phase)", "--detrend", "none", "--out", str(out)]) == 0
    est = json.loads((out / "result.json").read_text())["estimate"]
    assert est["names"] == ["gamma1", "gamma2", "k1", "k2"]
    assert all(abs(v - t) <= 3 * s for v, t, s in zip(est["theta"], gb.theta, est["std"], strict=True))


@pytest.mark.parametrize("args, message", [
    (["--model", "ss(n=4)", "--u", "v1,v9"], "no variable 'v9' for the input"),
    (["--model", "ss(m=4)"], "ss takes n=…, noise=…"),
    (["--model", "ss(n=0)"], "n must be ≥ 1"),
    (["--model", "quadtank(point=upside-down)"], "point must be one of"),
    (["--model", "oe(nb=2,nf=2)"], "'oe' is not a method for several inputs or outputs; use one of ss"),
    (["--model", "ss(n=4)", "--criterion", "fpe"], "fpe is for one output"),
    (["--model", "arx(na=1)"], "give nb="),
    (["--model", "ss(n=4)", "--criterion", "fit"], "needs --validation"),
])
def test_multichannel_mistakes_are_named(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    _tank_csv(tmp_path / "d.csv", 3)
    extra = [] if "--u" in args else ["--u", "v1,v2"]
    assert main(["identify", "--data", "d.csv", "--y", "y1,y2", *extra, *args]) == 2
    assert message in capsys.readouterr().err


def test_a_constant_channel_is_refused_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _tank_csv(tmp_path / "d.csv", 4)
    text = (tmp_path / "d.csv").read_text().splitlines()
    rows = [text[0]] + [",".join([*r.split(",")[:2], "3.0", *r.split(",")[3:]]) for r in text[1:]]
    (tmp_path / "c.csv").write_text("\n".join(rows) + "\n")
    assert main(["identify", "--data", "c.csv", "--u", "v1,v2", "--y", "y1,y2", "--model", "ss(n=4)"]) == 2
    assert "input 'v2' is constant" in capsys.readouterr().err


def test_bench_identification_reports_siso_and_mimo_side_by_side(capsys):
    assert main(["bench", "identification", "--repeats", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("siso_oe_pem", "mimo_n4sid", "mimo_pem_ss", "mimo_arx_least_squares"):
        assert res["seconds_median"][key] > 0
    assert "mimo_pem_ss_over_mimo_n4sid" in res["ratios"]
