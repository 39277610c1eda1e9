"""Measured data in: IOData and load_data, each format and each mistake a user makes."""

import numpy as np
import pytest
from scipy.io import savemat

import idmpc
from idmpc.errors import DimensionError, InputError, UnsupportedError
from idmpc.identification.data import IOData, load_data


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return path


def test_csv_with_time_and_units(tmp_path):
    t = 0.5 + 0.02 * np.arange(50)
    u, y = np.sin(t), np.cos(t)
    d = load_data(_csv(tmp_path / "d.csv", ["time [s]", "voltage [V]", "angle (rad)"], zip(t, u, y, strict=True)),
                  u="voltage", y="angle")
    assert d.Ts == pytest.approx(0.02, rel=1e-12) and d.t0 == 0.5
    assert (d.input_name, d.input_unit, d.output_name, d.output_unit) == ("voltage", "V", "angle", "rad")
    np.testing.assert_array_equal(d.u, u)
    np.testing.assert_allclose(d.time, t, rtol=1e-12)
    # default names u/y; a sample counter is not a time
    d2 = load_data(_csv(tmp_path / "e.csv", ["sample", "u", "y"], zip(range(50), u, y, strict=True)), Ts=0.1)
    assert d2.Ts == 0.1


def test_npz_mat_struct_and_dataframe(tmp_path):
    rng = np.random.default_rng(0)
    u, y = rng.standard_normal(40), rng.standard_normal(40)
    np.savez(tmp_path / "d.npz", u=u, y=y, Ts=0.05)
    savemat(tmp_path / "d.mat", {"u": u[:, None], "y": y[:, None], "Ts": 0.05})   # iddata exported
    savemat(tmp_path / "s.mat", {"exp": {"in": u[:, None], "out": y[:, None]}})
    for d in (load_data(tmp_path / "d.npz"), load_data(tmp_path / "d.mat"),
              load_data(tmp_path / "s.mat", u="exp.in", y="exp.out", Ts=0.05)):
        assert d.Ts == 0.05 and np.array_equal(d.u, u) and np.array_equal(d.y, y)
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame({"u": u, "y": y}, index=0.05 * np.arange(40))
    assert load_data(frame).Ts == pytest.approx(0.05)
    frame.index = pd.date_range("2026-01-01", periods=40, freq="50ms")
    assert load_data(frame).Ts == pytest.approx(0.05)


@pytest.mark.parametrize("case, message", [
    ("missing", "no variable 'volt' for the input; the file has 'time', 'u', 'y'"),
    ("nan", "variable 'y' has 1 missing or non-finite values (first at sample 7)"),
    ("gap", "not uniform: step 0.2 between samples 9 and 10"),
    ("ts", "Ts= says Ts = 0.5 s but the time column 'time' says 0.1 s"),
    ("text", "line 4, column 'u': 'abc' is not a number"),
    ("noheader", "first line must be a header"),
])
def test_csv_mistakes_name_the_file_and_the_variable(tmp_path, case, message):
    t = 0.1 * np.arange(20)
    if case == "gap":
        t[10:] += 0.1
    rows = [[ti, 1.0, 2.0] for ti in t]
    if case == "nan":
        rows[7][2] = float("nan")
    path = _csv(tmp_path / "d.csv", ["time", "u", "y"], rows)
    if case == "text":
        lines = path.read_text().splitlines()
        lines[3] = "0.3,abc,2.0"
        path.write_text("\n".join(lines))
    if case == "noheader":
        path.write_text("0,1,2\n1,1,2\n")
    kwargs = {"missing": {"u": "volt"}, "ts": {"Ts": 0.5}}.get(case, {})
    with pytest.raises(InputError) as info:
        load_data(path, **kwargs)
    assert message in str(info.value) and str(path) in str(info.value)


def test_a_missing_value_in_one_of_several_channels_is_named_by_its_column(tmp_path):
    """A record of several outputs (a rig's encoders): the message names the column with the
    bad value, not the record's field, for named and for numbered channels."""
    rows = [[0.1 * k, 1.0, 2.0, 3.0, 4.0] for k in range(20)]
    rows[11][3] = float("inf")
    path = _csv(tmp_path / "rig.csv", ["time", "u", "angle", "rate", "wheel"], rows)
    with pytest.raises(InputError, match=r"variable 'rate' has 1 missing or non-finite values "
                                         r"\(first at sample 11\)") as info:
        load_data(path, u="u", y=["angle", "rate", "wheel"])
    assert info.value.field == "output_name"
    y = np.ones((20, 3))
    y[4, 2] = np.nan
    with pytest.raises(InputError, match=r"variable 'y3' has 1 missing .* \(first at sample 4\)"):
        IOData(np.ones(20), y, Ts=0.1)


def test_unequal_lengths_and_unknown_formats(tmp_path):
    np.savez(tmp_path / "d.npz", u=np.ones(10), y=np.ones(9))
    with pytest.raises(DimensionError, match="input 'u' has 10 samples but output 'y' has 9"):
        load_data(tmp_path / "d.npz")
    (tmp_path / "d.txt").write_text("1 2")
    with pytest.raises(InputError, match="unknown data format '.txt'"):
        load_data(tmp_path / "d.txt")
    with pytest.raises(InputError, match="no such file"):
        load_data(tmp_path / "none.csv")
    two = IOData(np.ones((10, 2)), np.ones(10))      # two inputs: a MIMO record …
    assert (two.nu, two.ny, two.input_names) == (2, 1, ("u1", "u2"))
    with pytest.raises(UnsupportedError, match="2 inputs"):   # … that SISO routines refuse by name
        idmpc.least_squares(idmpc.fir([1.0, 0.5]), two)
    with pytest.raises(DimensionError, match="must be a vector .* or a matrix"):
        IOData(np.ones((10, 2, 2)), np.ones(10))


def test_merged_experiments_restart_the_predictor():
    """Least squares on merged data equals the stacked regression built by hand, per experiment."""
    rng = np.random.default_rng(3)
    true = idmpc.fir([0.8, -0.4, 0.2])
    parts = []
    for n in (120, 90):
        u = rng.standard_normal(n)
        parts.append(IOData(u, true.simulate(u, 0.1 * rng.standard_normal(n))))
    data = parts[0].merge(parts[1])
    assert data.n_experiments == 2 and data.starts == (0, 120)
    est = idmpc.identify(idmpc.fir(np.zeros(3)), data)
    rows, rhs = [], []
    for p in parts:  # regressors u(t−1), u(t−2), u(t−3) with u = 0 before each experiment starts
        up = np.concatenate([np.zeros(3), p.u])
        rows.append(np.column_stack([up[3 - k: 3 - k + len(p)] for k in (1, 2, 3)]))
        rhs.append(p.y)
    theta = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    np.testing.assert_allclose(est.theta, theta, rtol=1e-10)
    assert est.n_samples == 210
    # concatenating the records instead would invent a transient at the junction
    joined = IOData(data.u, data.y)
    assert not np.allclose(idmpc.identify(idmpc.fir(np.zeros(3)), joined).theta, theta, rtol=1e-10)


def test_slicing_and_detrend():
    u, y = np.arange(100.0), 2.0 + np.arange(100.0)
    d = IOData(u, y, Ts=0.1).merge(IOData(u, y, Ts=0.1))
    part = d[50:150]
    assert part.starts == (0, 50) and part.t0 == pytest.approx(5.0) and len(part) == 100
    flat = IOData(u, y).detrend()
    assert abs(flat.u.mean()) < 1e-12 and flat.offsets == (49.5, 51.5)
    assert np.max(np.abs(IOData(u, y).detrend("linear").y)) < 1e-9
    with pytest.raises(InputError, match="cannot merge data sampled at Ts = 0.2"):
        d.merge(IOData(u, y, Ts=0.2))
    with pytest.raises(InputError, match="step 1"):
        d[::2]
