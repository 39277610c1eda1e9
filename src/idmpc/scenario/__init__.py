"""Scenario files (TOML) turned into the library's settings objects.

:mod:`~idmpc.scenario.base` holds what every kind shares (the error type, the field checks,
the build of a section from its table, reading a file or a built-in),
:mod:`~idmpc.scenario.kinds` the table of kinds, :mod:`~idmpc.scenario.overrides` the
``--set``/``--grid`` syntax; one module per kind holds its sections. Running a scenario is
:mod:`idmpc.studies`' job.
"""

from idmpc.scenario.base import ScenarioError
from idmpc.scenario.builtin import builtin_path, builtin_scenarios
from idmpc.scenario.kinds import KINDS, load_any, load_mpc_scenario, load_scenario, parse_any, parse_scenario
from idmpc.scenario.schema import Scenario

__all__ = [
    "KINDS",
    "Scenario",
    "ScenarioError",
    "builtin_path",
    "builtin_scenarios",
    "load_any",
    "load_mpc_scenario",
    "load_scenario",
    "parse_any",
    "parse_scenario",
]
