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


def _fir_search(**kw):
    model = idmpc.fir([1.0, 0.5])
    args = dict(alpha=0.9, gamma=50.0, hessian=2.0 * np.eye(2), runs=60, start=1.0, seed=5)
    return model, least_power_for_alpha(model, 0.5, 400, **{**args, **kw})


def test_runs_not_repeated_where_their_outcome_follows_give_the_full_fractions():
    """FIR model in open loop, quadratic set: a run's estimation error at power P is its unit-
    power error / √P, so its outcome is monotone in P and the fraction the search infers at
    every power it tried equals the fraction of every run evaluated there (brute force)."""
    from idmpc.validation.power import _task

    model, res = _fir_search()
    task = _task(model, 0.5, 400, 50.0, None, 2.0 * np.eye(2), "white", None, 1, None)
    children = np.random.SeedSequence(5).spawn(60)
    powers = [p for p, _ in res.evaluations]
    full = task((children, powers)).mean(axis=0)
    assert [f for _, f in res.evaluations] == pytest.approx(full.tolist(), abs=0)
    # and the saving is real: most (run, power) pairs were inferred, not run
    assert res.experiments < 0.4 * 60 * len(powers), (res.experiments, len(powers))


def test_an_interrupted_search_resumes_with_the_same_answer(tmp_path):
    log = tmp_path / "search.jsonl"
    _, whole = _fir_search()
    seen = []

    def stop_after_three(line):
        seen.append(line)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _fir_search(checkpoint=log, progress=stop_after_three)
    _, resumed = _fir_search(checkpoint=log)
    assert (resumed.value, resumed.lower, resumed.upper) == (whole.value, whole.lower, whole.upper)
    assert resumed.evaluations == whole.evaluations
    assert 0 < resumed.experiments < whole.experiments      # the logged powers were not run again
    _, again = _fir_search(checkpoint=log)
    assert again.experiments == 0 and again.value == whole.value


def test_too_few_runs_to_show_alpha_is_refused_by_name():
    # every run passing gives 1 − 1.96/M at best: M = 19 cannot show α = 0.9 (needs 20)
    with pytest.raises(idmpc.InputError, match="at least 20 runs") as err:
        _fir_search(runs=19)
    assert err.value.field == "runs"
    _, res = _fir_search(runs=20)
    assert res.value is not None


def test_a_scenario_asking_too_few_search_runs_is_refused_before_any_work(tmp_path):
    from idmpc.cli import main

    # α = 0.95 needs ≥ 40 runs per power; the refusal names the field (exit 2)
    code = main(["design", "fir-p-stationary", "--set", "validation.power_runs=30", "--no-figures",
                 "--out", str(tmp_path / "a")])
    assert code == 2 and not (tmp_path / "a" / "result.json").exists()
    # a small --mc caps the searches' runs: they are skipped, and the notes say why
    import json

    assert main(["design", "fir-p-stationary", "--mc", "30", "--no-figures", "--out", str(tmp_path / "b")]) == 0
    res = json.loads((tmp_path / "b" / "result.json").read_text())
    assert "white_power_for_alpha" not in res["validation"]
    assert any("searches for the least powers meeting α were skipped" in n for n in res["notes"])
