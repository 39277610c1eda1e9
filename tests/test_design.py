"""Input design against closed-form optima (theory §9) and independent formulations."""

import cvxpy as cp
import numpy as np
import pytest
from scipy.stats import chi2

import idmpc
from idmpc.control import LinearFeedback
from idmpc.design import (
    AmplitudeBound,
    ApplicationEllipsoid,
    ApplicationScenarios,
    ExcitationFloor,
    Experiment,
    FrequencyVariance,
    InfeasibleDesignError,
    MovingAverage,
    Multisine,
    PartialCorrelation,
    PowerBound,
    SpectrumBound,
    best_accuracy,
    design_input,
    shortest_experiment,
)
from idmpc.identification import information_matrix
from idmpc.signals import sample_correlation

B0 = np.array([0.5, 0.3, 0.2])
FIR = idmpc.fir(B0)
EXP = Experiment(500, 0.1)
GAMMA, ALPHA = 100.0, 0.95


def kappa(dof_count):
    """γ λ₀ χ²_α(k) / (2N): the factor of the application constraint."""
    return GAMMA * EXP.lambda0 * chi2.ppf(ALPHA, dof_count) / (2 * EXP.N)


FAMILIES = {
    "partial_correlation": PartialCorrelation(3),
    "moving_average": MovingAverage(40),
    "multisine": Multisine.grid(64),
}


@pytest.mark.parametrize("fam", FAMILIES)
def test_static_gain_requirement_gives_dc_input_and_white_needs_nb_times_more(fam):
    c = 0.7
    res = design_input(FIR, EXP, FAMILIES[fam], [ApplicationEllipsoid(c * np.ones((3, 3)), GAMMA, ALPHA)])
    exact = kappa(3) * c  # a DC level P gives I = P 11ᵀ ⪰ κ c 11ᵀ  ⇔  P ≥ κc
    assert res.white_noise_power == pytest.approx(3 * exact, rel=1e-6)  # P I ⪰ κc11ᵀ ⇔ P ≥ 3κc
    if fam == "moving_average":
        # an MA spectrum can only approach a DC line: a gap of order 1/M
        assert exact <= res.input_power <= exact * (1 + 3.0 / 40)
    else:
        assert res.input_power == pytest.approx(exact, rel=1e-6)
        np.testing.assert_allclose(res.correlations[:3], exact, rtol=1e-5)  # R(k) = R(0): DC
    assert res.active == ["application_ellipsoid"]


@pytest.mark.parametrize("fam", FAMILIES)
def test_identity_requirement_is_met_best_by_white_noise(fam):
    v = 0.4
    res = design_input(FIR, EXP, FAMILIES[fam], [ApplicationEllipsoid(v * np.eye(3), GAMMA, ALPHA)])
    assert res.input_power == pytest.approx(kappa(3) * v, rel=1e-6)
    assert res.power_ratio == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(res.correlations[1:3], 0.0, atol=1e-6 * res.input_power)


@pytest.mark.parametrize("fam", FAMILIES)
@pytest.mark.parametrize("dof", ["full", "rank"])
def test_last_coefficient_requirement_closed_form(fam, dof):
    """V'' = diag(0, 0, v): Toeplitz(c) ⪰ κ v e₃e₃ᵀ ⇔ (prediction error variance of
    u(t−3) from u(t−1), u(t−2)) ≥ κ v, and that variance is at most R(0), reached by
    white noise: P* = κ v with κ from χ²_α(3) (full) or χ²_α(1) (rank)."""
    v = 0.9
    H = np.diag([0.0, 0.0, v])
    res = design_input(FIR, EXP, FAMILIES[fam], [ApplicationEllipsoid(H, GAMMA, ALPHA, dof=dof)])
    k = 3 if dof == "full" else 1
    assert res.input_power == pytest.approx(kappa(k) * v, rel=1e-6)
    if dof == "rank":
        full = design_input(FIR, EXP, FAMILIES[fam], [ApplicationEllipsoid(H, GAMMA, ALPHA)])
        assert res.input_power / full.input_power == pytest.approx(
            chi2.ppf(ALPHA, 1) / chi2.ppf(ALPHA, 3), rel=1e-6)


@pytest.mark.parametrize("fam", ["moving_average", "multisine"])
def test_arx_output_power_lower_bound_is_met_by_a_dc_input(fam):
    """min P_u s.t. P_y = (1/2π)∫|G₀|²Φ_u + λ₀/(1 − a²) ≥ ȳ: all power where |G₀| peaks (ω = 0)."""
    a, b = -0.7, np.array([1.0, 0.5])
    model = idmpc.arx([a], b)
    lam, ybar = 0.1, 2.0
    noise = lam / (1 - a**2)
    g_dc = b.sum() / (1 + a)
    exact = (ybar - noise) / g_dc**2
    res = design_input(model, Experiment(500, lam), FAMILIES[fam], [PowerBound("output", lower=ybar)])
    assert res.output_power == pytest.approx(ybar, rel=1e-6)
    if fam == "multisine":
        assert res.input_power == pytest.approx(exact, rel=1e-6)
        assert res.parameters[0] == pytest.approx(exact, rel=1e-5)  # the DC line
    else:
        assert exact <= res.input_power <= exact * 1.1


def test_partial_correlation_and_high_order_ma_agree():
    H = np.array([[1.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    pc = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)])
    ma = design_input(FIR, EXP, MovingAverage(60), [ApplicationEllipsoid(H, GAMMA)])
    # PC is the exact optimum over all spectra; the MA family is a subset, close for large M
    assert pc.input_power <= ma.input_power * (1 + 1e-7)
    assert ma.input_power <= pc.input_power * 1.05


def test_dense_multisine_is_not_above_ma_by_more_than_quadrature_error():
    model = idmpc.arx([-0.7], [1.0, 0.5])
    H = np.array([[2.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    ma = design_input(model, EXP, MovingAverage(30), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    ms = design_input(model, EXP, Multisine.grid(1024), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    assert ms.family == "multisine" and ms.order >= 512
    # lines can reproduce the MA optimum's integrals up to the quadrature error of the grid
    assert ms.input_power <= ma.input_power * (1 + 1e-4)


def test_design_matches_an_independent_cvxpy_formulation():
    """The MA family against a direct cvxpy model with the KYP-free trace form written anew."""
    model = idmpc.output_error([1.0, 0.5], [-0.7])
    H = np.array([[1.0, 0.2, 0.1], [0.2, 0.5, 0.1], [0.1, 0.1, 0.3]])
    M = 12
    res = design_input(model, EXP, MovingAverage(M), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    basis = idmpc.information_basis(model, EXP.lambda0, M)
    R = kappa(3) * H
    Q = cp.Variable((M, M), PSD=True)
    c = cp.hstack([cp.sum(cp.diag(Q, k)) for k in range(M)])
    info = basis.noise + sum(c[k] * basis.terms[k] for k in range(M))
    prob = cp.Problem(cp.Minimize(c[0]), [0.5 * (info + info.T) >> R])
    prob.solve(solver=cp.CLARABEL)
    assert res.input_power == pytest.approx(prob.value, rel=1e-5)
    assert res.spectrum.min_density() >= -1e-8 * res.input_power


def test_realized_signals_match_the_design():
    H = np.array([[1.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    n = 200_000
    for fam in (MovingAverage(8), PartialCorrelation(3)):
        res = design_input(FIR, EXP, fam, [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
        sig = res.realize(n, seed=3)
        assert abs(sig.sample_power / res.input_power - 1) < 0.01
        r = sample_correlation(sig.values, 2)
        target = res.correlations[:3]
        sd = res.input_power * np.sqrt(2.0 * (1 + 2 * np.sum((target[1:] / target[0]) ** 2)) / n)
        assert np.all(np.abs(r - target) < 3 * sd), (fam, r, target, sd)
    ms = design_input(FIR, EXP, Multisine.grid(128), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    sig = ms.realize(128 * 4, period=128)
    assert sig.sample_power == pytest.approx(ms.input_power, rel=1e-9)


def test_infeasible_design_names_the_constraint():
    H = 0.5 * np.eye(3)
    need = kappa(3) * 0.5
    with pytest.raises(InfeasibleDesignError, match="application_ellipsoid and input_power conflict"):
        design_input(FIR, EXP, MovingAverage(5), [ApplicationEllipsoid(H, GAMMA), PowerBound("input", upper=0.5 * need)])


def test_excitation_floor_makes_a_singular_design_regular():
    H = 0.7 * np.ones((3, 3))
    free = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    assert np.linalg.eigvalsh(free.information)[0] < 1e-8 * free.input_power
    eps = 1e-3
    floored = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA), ExcitationFloor(eps)],
                           white_reference=False)
    assert np.linalg.eigvalsh(floored.information)[0] >= eps * (1 - 1e-6)
    assert floored.input_power > free.input_power


def test_frequency_variance_constraint_holds_at_the_solution():
    model = idmpc.output_error([1.0, 0.5], [-0.7])
    w = np.linspace(0.05, np.pi, 25)
    bound = 1e-3
    res = design_input(model, EXP, MovingAverage(15), [FrequencyVariance(w, bound)], white_reference=False)
    dG, _ = model.sensitivity(w)
    Iinv = np.linalg.inv(res.information)
    var = EXP.lambda0 / EXP.N * np.real(np.einsum("wi,ij,wj->w", dG.conj(), Iinv, dG))
    assert np.max(var) <= bound * (1 + 1e-5)
    assert np.max(var) >= bound * (1 - 1e-3)  # active somewhere (least power)


def test_scenarios_approach_the_ellipsoid_design_from_below():
    H = np.array([[1.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    rng = np.random.default_rng(0)
    D = rng.standard_normal((400, 3)) * 0.05
    vals = 0.5 * np.einsum("ki,ij,kj->k", D, H, D)  # a quadratic V_app at the sampled points
    ell = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    scen = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationScenarios(D, vals, GAMMA)], white_reference=False)
    # scenarios check finitely many directions of the same matrix inequality
    assert scen.input_power <= ell.input_power * (1 + 1e-6)
    assert scen.input_power >= 0.9 * ell.input_power


def test_spectrum_and_amplitude_bounds():
    H = np.array([[1.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    grid = Multisine.grid(64)
    free = design_input(FIR, EXP, grid, [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    cap = 0.6 * free.parameters.max()
    capped = design_input(FIR, EXP, grid, [ApplicationEllipsoid(H, GAMMA), SpectrumBound(None, cap)],
                          white_reference=False)
    assert capped.parameters.max() <= cap * (1 + 1e-6) and capped.input_power >= free.input_power * (1 - 1e-7)
    # least power: the amplitude bound is a check on the realized multisine
    peak_free = np.max(np.abs(free.realize(64, period=64).values))
    res = design_input(FIR, EXP, grid, [ApplicationEllipsoid(H, GAMMA), AmplitudeBound(1.1 * peak_free)],
                       white_reference=False)
    assert np.max(np.abs(res.realize(64 * 3, period=64).values)) <= 1.1 * peak_free
    # most information under an amplitude bound: the power budget follows the realized crest factor
    d_opt = design_input(FIR, EXP, grid, [AmplitudeBound(1.0)], objective="D", white_reference=False)
    sig = d_opt.realize(64 * 3, period=64)
    assert np.max(np.abs(sig.values)) <= 1.0 + 1e-9
    assert d_opt.input_power >= 0.5  # a multisine with crest factor ≤ √2 … ~1.4 uses most of it
    with pytest.raises(InfeasibleDesignError, match="amplitude"):
        design_input(FIR, EXP, grid, [ApplicationEllipsoid(H, GAMMA), AmplitudeBound(0.9 * np.sqrt(free.input_power))],
                     white_reference=False)


def test_duals_shortest_experiment_and_best_accuracy():
    H = np.array([[1.0, 0.3, -0.2], [0.3, 0.8, 0.1], [-0.2, 0.1, 0.5]])
    base = design_input(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)], white_reference=False)
    # for FIR under the ellipsoid constraint alone, power ∝ γ/N exactly
    N_star, _ = shortest_experiment(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)],
                                    power=base.input_power / 2)
    assert N_star == int(np.ceil(2 * EXP.N - 1e-9)) or abs(N_star - 2 * EXP.N) <= 1
    g = best_accuracy(FIR, EXP, PartialCorrelation(3), [ApplicationEllipsoid(H, GAMMA)],
                      power=2 * base.input_power)
    assert g == pytest.approx(2 * GAMMA, rel=1e-5)


@pytest.mark.parametrize("criterion", ["A", "E", "D"])
def test_classical_criteria_with_a_power_budget(criterion):
    res = design_input(FIR, EXP, PartialCorrelation(3), [], objective=criterion, power_budget=1.0,
                       white_reference=False)
    assert res.input_power == pytest.approx(1.0, rel=1e-6)
    # for an FIR model every classical criterion is optimized by white noise
    np.testing.assert_allclose(res.correlations[1:3], 0.0, atol=1e-5)


def test_classical_criteria_need_a_budget():
    with pytest.raises(ValueError, match="needs a power budget"):
        design_input(FIR, EXP, MovingAverage(4), [], objective="D")


def test_closed_loop_information_matches_simulated_data():
    model = idmpc.arx([-0.7], [1.0, 0.5])
    K = LinearFeedback([0.4])
    lam, N = 0.1, 200_000
    rng = np.random.default_rng(7)
    r = rng.standard_normal(N)
    e = np.sqrt(lam) * rng.standard_normal(N)
    # u = r − K y,  A y = B u + e  →  simulate the loop exactly as one recursion
    y, u = np.zeros(N), np.zeros(N)
    for t in range(N):
        y[t] = 0.7 * (y[t - 1] if t else 0) + (u[t - 1] if t else 0) + 0.5 * (u[t - 2] if t > 1 else 0) + e[t]
        u[t] = r[t] - 0.4 * y[t]
    _, J = model.residual_jacobian(y, u)
    J = -J[100:]
    J = J[: (J.shape[0] // 20) * 20]
    I = information_matrix(model, idmpc.white_spectrum(1.0), lam, controller=K)
    prods = (J[:, :, None] * J[:, None, :]).reshape(20, -1, 3, 3).mean(axis=1)
    se = prods.std(axis=0, ddof=1) / np.sqrt(20)
    assert np.max(np.abs(prods.mean(axis=0) - I) / se) < 4.5


def test_closed_loop_design_reports_reference_power():
    model = idmpc.arx([-0.7], [1.0, 0.5])
    H = np.array([[1.0, 0.2, 0.1], [0.2, 0.5, 0.1], [0.1, 0.1, 0.3]])
    res = design_input(model, Experiment(500, 0.1, controller=LinearFeedback([0.4])), MovingAverage(10),
                       [ApplicationEllipsoid(H, GAMMA)])
    assert res.closed_loop and res.reference_power == pytest.approx(res.parameters[0])
    assert res.input_power > 0 and res.power_ratio >= 1 - 1e-6


def test_bad_design_inputs():
    with pytest.raises(ValueError, match="positive semidefinite"):
        ApplicationEllipsoid(np.diag([1.0, -1.0, 0.5]), GAMMA)
    with pytest.raises(ValueError, match="gamma must be > 0"):
        ApplicationEllipsoid(np.eye(3), 0.0)
    with pytest.raises(ValueError, match=r"alpha must lie in \(0, 1\)"):
        ApplicationEllipsoid(np.eye(3), GAMMA, alpha=1.0)
    with pytest.raises(ValueError, match="exact only for FIR"):
        design_input(idmpc.arx([-0.5], [1.0]), EXP, PartialCorrelation(3), [ApplicationEllipsoid(np.eye(2), GAMMA)])


@pytest.mark.parametrize("build", [
    lambda w: idmpc.design.FrequencyVariance(w, 1.0),
    lambda w: idmpc.design.SpectrumBound(w, 1.0),
    lambda w: idmpc.design.Multisine(w),
    lambda w: idmpc.LineSpectrum(w, np.ones(len(w))),
])
def test_every_frequency_grid_is_checked_in_one_place(build):
    """A frequency above π or below 0, or given twice, is refused by every class that takes a
    grid (built from Python, not only from a scenario), naming the first bad entry; π plus
    rounding is π."""
    with pytest.raises(idmpc.InputError, match=r"frequencies\[1\] must lie in \[0, π\] rad/sample, got 4"):
        build(np.array([0.1, 4.0]))
    with pytest.raises(idmpc.InputError, match=r"frequencies\[0\]"):
        build(np.array([-0.1, 1.0]))
    with pytest.raises(idmpc.InputError, match="distinct"):
        build(np.array([0.5, 0.5]))
    assert np.max(build(np.array([0.5, np.pi + 1e-13])).frequencies) == np.pi


@pytest.mark.parametrize("build, field", [
    (lambda: idmpc.design.PowerBound("input", None, -1.0), "upper"),
    (lambda: idmpc.design.PowerBound("input", -0.5, 1.0), "lower"),
    (lambda: idmpc.design.PowerBound("input", 2.0, 1.0), "lower"),
    (lambda: idmpc.design.PowerBound("noise", None, 1.0), "signal"),
    (lambda: idmpc.design.SpectrumBound(None, float("nan")), "upper"),
    (lambda: idmpc.design.SpectrumBound(np.array([0.5, 1.0]), np.array([1.0, -1.0])), "upper"),
    (lambda: idmpc.design.FrequencyVariance(np.array([0.5]), 0.0), "bound"),
])
def test_constraint_bounds_built_from_python_are_checked_by_name(build, field):
    """A negative, NaN or crossed bound is an input error naming its field where the class is
    built (before, it reached the SDP, where a negative upper power cannot be met)."""
    with pytest.raises(idmpc.InputError) as info:
        build()
    assert info.value.field == field
