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

from fedgrid.plant import control, laws
from fedgrid.plant.energy_filter import filtered_array
from fedgrid.plant.laws import LocalInputs
from fedgrid.plant.model import GridModel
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


def _user_setpoints(users, p_u, plant, omega_dev, delta_dev, t: float, ps) -> np.ndarray:
    """The set-points of the generators under a user's law (``plant.laws``), in place of the
    kernel's 0: a center's law from the true state, a local one from each machine's own
    (no RoCoF here: 0)."""
    p_u = p_u.copy()
    p_a = None
    for i, law in users:
        if law.computed_by == "center":
            if p_a is None:
                p_a = control.accelerating_power(plant.delta, plant.c_mat, plant.s_mat, plant.p_mech)
            p_u[i] = law.central(p_a, omega_dev, delta_dev, ps.alpha, ps.beta)[i]
        else:
            p_u[i] = law.local(LocalInputs(float(omega_dev[i]), float(delta_dev[i]), 0.0, t, ps.alpha, ps.beta))
    return p_u


def run_scenario(scenario: Scenario, model: GridModel | None = None) -> RunResult:
    """Simulate ``scenario`` to its horizon (or until the state leaves the model's bounds)
    with its deployment: cpfl, dpfl, none (the kernel) and a user's laws that need no model
    (``plant.laws``), with the references (``plant.setpoint_reference``) and the energy
    filter of the scenario."""
    model = model or grid_model(scenario)
    ps, gens = scenario.plant, scenario.generators
    check_model(scenario, model)
    grid = GridStepper(scenario, model)
    plant = grid.plant
    by_gen = [laws.resolve(scenario.deployment[g]) for g in gens]
    codes = np.array([law.code for law in by_gen])  # the kernel's mode codes (none, dpfl, cpfl; 0 for the others)
    users = [(i, law) for i, law in enumerate(by_gen) if law.name not in laws.BUILT_IN]  # a user's law: its own code
    active_sources = codes.astype(np.int8)
    zeros = np.zeros(len(gens))
    bodies: dict[int, dict] = {}
    while True:
        k = plant.k
        if grid.open():
            bodies[k] = grid.grid_body()
        if k >= grid.k_act:
            ref = grid.reference  # omega enters only P_d: its washout's deviation goes in its place
            omega_dev = ref.omega_dev(plant.omega)
            p_u = control.deployment_setpoints(codes, plant.delta, omega_dev, ref.delta_ref,
                                               plant.c_mat, plant.s_mat, plant.p_mech, ps.alpha, ps.beta)
            if users:
                p_u = _user_setpoints(users, p_u, plant, omega_dev, ref.delta_dev(plant.delta), k * ps.dt, ps)
            if ps.energy_filter:  # as every agent and the plant filter their own (plant.energy_filter)
                p_u = filtered_array(p_u, plant.omega, ps.alpha)
        else:
            p_u = zeros
        if not grid.close(p_u, active_sources if k >= grid.k_act else 0):
            return RunResult(scenario, grid.trajectory, grid.events, bodies)
