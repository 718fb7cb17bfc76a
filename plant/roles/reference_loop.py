"""The reference closed loop: the grid and the control laws in one loop, no roles.

At step k the grid events switch the topology, the controllers read the state at t_k, and the
plant integrates to t_{k+1} with their set-points held: the grid stepped by the same
``GridStepper`` as the plant role's. ``testbed run`` and ``testbed up`` drive the roles
instead; this loop is the physics reference they are checked against (to 1e-9), what the
block collection simulates, and what ``testbed bench plant`` times.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fedgrid.plant import control
from fedgrid.plant.model import GridModel
from fedgrid.plant.modes import SOURCE_CODE
from fedgrid.plant.roles.stepper import GridStepper
from fedgrid.plant.trajectory import Trajectory
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.scenario import Scenario, check_model, grid_model


@dataclass
class RunResult:
    scenario: Scenario
    trajectory: Trajectory
    events: list[Event] = field(default_factory=list)  # one record per happening, in time order
    grid_bodies: dict[int, dict] = field(default_factory=dict)  # the breaker state after each switching step


def run_scenario(scenario: Scenario, model: GridModel | None = None) -> RunResult:
    """Simulate ``scenario`` to its horizon (or until the state leaves the model's bounds)
    with its deployment (cpfl / dpfl / none)."""
    model = model or grid_model(scenario)
    ps, gens = scenario.plant, scenario.generators
    check_model(scenario, model)
    grid = GridStepper(scenario, model)
    plant = grid.plant
    codes = np.array([SOURCE_CODE[scenario.deployment[g]] for g in gens])  # the kernel's mode codes
    active_sources = codes.astype(np.int8)
    zeros = np.zeros(len(gens))
    bodies: dict[int, dict] = {}
    while True:
        k = plant.k
        if grid.open():
            bodies[k] = grid.grid_body()
        if k >= grid.k_act:
            ref = grid.reference  # omega enters only P_d: its washout's deviation goes in its place
            p_u = control.deployment_setpoints(codes, plant.delta, ref.omega_dev(plant.omega), ref.delta_ref,
                                               plant.c_mat, plant.s_mat, plant.p_mech, ps.alpha, ps.beta)
        else:
            p_u = zeros
        if not grid.close(p_u, active_sources if k >= grid.k_act else 0):
            return RunResult(scenario, grid.trajectory, grid.events, bodies)
