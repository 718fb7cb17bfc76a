"""The set of roles of a run, built from a scenario (used by both shells)."""

from __future__ import annotations

from agents.role import AgentRole
from plant.model import GridModel
from plant.role import AGENT_GENS, PlantRole
from server.aggregator import AggregatorRole
from server.center import CenterRole
from testbed.protocol import Role
from testbed.scenario import Scenario

ROLE_NAMES = ("plant", "center", "aggregator", *(f"agent/{g}" for g in AGENT_GENS))


def build_role(name: str, scenario: Scenario, model: GridModel, clock: str | None = None) -> Role:
    """One role by its name: plant, center, aggregator or agent/<Gi>."""
    if name == "plant":
        return PlantRole(scenario, model, clock)
    if name == "center":
        return CenterRole(scenario, model)
    if name == "aggregator":
        return AggregatorRole()
    if name.startswith("agent/") and name[6:] in AGENT_GENS:
        return AgentRole(name[6:], scenario)
    raise ValueError(f"unknown role {name!r} (known: {', '.join(ROLE_NAMES)})")
