"""The roles of a run, by phase, built from a scenario (used by both shells).

A scenario with a training section runs three phases, each a set of roles:
``collect`` (the training run: plant, center and every agent recording its own data),
``train`` (the aggregator and the federation's clients) and ``execute`` (every role, the
agents deploying the scenario's modes). A scenario without one runs ``execute`` only.
"""

from __future__ import annotations

from pathlib import Path

from fedgrid.agents.features import LocalData
from fedgrid.agents.roles.agent import AgentRole
from fedgrid.agents.roles.fl_client import FLClientRole
from fedgrid.agents.roles.training_lies import training_lies
from fedgrid.plant.model import GridModel
from fedgrid.plant.roles.collect import CollectPlantRole
from fedgrid.plant.roles.plant import PlantRole
from fedgrid.server.roles.center import CenterRole
from fedgrid.server.roles.model_server import ModelServer
from fedgrid.server.roles.round_runner import RoundRunner
from fedgrid.testbed.contracts.names import AGGREGATOR, CENTER, PHASES, PLANT, Phase, agent_role, gen_of
from fedgrid.testbed.contracts.protocol import Role
from fedgrid.testbed.contracts.rundir import data_path
from fedgrid.testbed.contracts.scenario import Scenario


def agent_roles(scenario: Scenario) -> tuple[str, ...]:
    """``agent/<Gi>`` for every generator with an agent (all but the reference machine)."""
    return tuple(agent_role(g) for g in scenario.agents)


def role_names(scenario: Scenario) -> tuple[str, ...]:
    """Every role of the execution: plant, center, aggregator and the agents."""
    return (PLANT, CENTER, AGGREGATOR, *agent_roles(scenario))


def phases(scenario: Scenario) -> tuple[Phase, ...]:
    return PHASES if scenario.training is not None else (Phase.EXECUTE,)


def phase_roles(phase: str, scenario: Scenario) -> tuple[str, ...]:
    """The roles of ``phase``, the first of which ends it (plant, or aggregator in train)."""
    if phase == Phase.COLLECT:
        return (PLANT, CENTER, *agent_roles(scenario))
    if phase == Phase.TRAIN:
        return (AGGREGATOR, *(agent_role(g) for g in scenario.federation.clients))
    if phase == Phase.EXECUTE:
        return role_names(scenario)
    raise ValueError(f"unknown phase {str(phase)!r} ({', '.join(PHASES)})")


def build_role(name: str, scenario: Scenario, model: GridModel, clock: str | None = None, phase: str = Phase.EXECUTE,
               workdir: Path | None = None, resume: bool = False, data: dict[str, LocalData] | None = None,
               training_run: int = 0) -> Role:
    """One role of a phase by its name: plant, center, aggregator (the round runner in
    train, the model server in execute) or agent/<Gi>. An FL client trains on its own entry
    of ``data`` (recordings by generator) if given, else on its recording in ``workdir``; a
    Byzantine one gets its training attacks, a colluding one its colluders' data too
    (``scenario.adversaries``). In collect the roles run training run ``training_run``
    (0-based, of ``training.runs``)."""
    names = phase_roles(phase, scenario)
    if name not in names:
        raise ValueError(f"unknown role {name!r} for phase {phase} (known: {', '.join(names)})")
    grid = scenario.training_scenario(training_run) if phase == Phase.COLLECT else scenario
    if name == PLANT:
        if phase == Phase.COLLECT and scenario.training.collection == "block":
            return CollectPlantRole(grid, model, clock, set(names) - {PLANT})
        return PlantRole(grid, model, clock, set(names) - {PLANT})
    if name == CENTER:
        return CenterRole(grid, model)
    if name == AGGREGATOR:
        return RoundRunner(scenario, workdir, resume) if phase == Phase.TRAIN else ModelServer(scenario, workdir)
    gen = gen_of(name)
    if phase == Phase.TRAIN:
        def recording(g: str) -> LocalData:
            return data[g] if data and g in data else LocalData.load(data_path(workdir or Path("."), g))

        return FLClientRole(gen, scenario, recording(gen), training_lies(gen, scenario, recording))
    return AgentRole(gen, grid, record=phase == Phase.COLLECT)
