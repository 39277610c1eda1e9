"""A scenario's [application] table builds the library's controller class itself.

Independent truth: the library classes' own fields (dataclasses.fields) — every one of them
is a key of the table, so no setting of the controller is out of TOML's reach, and no spec
class holds a copy of them to drift.
"""

from __future__ import annotations

import dataclasses
import tomllib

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
