"""Scenarios (TOML) and the end-to-end design pipeline."""

from idmpc.scenario.builtin import builtin_path, builtin_scenarios
from idmpc.scenario.pipeline import ExperimentDesign, design_experiment, write_outputs
from idmpc.scenario.schema import Scenario, ScenarioError, load_scenario, parse_scenario

__all__ = [
    "ExperimentDesign",
    "Scenario",
    "ScenarioError",
    "builtin_path",
    "builtin_scenarios",
    "design_experiment",
    "load_scenario",
    "parse_scenario",
    "write_outputs",
]
