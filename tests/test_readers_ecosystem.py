"""What the ecosystem writes is read, or refused by name: python-control timebases, CSV
headers with units and time units, .mat structs with their fields, channel lists, pandas
time indexes."""

import numpy as np
import pytest

import idmpc
from idmpc.errors import InputError, UnsupportedError

control = pytest.importorskip("control")

N = 40
RNG = np.random.default_rng(7)
U, Y = RNG.standard_normal(N), RNG.standard_normal(N)


@pytest.mark.parametrize("dt, Ts, expected", [(None, None, None), (True, None, None), (None, 0.2, 0.2),
                                              (True, 0.2, 0.2), (0.1, None, 0.1), (0.1, 0.1, 0.1)])
def test_control_timebases(dt, Ts, expected):
    m = idmpc.from_control(control.tf([0.45, -0.27], [1, -1.3, 0.6], dt), Ts=Ts)
    assert m.Ts == expected
    np.testing.assert_allclose(m.theta, [0.45, -0.27, -1.3, 0.6])


def test_control_state_space_unspecified_timebase():
    m = idmpc.from_control(control.ss([[0.5]], [[1.0]], [[2.0]], [[0.0]], None))
    # G = 2 / (z − 0.5) = 2 q⁻¹ / (1 − 0.5 q⁻¹)
    np.testing.assert_allclose(m.theta, [2.0, -0.5], atol=1e-12)


def test_control_timebase_contradicting_ts_is_named():
    with pytest.raises(InputError, match="dt = 0.1 s, not Ts = 0.2"):
        idmpc.from_control(control.tf([1.0], [1, -0.5], 0.1), Ts=0.2)


def _csv(path, header, t):
    with open(path, "w") as fh:
        fh.write(header + "\n")
        for row in zip(t, U, Y, strict=True):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


@pytest.mark.parametrize("header, scale, Ts", [
    ("time (s)", 1.0, 0.1), ("t (s)", 1.0, 0.1), ("time [s]", 1.0, 0.1), ("t", 1.0, 0.1),
    ("time [ms]", 1e3, 0.1), ("Time (ms)", 1e3, 0.1), ("clock [min]", 1 / 60, 0.1),
    ("timestamp", 1.0, 0.1), ("t [us]", 1e6, 0.1)])
def test_csv_time_headers_and_units(tmp_path, header, scale, Ts):
    t = scale * Ts * np.arange(N)
    d = idmpc.load_data(_csv(tmp_path / "d.csv", f"{header},u,y", t))
    assert d.Ts == pytest.approx(Ts, rel=1e-12)
    np.testing.assert_array_equal(d.u, U)


@pytest.mark.parametrize("header", ["time (s)", "t (s)", "time [ms]", "clock [min]", "timestamp", "t"])
def test_a_dropped_sample_is_found_whatever_the_time_header(tmp_path, header):
    t = np.delete(np.arange(N + 1), 17) * 0.1    # sample 17 missing
    with pytest.raises(InputError, match="not uniform"):
        idmpc.load_data(_csv(tmp_path / "d.csv", f"{header},u,y", t))


def test_unknown_time_unit_is_named(tmp_path):
    with pytest.raises(InputError, match="furlong.*not a time unit"):
        idmpc.load_data(_csv(tmp_path / "d.csv", "time [furlong],u,y", np.arange(N)))


def test_a_time_column_contradicting_ts_is_refused(tmp_path):
    path = _csv(tmp_path / "d.csv", "time [ms],u,y", 10.0 * np.arange(N))
    assert idmpc.load_data(path, Ts=0.01).Ts == pytest.approx(0.01)
    with pytest.raises(InputError, match="must agree"):
        idmpc.load_data(path, Ts=10.0)


def test_mat_struct_fields(tmp_path):
    sio = pytest.importorskip("scipy.io")
    path = tmp_path / "d.mat"
    sio.savemat(path, {"data": {"u": U, "y": Y, "Ts": 0.05, "InputName": "voltage", "InputUnit": "V",
                                "OutputName": "speed", "OutputUnit": "rad/s"}})
    d = idmpc.load_data(path)
    assert d.Ts == 0.05
    assert (d.input_name, d.input_unit, d.output_name, d.output_unit) == ("voltage", "V", "speed", "rad/s")
    np.testing.assert_array_equal(d.y, Y)


def test_mat_struct_bad_ts_is_named(tmp_path):
    sio = pytest.importorskip("scipy.io")
    path = tmp_path / "d.mat"
    sio.savemat(path, {"data": {"u": U, "y": Y, "Ts": -1.0}})
    with pytest.raises(InputError, match=r"data\.Ts"):
        idmpc.load_data(path)


@pytest.mark.parametrize("u", [["u1"], "u1", ("u1",)])
def test_channels_as_list_or_string(tmp_path, u):
    path = _csv(tmp_path / "d.csv", "t,u1,y", np.arange(N) * 0.1)
    d = idmpc.load_data(path, u=u)
    assert d.input_name == "u1"


@pytest.mark.parametrize("u", [["u1", "u2"], "u1,u2"])
def test_several_channels_load_and_siso_routines_refuse_them(tmp_path, u):
    path = tmp_path / "d.csv"
    path.write_text("t,u1,u2,y\n" + "".join(f"{0.1 * k:.1f},{U[k]},{-U[k]},{Y[k]}\n" for k in range(N)))
    d = idmpc.load_data(path, u=u)
    assert d.input_names == ("u1", "u2") and d.U.shape == (N, 2)
    np.testing.assert_array_equal(d.U[:, 1], -U)
    with pytest.raises(InputError, match="no variable 'u3'"):
        idmpc.load_data(path, u=["u1", "u3"])
    with pytest.raises(UnsupportedError, match="2 inputs"):
        idmpc.pem(idmpc.fir([1.0]), d)


def test_channel_of_a_wrong_type_is_named(tmp_path):
    path = _csv(tmp_path / "d.csv", "t,u,y", np.arange(N) * 0.1)
    with pytest.raises(InputError, match="u must name a column"):
        idmpc.load_data(path, u=3)


def test_pandas_time_indexes():
    pd = pytest.importorskip("pandas")
    cases = [(pd.timedelta_range(0, periods=N, freq="10ms"), 0.01),
             (pd.date_range("2020-01-01", periods=N, freq="1s", tz="UTC"), 1.0),
             (pd.date_range("2020-01-01", periods=N, freq="1min"), 60.0),
             (pd.Index(np.arange(N) * 5.0, name="time [ms]"), 0.005),
             (pd.Index(np.arange(N), name="sample"), 1.0)]
    for index, Ts in cases:
        d = idmpc.load_data(pd.DataFrame({"u": U, "y": Y}, index=index))
        assert d.Ts == pytest.approx(Ts, rel=1e-12), index


def test_pandas_index_with_a_gap_is_refused():
    pd = pytest.importorskip("pandas")
    index = pd.date_range("2020-01-01", periods=N + 1, freq="1s").delete(9)
    with pytest.raises(InputError, match="not uniform"):
        idmpc.load_data(pd.DataFrame({"u": U, "y": Y}, index=index))
