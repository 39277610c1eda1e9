"""The least white-noise power that meets α, against its closed form."""

import itertools

import numpy as np
import pytest
from scipy.stats import chi2

import idmpc
from idmpc.validation.power import least_power_for_alpha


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
    for kind in ("white", "prbs"):
        e = res["validation"][f"{kind}_power_for_alpha"]
        assert e["lower"] <= e["value"] <= e["upper"] and e["runs"] == 100
    assert res["design"]["empirical_power_ratio"] == pytest.approx(
        res["validation"]["white_power_for_alpha"]["value"] / res["design"]["input_power"])
