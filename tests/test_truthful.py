"""Every printed summary and result field states what it measured: labels beside their own
numbers, provenance of the settings that ran only, a realized experiment that spends no more
than designed, softened hard bounds said, and no page saying a built feature is missing."""

import re
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import idmpc
from idmpc.cli.design_cmd import power_summary
from idmpc.design.segments import realize_segments, stretch
from idmpc.errors import SofteningWarning
from idmpc.plants import get_plant
from idmpc.scenario.kinds import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _number_after(text: str, label: str) -> float:
    m = re.search(re.escape(label) + r" ([0-9.e+-]+)", text)
    assert m, (label, text)
    return float(m.group(1))


def test_closed_loop_summary_names_each_power():
    d = SimpleNamespace(closed_loop=True, reference_power=0.038, input_power=0.051, objective="input_power",
                        white_noise_power=0.035, white_objective_value=0.083, power_ratio=0.083 / 0.051)
    text = power_summary(d)
    assert _number_after(text, "reference power") == pytest.approx(0.038, rel=1e-3)
    assert _number_after(text, ", input power") == pytest.approx(0.051, rel=1e-3)
    white = text.split("white reference of the same guarantee:")[1]
    assert _number_after(white, "reference power") == pytest.approx(0.035, rel=1e-3)
    assert _number_after(white, "input power") == pytest.approx(0.083, rel=1e-3)
    # the ratio is the objective's (input power), and is said to be
    assert "ratio of input power" in white and f"{0.083 / 0.051:.3g}" in white


def test_open_loop_summary_of_another_objective():
    d = SimpleNamespace(closed_loop=False, reference_power=None, input_power=0.2, objective="output_power",
                        white_noise_power=0.3, white_objective_value=0.9, power_ratio=1.5)
    text = power_summary(d)
    assert _number_after(text, "input power") == pytest.approx(0.2)
    white = text.split("guarantee:")[1]
    assert _number_after(white, "input power") == pytest.approx(0.3)
    assert _number_after(white, "output power") == pytest.approx(0.9)
    assert "ratio of output power" in white


@pytest.mark.parametrize("method, seeded", [("central", False), ("richardson", False), ("fit", True)])
def test_provenance_lists_only_settings_that_ran(method, seeded):
    s = load_scenario("fir-mpc-unconstrained", overrides={"hessian.method": method})
    used = s.to_dict(used_only=True)
    assert ("seed" in used["hessian"]) == seeded
    assert "seed" in s.to_dict()["hessian"]          # (the whole scenario keeps it)
    assert used["experiment"].keys() == s.to_dict()["experiment"].keys() - {"controller_num",
                                                                             "controller_den"}


def _family(L, m=1, seed=0):
    rng = np.random.default_rng(seed)
    segs = [SimpleNamespace(values=np.sign(rng.standard_normal((L, m))) * (k + 1)) for k in range(4)]
    return SimpleNamespace(segments=segs)


@pytest.mark.parametrize("weights", [[0.197 / 400, 0.5, 0.3, 0.1], [0.004, 0.0312, 0.6, 0.2],
                                     [0.25, 0.25, 0.25, 0.25], [1e-5, 0.0, 0.9, 0.09]])
def test_a_realized_segment_never_spends_more_than_designed(weights):
    """Candidates of constant power a_k² per sample: segment k's designed energy is w_k N a_k²;
    the realized one is at most that, and equal where its length was rounded up or stretched."""
    N, L = 400, 20
    fam = _family(L)
    w = np.asarray(weights)
    n, scale = stretch(fam, w, N)
    u = realize_segments(fam, n, N, scale)
    t = 0
    for k, seg in enumerate(fam.segments):
        if n[k] == 0:
            continue
        energy = float(np.sum(u[t:t + n[k]] ** 2))
        designed = (w[k] if w[k] > 1e-6 else 0.0) * N * float(np.mean(seg.values ** 2))
        assert energy <= designed * (1 + 1e-12) + 1e-12, (k, energy, designed)
        if n[k] >= w[k] * N:
            assert energy == pytest.approx(designed, rel=1e-12)
        t += n[k]


def test_softened_hard_bounds_are_counted_and_said():
    plant = get_plant("reaction_wheel_pendulum")
    s = idmpc.NMPCSettings(Ts=0.02, horizon=20, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                           target=[np.pi, 0, 0, 0], wrap=(0,), state_bound_penalty="hard",
                           x_bounds=([-np.inf, -0.5, -np.inf, -np.inf], [np.inf, 0.5, np.inf, np.inf]))
    ctrl = idmpc.make_controller(plant, s, "osqp")
    x0 = [np.pi - 0.1, 5.0, 0.0, 0.0]                 # the pendulum's speed far beyond its bound
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = idmpc.simulate_mpc(plant, ctrl, x0, 40, keep_records=True)
    n_soft = sum(r.softened for r in run.records)
    assert run.softened == n_soft > 0
    msgs = [str(w.message) for w in caught if issubclass(w.category, SofteningWarning)]
    assert len(msgs) == 1 and f"at {n_soft} of 40 samples" in msgs[0]
    worst = float(np.max(np.abs(run.x[:, 1])) - 0.5)
    assert f"by {worst:.3g}" in msgs[0]


PHRASES = ("not built yet", "is not built", "not yet built", "work in progress", "coming soon",
           "not implemented yet", "todo:")


def test_no_page_says_a_built_feature_is_missing():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    found = [(p.name, ph) for p in pages for ph in PHRASES if ph in p.read_text().lower()]
    assert not found, found


@pytest.mark.parametrize("c", [[1.0, -0.5 - 1e-9], [1.0, -0.3, -0.2 - 3e-10, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1]])
def test_a_spectrum_positive_only_to_tolerance_is_certified_and_said(c):
    from idmpc.design.certify import certify_positive
    from idmpc.design.families import MovingAverage
    from idmpc.signals.realize import spectral_factor

    c = np.asarray(c)
    w = np.linspace(0.0, np.pi, 2_000_001)            # an independent, dense look at Φ
    k = np.arange(1, c.size)

    def phi(cc):
        return cc[0] + 2.0 * (np.cos(np.outer(w, k)) @ cc[1:])

    low = phi(c).min()
    notes = []
    fixed = certify_positive(MovingAverage(c.size), c, notes)
    if low < -1e-13:
        assert len(notes) == 1 and "raised" in notes[0]
        assert fixed[0] - c[0] == pytest.approx(-low, rel=1e-6)     # lifted by its minimum, no more
    assert phi(fixed).min() >= -1e-15
    assert np.array_equal(fixed[1:], c[1:])
    h = spectral_factor(fixed)                                       # a spectrum: it realizes
    assert np.allclose([h[: h.size - j] @ h[j:] for j in range(h.size)], fixed, atol=1e-8)
