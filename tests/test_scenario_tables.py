"""A scenario's [application] table builds the library's controller class itself.

Independent truth: the library classes' own fields (dataclasses.fields) — every one of them
is a key of the table, so no setting of the controller is out of TOML's reach, and no spec
class holds a copy of them to drift.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from idmpc.control import MPCSettings, PController
from idmpc.errors import InputError
from idmpc.scenario import parse_scenario
from idmpc.scenario.builtin import builtin_path
from idmpc.scenario.schema import CONTROLLERS

BASE = tomllib.loads(builtin_path("fir-mpc-constrained").read_text())


def _non_default(f: dataclasses.Field):
    """A valid value different from a field's default (per its type)."""
    special = {"engine": "osqp", "input_target": "steady_state", "estimator": "state",
               "u_bounds": (-3.0, 3.0), "du_bounds": (-1.0, 1.0), "y_bounds": (-9.0, 9.0),
               "polish": True}
    if f.name in special:
        return special[f.name]
    return type(f.default)(f.default * 2 + 1)


@pytest.mark.parametrize("kind", sorted(CONTROLLERS))
def test_every_setting_of_the_controller_class_is_a_key_of_the_table(kind):
    cls = CONTROLLERS[kind]
    fields = dataclasses.fields(cls)
    assert fields, cls
    table = {k: v for k, v in BASE["application"].items() if k in ("reference", "semantics", "metric")}
    table["controller"] = kind
    for f in fields:
        table[f.name] = _non_default(f)
    sc = parse_scenario({**BASE, "application": table})
    built = sc.application.settings
    assert isinstance(built, cls)
    for f in fields:
        assert getattr(built, f.name) == _non_default(f), f.name
    # the table it writes parses back to the same controller
    again = parse_scenario(sc.to_dict())
    assert again.application.settings == built


def test_the_mpc_table_reaches_the_settings_a_copy_left_out():
    """soft_penalty, eps, polish and max_iter were unreachable from TOML before."""
    sc = parse_scenario(BASE, overrides={"application.max_iter": 77, "application.soft_penalty": 5.0})
    s = sc.application.settings
    assert isinstance(s, MPCSettings) and s.max_iter == 77 and s.soft_penalty == 5.0


def test_another_controllers_setting_is_refused_only_when_changed():
    with pytest.raises(InputError, match=r"application\.gain: does not apply to controller 'mpc'"):
        parse_scenario(BASE, overrides={"application.gain": 3.0})
    default_gain = {f.name: f.default for f in dataclasses.fields(PController)}["gain"]
    sc = parse_scenario(BASE, overrides={"application.gain": default_gain})
    assert isinstance(sc.application.settings, MPCSettings)


def test_bad_controller_values_name_the_key():
    with pytest.raises(InputError, match=r"application\.horizon"):
        parse_scenario(BASE, overrides={"application.horizon": 0})
    with pytest.raises(InputError, match=r"application\.horizn: unknown key; did you mean 'horizon'"):
        parse_scenario(BASE, overrides={"application.horizn": 3})
    with pytest.raises(InputError, match=r"application\.controller: must be 'p', 'mpc'"):
        parse_scenario(BASE, overrides={"application.controller": "pid"})


def test_the_linear_mpcs_engines_are_one_table():
    """MPCSettings.engine is checked against LINEAR_ENGINES, each engine runs the path the
    table says, and "auto" is the first that runs here."""
    import idmpc
    from idmpc.control import LINEAR_ENGINES

    model = idmpc.fir([0.5, 0.3])
    for name, engine in LINEAR_ENGINES.items():
        if engine.why_not():
            continue
        mpc = MPCSettings(horizon=5, u_bounds=(-1.0, 1.0), engine=name).design(model)
        assert mpc.path == engine.path
    auto = MPCSettings(horizon=5, u_bounds=(-1.0, 1.0)).design(model)
    assert auto.path == next(e.path for e in LINEAR_ENGINES.values() if not e.why_not())
    with pytest.raises(InputError, match="engine must be 'auto', " + ", ".join(repr(n) for n in LINEAR_ENGINES)
                       .replace(", 'osqp'", " or 'osqp'")):
        MPCSettings(engine="cvxpy")


# ---- [mpc]: the nonlinear MPC's settings (idmpc.nmpc.settings_table) ----

def _arm_settings():
    """NMPCSettings of the arm with every field away from its default (the arm has outputs:
    its tip), built in Python: the independent side of the round trip."""
    from idmpc.nmpc import NMPCSettings

    def ref(t):
        return np.array([0.5, 0.5]) + 0 * np.asarray(t)[..., None]

    Q = np.array([[2.0, 0.1, 0, 0], [0.1, 1.0, 0, 0], [0, 0, 3.0, 0], [0, 0, 0, 0.5]])
    return NMPCSettings(
        Ts=0.05, horizon=12, Q=Q, R=[0.5, 0.4], S=np.full((4, 2), 0.01), target=[3.0, 0, 2.9, 0],
        rate_weight=[0.1, 0.2], wrap=(0, 2), output_weight=[1.0, 2.0], output_reference=ref,
        terminal=2 * Q, du_bounds=([-1.0, -2.0], [1.5, 2.0]),
        x_bounds=([-np.inf, -5.0, -np.inf, -5.0], [np.inf, 5.0, np.inf, 5.0]),
        constraints=(np.array([[0, 1.0, 0, 1.0]]), np.array([[0.5, 0.0]]), [-9.0], [9.0]),
        terminal_bounds=([-np.inf] * 4, [10.0] * 4), output_bounds=([-3.0, -3.0], [3.0, np.inf]),
        state_bound_weight=77.0, state_bound_penalty="quadratic", discretization="zoh", substeps=3,
        linearization="lti", lti_tolerance=0.2, iterations=2, trust_region=0.5, eps=1e-6, max_iter=123,
        osqp={"rho": 0.2, "check_termination": 5}, jit=False, delay=(1, 2))


def _same(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return isinstance(a, str) and isinstance(b, str) and a == b
    if a is None or b is None:
        return a is b
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, tuple | list | np.ndarray) or isinstance(b, tuple | list | np.ndarray):
        return np.array_equal(np.asarray(a, float), np.asarray(b, float))
    return a == b


def test_every_nmpc_setting_is_a_key_of_the_mpc_table():
    """Every field of NMPCSettings but the task's (target, reference) reaches the controller
    from the [mpc] table, by the table the settings write: a setting built in Python, written
    as a table and parsed as a scenario, comes back equal, field by field."""
    from idmpc.nmpc import NMPCSettings
    from idmpc.nmpc.settings_table import FROM_TASK, settings_table
    from idmpc.scenario.kinds import parse_any

    s = _arm_settings()
    defaults = NMPCSettings(Ts=1.0, horizon=1, state_weight=[1.0] * 4, input_weight=[1.0] * 2,
                            target=[0.0] * 4)
    checked = [f.name for f in dataclasses.fields(NMPCSettings) if f.name not in FROM_TASK]
    for name in checked:    # (the test covers a field only where it differs from the default)
        assert not _same(getattr(s, name), getattr(defaults, name)), name
    data = tomllib.loads(builtin_path("arm-track").read_text())    # (a circle: the outputs' reference)
    data["task"]["target"] = [3.0, 0.0, 2.9, 0.0]
    data["mpc"] = {**settings_table(s), "engine": "osqp"}
    sc = parse_any(data)
    assert sc.mpc.engine == "osqp"
    for name in checked:
        assert _same(getattr(sc.mpc.settings, name), getattr(s, name)), name
    # and the scenario's echo is that table again
    assert parse_any(sc.to_dict()).mpc.to_table() == sc.mpc.to_table()


@pytest.mark.parametrize("name", ["pendulum-swingup", "pendulum-swingup-wheel-limit", "arm-track",
                                  "quadtank-levels", "pendulum-balance-id", "mpcx-nonlinear"])
def test_a_scenarios_mpc_echo_parses_back_to_the_same_settings(name):
    from idmpc.scenario.kinds import load_any, parse_any

    sc = load_any(name)
    again = parse_any(sc.to_dict(used_only=True))
    assert again.mpc.to_table() == sc.mpc.to_table()


@pytest.mark.parametrize("change, field, words", [
    ({"x_upper": [1.0, 2.0]}, "mpc.x_upper", "4 entries .one per state"),
    ({"x_lower": 0.0}, "mpc.x_lower", "array"),
    ({"x_lower": [0.0, float("nan"), 0, 0]}, "mpc.x_lower", "NaN"),
    ({"C": [[1.0, 0, 0, 0]]}, "mpc.C", "c_lower or c_upper"),
    ({"c_upper": [1.0]}, "mpc.c_upper", "need C or D"),
    ({"C": [[1.0, 0], [0, 0, 0, 1]], "c_upper": [1.0, 1.0]}, "mpc.C", "rows of one length"),
    ({"Q": [[1.0, 0, 0, 0]] * 4, "state_weight": [1.0, 1, 0, 0]}, "mpc.state_weight", "does not apply"),
    ({"P": [[1.0, 2.0], [3.0, 4.0]]}, "mpc.P", "symmetric"),
    ({"horizn": 30}, "mpc.horizn", "did you mean 'horizon'"),
    ({"horizon": 1.5}, "mpc.horizon", "integer"),
    ({"Ts": -0.1}, "mpc.Ts", "> 0"),
    ({"osqp": {"rho": "x"}}, "mpc.osqp.rho", "finite number"),
    ({"engine": "gpu"}, "mpc.engine", "must be one of"),
    ({"target": [0.0] * 4}, "mpc.target", "unknown key"),
    ({"output_weight": [1.0, 1.0]}, "mpc.output_weight", "task.reference"),
    ({"output_upper": [1.0]}, "mpc.output_upper", "2 lower and upper values .one per output"),
    ({"terminal_upper": [1.0, 2.0, 3.0]}, "mpc.terminal_upper", "4 entries"),
])
def test_bad_mpc_values_name_the_key(change, field, words):
    """Errors name the table's key (x_upper, not the library's x_bounds)."""
    from idmpc.scenario.kinds import parse_any

    data = tomllib.loads(builtin_path("quadtank-levels").read_text())
    data["mpc"] = {**data["mpc"], **change}
    with pytest.raises(InputError, match=words) as err:
        parse_any(data)
    assert err.value.field == field, str(err.value)


def test_a_one_row_terminal_weight_is_its_diagonal():
    """P = [[5]] for a one-state plant and P = [[1, 2, …]] are diagonals (as Q and R)."""
    from idmpc.scenario.kinds import parse_any

    data = tomllib.loads(builtin_path("pendulum-balance").read_text())
    data["mpc"] = {**data["mpc"], "P": [[1.0, 2.0, 3.0, 4.0]]}
    data["mpc"].pop("terminal", None)
    assert np.array_equal(parse_any(data).mpc.settings.terminal, np.diag([1.0, 2.0, 3.0, 4.0]))


# ---- [[design.constraints]]: the library's constraint classes ----

#: a constraint of each kind with every field away from its default, built in Python
_CONSTRAINTS = {
    "power": lambda D: D.PowerBound(signal="output", lower=0.1, upper=2.0),
    "amplitude": lambda D: D.AmplitudeBound(amplitude=1.5, crest_factor=1.2, name="peak"),
    "floor": lambda D: D.ExcitationFloor(epsilon=1e-3, name="floor1"),
    "variance": lambda D: D.FrequencyVariance(np.array([0.1, 0.5, 1.0]), bound=[0.2, 0.3, 0.4],
                                              weight=[1.0, 0.5, 0.0], name="var1"),
    "spectrum": lambda D: D.SpectrumBound(np.array([0.2, 0.4]), upper=[3.0, 4.0], name="spec1"),
}


@pytest.mark.parametrize("kind", sorted(_CONSTRAINTS))
def test_every_field_of_a_constraint_class_is_a_key_of_its_table(kind):
    """Each kind's table builds the library class with every one of its fields, and the
    scenario's echo parses back to the same constraint."""
    from idmpc import design as D
    from idmpc.scenario.design_tables import CONSTRAINT_KINDS, constraint_table

    con = _CONSTRAINTS[kind](D)
    assert type(con) is CONSTRAINT_KINDS[kind]
    design = tomllib.loads(builtin_path("fir-p-stationary").read_text())
    design.setdefault("design", {})["constraints"] = [constraint_table(con)]
    if kind == "spectrum":     # (a spectrum bound needs a family that fixes Φ(ω))
        design["design"].update(family="moving_average", order=3)
    sc = parse_scenario(design)
    (built,) = sc.design.constraints
    assert type(built) is type(con)
    for f in dataclasses.fields(con):
        assert _same(getattr(built, f.name), getattr(con, f.name)), f.name
    (again,) = parse_scenario(sc.to_dict()).design.constraints
    assert constraint_table(again) == constraint_table(con)


def test_a_variance_bound_without_a_grid_takes_the_default_grid():
    from idmpc.scenario.design_tables import OMITTED

    data = tomllib.loads(builtin_path("fir-p-stationary").read_text())
    data.setdefault("design", {})["constraints"] = [{"kind": "variance", "bound": 0.5}]
    (con,) = parse_scenario(data).design.constraints
    assert np.array_equal(con.frequencies, OMITTED["variance"]["frequencies"]())
    assert np.all(con.bound == 0.5)


# ---- [estimator]: the estimator classes' own arguments ----

@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_the_estimator_table_passes_every_argument_of_its_class(kind):
    """Every argument of the filter's constructor but those other tables give (the plant,
    Ts and substeps of [mpc], the sensors' σ of [simulation]) is a key; ``compiled`` was not
    reachable from TOML before."""
    from idmpc.scenario.estimator_table import ESTIMATORS, estimator_keys
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.scenario.plant_spec import build_plant

    keys = set(estimator_keys(ESTIMATORS[kind]))
    assert keys == {"measured", "process_noise", "disturbance", "disturbance_noise", "integrator", "compiled"}
    sc = load_mpc_scenario("pendulum-balance", overrides={
        "estimator.kind": kind, "estimator.measured": "theta_p", "estimator.compiled": False,
        "estimator.disturbance": "input", "estimator.disturbance_noise": [0.02],
        "estimator.process_noise": [1e-3, 1e-2, 1e-3, 1e-2], "simulation.measurement_noise": [1e-3]})
    filt = sc.estimator_for(build_plant(sc.plant))
    assert type(filt) is ESTIMATORS[kind]
    assert filt.compiled is False and filt.disturbance == "input"
    assert sc.to_dict()["estimator"] == {"kind": kind, **sc.estimator.options}


def test_an_estimator_argument_needs_a_filter():
    from idmpc.scenario.kinds import load_mpc_scenario

    with pytest.raises(InputError, match="needs kind = 'ekf' or 'ukf'") as err:
        load_mpc_scenario("pendulum-balance", overrides={"estimator.compiled": True})
    assert err.value.field == "estimator.compiled"
    with pytest.raises(InputError, match="did you mean 'integrator'"):
        load_mpc_scenario("pendulum-balance", overrides={"estimator.integrater": "rk4"})


# ---- the multivariable [application]: the library's controller rules ----

_RULES = {
    "mpc": lambda: __import__("idmpc.control.mimo_mpc", fromlist=["x"]).MIMOMPCRule(
        horizon=12, output_weight=(2.0, 0.5), move_weight=(0.2, 0.3), u_bounds=((-1.0, 2.0), (-3.0, 1.0)),
        du_bounds=(0.5, 0.7), y_bounds=((-9.0, 9.0), (-np.inf, 8.0))),
    "pi": lambda: __import__("idmpc.control.decentralized_pi", fromlist=["x"]).PIRule(
        pairing=(1, 0), closed_loop_time=(30.0, 40.0)),
}


@pytest.mark.parametrize("kind", sorted(_RULES))
def test_every_field_of_a_mimo_rule_is_a_key_of_the_application_table(kind):
    """Each field of the rule the controller names, set away from its default in Python,
    reaches the scenario's rule through the table, and the echo parses back to it."""
    from idmpc.scenario.kinds import parse_any
    from idmpc.scenario.mimo_design import MIMO_CONTROLLERS

    rule = _RULES[kind]()
    cls = MIMO_CONTROLLERS[kind]
    assert type(rule) is cls
    for f in dataclasses.fields(cls):
        assert getattr(rule, f.name) != f.default, f.name
    data = tomllib.loads(builtin_path("quadtank-mpc").read_text())
    app = {k: v for k, v in data["application"].items() if k in ("steps", "length")}
    data["application"] = {**app, "controller": kind, **{f.name: getattr(rule, f.name)
                                                         for f in dataclasses.fields(cls)}}
    sc = parse_any(data)
    assert sc.application.rule == rule
    assert parse_any(sc.to_dict()).application.rule == rule


def test_each_kinds_validation_defaults_hold_for_a_partial_table():
    """The nonlinear MPC-with-excitation's 20 runs held only where [validation] was absent: a
    table giving any other key fell back to the linear kind's 40 (a default factory, not the
    class's default). One class per kind's defaults, one set of checks."""
    from idmpc.scenario.kinds import parse_any
    from idmpc.scenario.monte_carlo import MonteCarloSpec, MPCXPlantValidationSpec

    data = tomllib.loads(builtin_path("mpcx-nonlinear").read_text())
    data["validation"] = {}
    assert parse_any(data).validation.runs == MPCXPlantValidationSpec().runs == 20
    with pytest.raises(InputError, match="validation.white: does not apply"):
        parse_any({**data, "validation": {"white": False}})
    with pytest.raises(InputError, match="0 .no sweep. or ≥ 2"):
        MonteCarloSpec(sweep_runs=1)


def _fuzz_keys(name):
    from idmpc.nmpc.settings_table import table_keys

    if name == "quadtank-levels":
        return [f"mpc.{k}" for k in (*table_keys(), "engine")] + [
            "estimator.kind", "estimator.measured", "estimator.compiled", "simulation.input_delay"]
    if name == "quadtank-mpc":
        return [f"application.{k}" for k in ("controller", "horizon", "output_weight", "move_weight", "u_bounds",
                                              "du_bounds", "y_bounds", "pairing", "closed_loop_time", "steps",
                                              "length")] + ["validation.runs", "validation.sweep_runs"]
    return ["hessian.method", "hessian.level", "hessian.points", "hessian.seed", "design.constraints",
            "validation.runs", "validation.white", "validation.power_runs"]


@pytest.mark.parametrize("name", ["quadtank-levels", "quadtank-mpc", "fir-p-stationary"])
def test_any_value_of_a_new_tables_keys_parses_or_is_refused_by_name(name):
    """Fuzz: the keys of the tables that build library classes ([mpc], [estimator], the
    multivariable [application], [hessian], [[design.constraints]], [validation]) given random
    TOML values: the scenario parses, or an InputError names a field — never another
    exception."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from idmpc.scenario.kinds import parse_any

    base = tomllib.loads(builtin_path(name).read_text())
    keys = _fuzz_keys(name)
    scalars = st.one_of(st.integers(-3, 50), st.floats(allow_nan=True, allow_infinity=True),
                        st.text(max_size=4), st.booleans())
    kinds = st.sampled_from(["power", "amplitude", "floor", "variance", "spectrum", "x"])
    constraint = st.fixed_dictionaries({"kind": kinds}, optional={
        k: st.one_of(scalars, st.lists(scalars, max_size=3)) for k in
        ("signal", "lower", "upper", "amplitude", "epsilon", "bound", "frequencies", "weight", "name",
         "crest_factor")})
    values = st.one_of(scalars, st.lists(scalars, max_size=5), st.lists(st.lists(scalars, max_size=4), max_size=4),
                       st.dictionaries(st.text(max_size=6), scalars, max_size=2), st.lists(constraint, max_size=2))
    seen = {"ok": 0, "refused": 0}

    @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.dictionaries(st.sampled_from(keys), values, min_size=1, max_size=3))
    def check(overrides):
        from idmpc.scenario.base import merge_overrides

        try:
            parse_any(merge_overrides(base, overrides))
        except InputError as exc:
            assert exc.field, str(exc)
            seen["refused"] += 1
            return
        seen["ok"] += 1

    check()
    assert seen["refused"] > 0


def test_a_multisine_on_lines_of_ones_own():
    """design.frequencies: Multisine's own field (its lines), reachable from TOML beside the
    grid form; off the realization's DFT grid it is refused by index."""
    data = tomllib.loads(builtin_path("dcmotor-mpc").read_text())
    lines = [2 * np.pi * k / 1000 for k in (10, 20, 100)]
    data["design"] = {**data["design"], "frequencies": lines}
    for key in ("band", "include_dc"):
        data["design"].pop(key, None)
    sc = parse_scenario(data)
    fam = sc.design.build_family(sc.experiment.N)
    assert np.allclose(fam.frequencies, lines) and fam.period == 1000
    data["design"]["frequencies"] = [lines[0], 0.1]
    with pytest.raises(InputError, match=r"multiple of 2π/1000") as err:
        parse_scenario(data)
    assert err.value.field == "design.frequencies[1]"
