"""Scenarios: the TOML schema, its one-line errors, built-in files and loading with overrides."""

from sim.scenario.builtin import DEFAULT_SCENARIO, builtin_scenarios, resolve_scenario_path
from sim.scenario.errors import ScenarioError
from sim.scenario.load import (
    load_scenario,
    parse_override_value,
    parse_override_values,
    parse_scenario,
    with_overrides,
)
from sim.scenario.schema import Scenario

__all__ = [
    "DEFAULT_SCENARIO",
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "load_scenario",
    "parse_override_value",
    "parse_override_values",
    "parse_scenario",
    "resolve_scenario_path",
    "with_overrides",
]
