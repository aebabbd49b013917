"""Scenarios: shipped TOML scenes (corridor, circle, passing, crossing, random, crowd), the loader, and a
randomised generator. Format: docs/scenarios.md."""

from sim_hil.scenarios.generator import random_scenario
from sim_hil.scenarios.loader import ScenarioError, load_scenario, parse_scenario, shipped_names
from sim_hil.scenarios.model import (
    PedestrianSpec,
    RandomMovers,
    Region,
    Scenario,
    ScriptedRobot,
    SuccessSpec,
    TargetSpec,
)

__all__ = [
    "PedestrianSpec",
    "RandomMovers",
    "Region",
    "Scenario",
    "ScenarioError",
    "ScriptedRobot",
    "SuccessSpec",
    "TargetSpec",
    "load_scenario",
    "parse_scenario",
    "random_scenario",
    "shipped_names",
]
