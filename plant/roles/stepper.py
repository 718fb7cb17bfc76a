"""The grid stepped from t_k to t_{k+1}: the one piece of code every loop steps it with.

The plant role (execution), the block collection's simulation and the reference loop
(``reference_loop.run_scenario``) all step the grid with a ``GridStepper``, so they cannot
differ in what a step is:

- ``open()`` at t_k: the grid events of step k switch the topology (each one an event; the
  breaker state's version counts the steps that switched), the laws' references take the
  state (``reference``: delta* at the activation step under ``plant.setpoint: activation``,
  a washout's lag after it; ``plant.setpoint_reference``), ``control_on`` there;
- ``close(p_u, source)``: step k recorded (the state at t_k, the set-points P_u in pu held
  over the step and their sources, what the ESS deliver and their charge), then at the
  horizon the run ends (``end``), otherwise the plant integrates to t_{k+1} with P_u held;
  a state that left the model's bounds (``plant.limits``) ends the run there
  (``ended``, ``diverged``: the trajectory stops at that sample, so no metric can call the
  run stable), a speed beyond the classical model's sense is said once per machine
  (``beyond_model``).

``grid_body()`` is the breaker state in force (``grid`` messages): the tripped lines and
faults as bus ids, delta_ref (delta*, or the washout's lag of now) and the version.
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant.limits import OMEGA_LIMIT_RAD_S, beyond_bound, state_problem, within_bounds
from fedgrid.plant.model import GridModel
from fedgrid.plant.modes import Source
from fedgrid.plant.setpoint_reference import of_scenario
from fedgrid.plant.simulator import Plant
from fedgrid.plant.trajectory import Trajectory
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.scenario import Scenario


class GridStepper:
    def __init__(self, scenario: Scenario, model: GridModel, events: list[Event] | None = None):
        ps = scenario.plant
        self.scenario, self.model = scenario, model
        self.plant = Plant(model, ps.dt, scenario.machine_damping, list(scenario.events), scenario.ess_ratings)
        self.k_act = scenario.activation_step
        self.n_steps = ps.n_steps  # the horizon's step
        self.gens = scenario.generators
        self.reference = of_scenario(scenario, model.machines.delta0)  # the laws' delta_ref (rad), omega_ref (rad/s)
        self.topo_version = 0  # the steps whose events switched the topology so far
        self.trajectory = Trajectory.empty(ps.n_steps, ps.dt, scenario.generators, ess=self.plant.ess is not None)
        self.events = events if events is not None else []  # what the grid did, in order (a role's own list)
        self.ended: str | None = None  # why the run ended before its horizon (the state left the model's bounds)
        self.beyond: set[str] = set()  # the machines whose speed left the model's sense (said once each)

    def event(self, kind: str, what: str, **extra) -> Event:
        """An event at the current step and time."""
        return Event(self.plant.t, self.plant.k, kind, what, **extra)

    def open(self) -> bool:
        """Begin step k at t_k; whether its events switched the topology."""
        plant, k = self.plant, self.plant.k
        switched = plant.switch()
        self.reference.take(k, plant.delta, plant.omega)
        if switched:
            self.topo_version += 1
            self.events += [self.event(ev.kind, ev.describe()) for ev in switched]
        if k == self.k_act:
            self.events.append(self.event("control_on", "controllers active"))
        return bool(switched)

    def close(self, p_u: np.ndarray, source) -> bool:
        """Record step k with set-points ``p_u`` (pu) and their source codes ``source``, then
        integrate to t_{k+1}; False when the run is over (its horizon, or ``ended``)."""
        plant, k, tr = self.plant, self.plant.k, self.trajectory
        tr.delta[k] = plant.delta
        tr.omega[k] = plant.omega
        tr.p_u[k] = p_u
        tr.source[k] = source
        if plant.ess is not None:  # what the ESS delivers of the set-points (plant.ess), and its charge
            tr.record_ess(k, plant.applied(p_u), plant.soc)
        if k == self.n_steps:
            self.events.append(self.event("end", "horizon reached"))
            return False
        plant.step(p_u)
        omega = plant.omega
        if within_bounds(plant.delta, omega):  # one look at both bounds; a closer one when it fails
            return True
        problem = state_problem(plant.delta, omega, self.gens, plant.t)
        if problem is not None:
            self._end_early(problem)
            return False
        for i in beyond_bound(omega):
            self._beyond(self.gens[i], float(omega[i]))
        return True

    def _end_early(self, problem: str) -> None:
        plant, k, tr = self.plant, self.plant.k, self.trajectory
        tr.delta[k], tr.omega[k] = plant.delta, plant.omega
        tr.source[k] = Source.MISSING.code
        self.trajectory = tr.head(k + 1)
        self.ended = problem
        self.events.append(self.event("diverged", f"run ended: {problem}"))

    def _beyond(self, gen: str, omega: float) -> None:
        if gen not in self.beyond:
            self.beyond.add(gen)
            self.events.append(self.event("beyond_model", f"|omega_{gen}| = {abs(omega):.4g} rad/s exceeds "
                                          f"{OMEGA_LIMIT_RAD_S:.1f} rad/s (half the synchronous speed): the classical "
                                          "model no longer describes it", gen=gen))

    def grid_body(self) -> dict:
        """The breaker state in force: its ``version``, the ``tripped`` lines [n, 2] and the
        ``faults`` [n, 3] (bus id, R, X in pu) as bus ids, ``delta_star`` (rad: delta_ref in force)."""
        case = self.model.case
        topo = self.plant.topology
        tripped = np.array([[case.bus_ids[case.f_bus[b]], case.bus_ids[case.t_bus[b]]] for b in sorted(topo.tripped)],
                           dtype=np.int64).reshape(-1, 2)
        faults = np.array([[case.bus_ids[bus], 0.0 if z is None else z.real, 0.0 if z is None else z.imag]
                           for bus, z in topo.faults], dtype=np.float64).reshape(-1, 3)
        return {"version": self.topo_version, "tripped": tripped, "faults": faults, "delta_star": self.reference.delta_ref.copy()}
