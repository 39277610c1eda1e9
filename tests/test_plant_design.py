"""Input design for a nonlinear plant under its own MPC (segment dictionary, realization, proof)."""

import dataclasses

import numpy as np
import pytest

from idmpc.design import ApplicationEllipsoid, Experiment
from idmpc.design.segment_dictionary import segment_dictionary
from idmpc.design.segment_reference import least_reference_power
from idmpc.design.segments import design_segments
from idmpc.identification.operating_point import lqr_feedback
from idmpc.identification.plant import PlantModel, plant_information
from idmpc.models import dc_motor
from idmpc.models.dcmotor import DCMotorParameters
from idmpc.plants import Plant, reaction_wheel_pendulum


def _dc_motor_plant():
    """The DC motor of the grey-box model written again as a Plant, from its equations
    (an independent transcription: φ̈₁, φ̈₂ as in the thesis's (3.38))."""
    p0 = DCMotorParameters()

    def f(x, u, p):
        P1 = p["J1"] + p["JR"] * p["fT"] ** 2
        P2 = p["fR"] * p["fT"] ** 2 + p["f1"] + p["fS"]
        P3 = p["fS"] + p["f2"]
        d1 = P2 + p["fT"] ** 2 * p["ka"] * p["kv"] / p["Ra"]
        a1 = (-p["kS"] * x[0] - d1 * x[1] + p["kS"] * x[2] + p["fS"] * x[3]
              + p["fT"] * p["ka"] / p["Ra"] * u[0]) / P1
        a2 = (p["kS"] * x[0] + p["fS"] * x[1] - p["kS"] * x[2] - P3 * x[3]) / p["J2"]
        return [x[1], a1, x[3], a2]

    return Plant("dc_motor", ("phi1", "omega1", "phi2", "omega2"), ("voltage",), f,
                 dataclasses.asdict(p0), ((-10.0,), (10.0,)))


def test_linear_plant_as_a_plant_gives_the_linear_engines_information():
    """Oracle: the DC motor as a Plant (RK4 forward sensitivities by CasADi) against the grey-box
    model's exact ZOH sensitivity system, same input, same θ: the information agrees to 1e-6."""
    free = ("kS", "fS", "J2", "ka")
    grey = dc_motor(Ts=0.05, free=free)
    u = np.random.default_rng(3).standard_normal(400)
    eps, J = grey.residual_jacobian(np.zeros(400), u)
    I_linear = J.T @ J / u.size
    model = PlantModel(_dc_motor_plant(), free, Ts=0.05, measured=("phi2",), substeps=40)
    I_plant = plant_information(model, u[:, None])
    assert np.allclose(model.simulate(u[:, None])[:, 0], -eps, rtol=0, atol=1e-9 * np.abs(eps).max())
    # relative to each entry's scale sqrt(I_ii I_jj): parameters of very different units
    dg = np.sqrt(np.outer(np.diag(I_linear), np.diag(I_linear)))
    assert np.max(np.abs(I_plant - I_linear) / dg) < 1e-6


@pytest.fixture(scope="module")
def pendulum():
    rwp = reaction_wheel_pendulum()
    xop = np.array([np.pi, 0, 0, 0])
    fb = lqr_feedback(rwp, 0.02, xop, state_weight=[10, 1, 1, 1], input_weight=[1])
    model = PlantModel(rwp, ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r"),
                       noise_std=(0.02, 0.02), x0=xop, feedback=fb)
    family = segment_dictionary(model, length=200, levels=(0.02, 0.1, 0.5), holds=(1, 10),
                                bands=((0.0, 0.1), (0.1, 1.0)), seed=1)
    # a requirement of the application's shape (V''_app of the balance task, relative units)
    th = model.theta
    Hrel = np.array([[2.4, -1.5, -0.4], [-1.5, 4.8, 0.9], [-0.4, 0.9, 0.25]])
    H = Hrel / np.outer(th, th)
    return model, family, H


def test_lqr_feedback_stabilizes_and_refuses_a_non_equilibrium(pendulum):
    model = pendulum[0]
    K, xop = model.feedback
    assert K.shape == (1, 4)
    # the upright pendulum, released 0.05 rad off under the feedback alone, returns upright
    off = dataclasses.replace(model, x0=tuple(xop + np.array([0.05, 0, 0, 0])), measured=("theta_p",), _cache={})
    y = off.simulate(np.zeros((500, 1)))[:, 0]
    assert abs(y[0] - np.pi - 0.05) < 1e-12 and abs(y[-1] - np.pi) < 1e-3 * 0.05
    with pytest.raises(ValueError, match="not an equilibrium"):
        lqr_feedback(model.plant, 0.02, [1.0, 0, 0, 0], state_weight=[1, 1, 1, 1], input_weight=[1])


def test_every_candidate_stays_within_the_input_bounds(pendulum):
    model, family, _ = pendulum
    lo, hi = model.plant.u_bounds
    assert family.size > 10
    for seg in family.segments:
        _, _, ua = model.simulate(np.vstack([seg.values, np.zeros((200, 1))]), jacobian=True)
        assert np.all(ua >= lo[0] - 1e-12) and np.all(ua <= hi[0] + 1e-12), seg.label
    assert any("dropped" in n for n in family.notes)   # the feedback's reaction exceeds 8 A at level 0.5


def test_segment_design_meets_the_requirement_when_realized_and_beats_each_candidate(pendulum):
    model, family, H = pendulum
    N, gamma = 1200, 3e3
    con = ApplicationEllipsoid(H, gamma, 0.95)
    d = design_segments(model, Experiment(N, 1.0), family, [con], reference=False)
    R = con.required(N, 1.0)
    assert d.requirement_factor < 1.5   # the additive model was nearly right
    # the realized experiment's information, computed here again from its samples
    I = plant_information(model, d.excitation)
    Lc = np.linalg.cholesky(R)
    w = np.linalg.eigvalsh(np.linalg.solve(Lc, np.linalg.solve(Lc, I).T))
    assert w.min() >= 1.0 - 1e-9
    # and never far above it: an excess of the realized information is scaled away
    assert w.min() <= 1.02 + 1e-9
    assert d.excitation.shape == (N, 1) and d.lengths.sum() <= N
    # optimality within the dictionary: no single candidate alone (its least fraction that meets
    # the additive requirement) is cheaper than the design's optimum
    best_single = np.inf
    for seg in family.segments:
        # least w with w I_k ⪰ R·(the factor the design was solved for)
        s = np.max(np.linalg.eigvals(np.linalg.solve(seg.information, R * d.requirement_factor)).real)
        if s <= 1:
            best_single = min(best_single, s * seg.input_power)
    assert d.additive_power <= best_single * (1 + 1e-6)
    # the reference: the least full-length PRBS meets the requirement exactly at its amplitude
    ref = least_reference_power(model, N, 1.0, R, kind="prbs", holds=(10,), seed=0)
    from idmpc.design.segment_reference import reference_signal

    u = ref["amplitude"] * reference_signal("prbs", N, 1, hold=10, seed=0)
    Iref = plant_information(model, u)
    s_ok = np.linalg.eigvalsh(Iref - R).min()
    s_short = np.linalg.eigvalsh(plant_information(model, u * (1 - 1e-3)) - R).min()
    assert s_ok >= -1e-9 * np.abs(R).max() and s_short < 0


def test_segment_design_reports_an_impossible_requirement(pendulum):
    model, family, H = pendulum
    from idmpc.design import InfeasibleDesignError

    with pytest.raises(InfeasibleDesignError, match="lengthen the experiment"):
        design_segments(model, Experiment(300, 1.0), family, [ApplicationEllipsoid(H, 1e9, 0.95)],
                        reference=False)


SMALL = {"experiment.N": 1000, "validation.white": False, "validation.power_runs": 0,
         "hessian.method": "central",
         "design.levels": [0.02, 0.1], "design.kinds": ["prbs", "multisine"], "design.holds": [5, 25],
         "design.bands": [[0.0, 0.05], [0.05, 0.2]]}


# 50 s: out of the CI suite (kept under 10 min on 2 cores); the linear pipeline's jobs-invariance
# (test_pipeline.py::test_results_do_not_depend_on_jobs) stays in it
@pytest.mark.slow
def test_plant_design_pipeline_keeps_its_promise_whatever_the_jobs(tmp_path):
    """pendulum-balance-id, smaller: the Monte Carlo fraction with V_app(θ̂) ≤ 1/γ is ≥ α − 3 SE,
    the numbers are identical for 1 and 2 processes, result.json has the linear designs' keys and
    input.csv is the designed experiment to 17 digits."""
    import json

    # jobs 1 and 2, each in a process of its own (as two users' runs are): numba's code for the
    # compiled MPC rounds differently in the process that first compiles it than loaded from
    # its cache (the 10th digit of V_app), so the comparison is between two runs that load it
    import subprocess
    import sys

    code = ("import sys, json, numpy as np\n"
            "from idmpc.studies.plant_design import design_plant_experiment, write_plant_outputs\n"
            "r = design_plant_experiment('pendulum-balance-id', runs=40, jobs=int(sys.argv[1]), "
            "overrides=json.loads(sys.argv[2]))\n"
            "np.savez(sys.argv[3], H=r.hessian_matrix, u=r.design.excitation, est=r.validation.estimates)\n"
            "if len(sys.argv) > 4: write_plant_outputs(r, sys.argv[4], figures=True)\n")
    runs = {}
    for jobs in (1, 2):
        path = tmp_path / f"jobs{jobs}.npz"
        extra = [str(tmp_path)] if jobs == 2 else []
        out = subprocess.run([sys.executable, "-c", code, str(jobs), json.dumps(SMALL), str(path), *extra],
                             capture_output=True, text=True, timeout=3600)
        assert out.returncode == 0, out.stderr[-2000:]
        runs[jobs] = np.load(path)
    for key in ("H", "u", "est"):
        assert np.array_equal(runs[1][key], runs[2][key]), key
    for name in ("result.json", "input.csv", "experiment.png", "ellipses.png", "report.html"):
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "result.json").read_text())
    v = data["validation"]
    se = max(v["stderr"]["fraction_app_ok"], np.sqrt(0.95 * 0.05 / v["runs"]))
    assert v["fraction_app_ok"] >= 0.95 - 3 * se
    assert data["design"]["realized_margin"] >= 0 and data["design"]["power_ratio"] > 1
    for key in ("scenario", "model", "spec", "hessian", "design", "signal", "validation", "timing", "notes"):
        assert key in data
    for key in ("designed_power", "white_noise_power", "power_ratio", "active_constraints", "information"):
        assert key in data["design"]
    for key in ("runs", "fraction_app_ok", "fraction_in_app_ellipsoid", "fraction_in_si_ellipsoid", "stderr"):
        assert key in data["validation"]
    back = np.loadtxt(tmp_path / "input.csv", delimiter=",", skiprows=1)[:, 1]
    assert np.array_equal(back, runs[2]["u"][:, 0])
    import hashlib

    digest = hashlib.sha256(np.ascontiguousarray(back[:, None], dtype="<f8").tobytes()).hexdigest()
    assert data["signal"]["sha256"] == digest


def test_d_optimal_segment_design_within_a_power_budget(pendulum):
    """The A/E/D objectives of the design engine over segments: the D-optimal mix within an
    applied-power budget spends the budget and beats every single candidate stretched or
    shrunk to that budget (its fraction min(1, budget / P_k))."""
    model, family, _ = pendulum
    budget = 2e-3
    d = design_segments(model, Experiment(1000, 1.0), family, [], objective="D", power_budget=budget,
                        reference=False)
    assert d.additive_power <= budget * (1 + 1e-6)
    assert d.additive_power >= budget * (1 - 1e-4)     # information always wants more power
    logdet = np.linalg.slogdet(d.approximate_information)[1]
    for seg in family.segments:
        w = min(1.0, budget / seg.input_power)
        sign, ld = np.linalg.slogdet(w * seg.information)
        assert sign <= 0 or ld <= logdet + 1e-6
