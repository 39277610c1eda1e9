"""Excitation for several inputs: the cross-correlations each combination promises, exactly
(periodic signals over whole periods) or within sampling error (independent ones), and the
exported files read back channel by channel."""

import json

import numpy as np
import pytest

import idmpc
from idmpc.cli import main
from idmpc.errors import InputError
from idmpc.signals.multichannel import multichannel_signal


def circular(U, tau):
    """(1/P) Σ_t u_i(t) u_j(t − τ) over one period, circularly."""
    return U.T @ np.roll(U, tau, axis=0) / U.shape[0]


def test_zippered_multisine_has_no_cross_spectrum_and_exact_powers():
    s = multichannel_signal("multisine", 600, 3, power=0.7, band=(0.0, 0.5))
    U = s.values
    for tau in (0, 1, 7, 100):
        R = circular(U, tau)
        assert np.abs(R - np.diag(np.diag(R))).max() < 1e-12
    np.testing.assert_allclose(np.mean(U**2, axis=0), 0.7, rtol=1e-12)
    F = np.fft.rfft(U, axis=0)
    owners = (np.abs(F) > 1e-6 * np.abs(F).max()).sum(axis=1)
    assert owners.max() == 1          # every line belongs to one channel


def test_hadamard_prbs_channels_are_orthogonal_at_every_lag():
    s = multichannel_signal("prbs", 4 * 255, 3, combination="hadamard", power=2.0)
    assert s.info["blocks"] == 4 and s.period == 4 * 255
    U = s.values[: s.period]
    for tau in (0, 1, 5, 254, 300):
        R = circular(U, tau)
        assert np.abs(R - np.diag(np.diag(R))).max() < 1e-12, tau


def test_shifted_prbs_cross_correlation_is_the_sequence_shifted():
    s = multichannel_signal("prbs", 511, 2, combination="shifted", power=1.0)
    P, shift = s.period, s.info["shift"]
    U = s.values[:P]
    for tau in (0, 1, 50, shift - 1):
        assert circular(U, tau)[1, 0] == pytest.approx(-1.0 / P, abs=1e-12)
    assert circular(U, shift)[1, 0] == pytest.approx(1.0)      # u2(t) = u1(t − shift)


def test_independent_channels_are_uncorrelated_within_sampling_error():
    N = 4000
    for kind in ("white", "rbs"):
        s = multichannel_signal(kind, N, 3, seed=5)
        C = np.corrcoef(s.values.T)
        assert np.abs(C - np.eye(3)).max() < 4 / np.sqrt(N)
        again = multichannel_signal(kind, N, 3, seed=5)
        np.testing.assert_array_equal(s.values, again.values)


def test_exported_channels_read_back(tmp_path, capsys):
    for suffix in ("csv", "npz", "mat"):
        out = tmp_path / f"u.{suffix}"
        assert main(["signal", "prbs", "--length", "300", "--channels", "2", "--combine", "hadamard",
                     "--seed", "1", "--out", str(out), "--Ts", "0.5"]) == 0
        info = json.loads(capsys.readouterr().out)
        # 300 samples hold one whole period of 2 × 127: orthogonal there, and the JSON says so
        assert info["channels"] == 2 and info["whole_periods"] == 1
        assert info["largest_cross_correlation"] < 1e-12
        d = idmpc.load_data(out, u="u1,u2" if suffix == "csv" else "u", y="u1" if suffix == "csv" else "u")
        assert d.nu == 2 and d.Ts == pytest.approx(0.5)
        sig = multichannel_signal("prbs", 300, 2, combination="hadamard", seed=1)
        np.testing.assert_array_equal(d.U, sig.values)


@pytest.mark.parametrize("kind, options, message", [
    ("white", {"combination": "hadamard"}, "white channels combine as independent"),
    ("multisine", {"band": (0.0, 0.001)}, "fewer than the 3 channels"),
    ("prbs", {"combination": "hadamard", "hold": 50}, "too short"),
])
def test_impossible_combinations_are_named(kind, options, message):
    with pytest.raises(InputError, match=message):
        multichannel_signal(kind, 300, 3, **options)
