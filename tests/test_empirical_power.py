"""The least white-noise power that meets α, against its closed form."""

import itertools

import numpy as np
import pytest
from scipy.stats import chi2

import idmpc
from idmpc.validation.power import least_power_for_alpha


@pytest.mark.slow
def test_least_white_power_matches_the_chi_square_answer():
    """FIR model, white input of power P, quadratic application set ½δᵀ(hI)δ ≤ 1/γ: with
    cov θ̂ = λ₀/(N P) I the fraction is P(χ²_d ≤ 2NP/(γ h λ₀)), so the least power meeting α
    is P* = γ h λ₀ χ²_{d,α} / (2N). The Monte Carlo interval, at z = 3 (99.7 % where the
    default 1.96 is 95 %), must hold it."""
    model = idmpc.fir([1.0, 0.5])
    lam, N, gamma, h, alpha = 0.5, 1000, 50.0, 2.0, 0.9
    p_star = gamma * h * lam * chi2.ppf(alpha, 2) / (2 * N)
    res = least_power_for_alpha(model, lam, N, alpha=alpha, gamma=gamma, hessian=h * np.eye(2),
                                runs=300, start=1.0, seed=7, z=3.0)
    assert res.lower <= p_star <= res.upper, (res.lower, p_star, res.upper)
    assert res.upper / res.lower < 2.0                       # an informative interval
    assert res.lower <= res.value <= res.upper
    # common random numbers: the fraction never drops as the power grows (up to one run)
    fr = [f for _, f in sorted(res.evaluations)]
    assert all(b >= a - 1.0 / res.runs for a, b in itertools.pairwise(fr))
    # the same seed, the same answer
    again = least_power_for_alpha(model, lam, N, alpha=alpha, gamma=gamma, hessian=h * np.eye(2),
                                  runs=300, start=1.0, seed=7, z=3.0)
    assert again.value == res.value
    prbs = least_power_for_alpha(model, lam, N, alpha=alpha, gamma=gamma, hessian=h * np.eye(2),
                                 runs=300, start=1.0, seed=7, kind="prbs", z=3.0)
    assert prbs.lower <= p_star <= prbs.upper        # PRBS is white too (up to 1/P correlations)


def test_a_design_reports_what_white_noise_needs(tmp_path):
    import json

    from idmpc.cli import main

    out = tmp_path / "d"
    assert main(["design", "fir-mpc-unconstrained", "--mc", "100", "--no-figures", "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    for kind in ("white", "prbs", "design"):
        e = res["validation"][f"{kind}_power_for_alpha"]
        assert e["lower"] <= e["value"] <= e["upper"] and e["runs"] == 100
    assert res["design"]["empirical_power_ratio"] == pytest.approx(
        res["validation"]["white_power_for_alpha"]["value"] / res["design"]["input_power"])
    # the calibrated design: the design's shape at the least power meeting α, against white's
    cal = res["validation"]["design_power_for_alpha"]["value"]
    assert res["design"]["calibrated_power"] == cal
    assert res["design"]["calibrated_power_ratio"] == pytest.approx(
        res["validation"]["white_power_for_alpha"]["value"] / cal)
    assert any("at equal evidence" in n for n in res["notes"])


def test_the_calibrated_design_matches_its_chi_square_mixture():
    """A fixed colored signal s scaled to power P, FIR model, quadratic set ½δᵀ(hI)δ ≤ 1/γ:
    θ̂ − θ₀ ~ N(0, λ₀ (ΦᵀΦ)⁻¹ / P) with Φ the unit-power signal's regressors, so the fraction
    is P(Σ wᵢ χ²₁ ≤ 2P/(γ h λ₀)), wᵢ the eigenvalues of (ΦᵀΦ)⁻¹. Its crossing of α, computed
    here from 10⁶ draws of the mixture, must lie in the Monte Carlo interval (z = 3)."""
    from scipy.signal import lfilter

    model = idmpc.fir([1.0, 0.5])
    lam, N, gamma, h, alpha = 0.5, 1000, 50.0, 2.0, 0.9
    rng = np.random.default_rng(3)
    s = lfilter([1.0], [1.0, -0.7], rng.standard_normal(N))
    s /= np.sqrt(np.mean(s**2))
    Phi = np.column_stack([np.r_[0.0, s[:-1]], np.r_[0.0, 0.0, s[:-2]]])     # u(t−1), u(t−2)
    w = np.linalg.eigvalsh(np.linalg.inv(Phi.T @ Phi))
    mix = np.sort((np.random.default_rng(11).chisquare(1, (10**6, 2)) * w).sum(axis=1))
    p_star = float(np.quantile(mix, alpha)) * gamma * h * lam / 2.0
    res = least_power_for_alpha(model, lam, N, alpha=alpha, gamma=gamma, hessian=h * np.eye(2),
                                runs=300, start=1.0, seed=7, z=3.0, kind="design", signal=3.0 * s)
    assert res.lower <= p_star <= res.upper, (res.lower, p_star, res.upper)
    assert res.upper / res.lower < 2.0
    with pytest.raises(idmpc.InputError, match="signal"):
        least_power_for_alpha(model, lam, N, alpha=alpha, gamma=gamma, hessian=np.eye(2), kind="design")
