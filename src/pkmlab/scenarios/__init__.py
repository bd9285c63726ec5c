"""Scenarios as data: the TOML description of a study, its validation, and the registry of what it can name."""

from .schema import Resolved, Scenario, builtin_names, load, resolve
from .tables import ScenarioError

__all__ = ["Scenario", "ScenarioError", "Resolved", "builtin_names", "load", "resolve"]
