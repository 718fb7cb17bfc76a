"""An agent's own PMU as it has seen it: the last sample (rad, rad/s), the RoCoF from
consecutive samples (rad/s^2) and the references its laws pull to (``reference``, a
``plant.setpoint_reference.SetpointReference``: delta* once it is known, or the washout's lag)."""

from __future__ import annotations

from fedgrid.plant.setpoint_reference import of_scenario
from fedgrid.testbed.contracts.scenario import Scenario


class OwnPmu:
    def __init__(self, gen: str, scenario: Scenario):
        self.index = scenario.generators.index(gen)  # its column in per-generator arrays (delta_star of grid)
        self.n_gen = len(scenario.generators)
        self.dt, self.k_act = scenario.plant.dt, scenario.activation_step
        self.k = -1  # the step of the last sample
        self.delta = self.omega = 0.0
        self.rocof = 0.0
        self.reference = of_scenario(scenario)

    def take(self, k: int, delta: float, omega: float) -> None:
        """The sample of step k: RoCoF by backward difference (0 after a gap), and the reference."""
        self.rocof = (omega - self.omega) / self.dt if k == self.k + 1 and self.k >= 0 else 0.0
        self.k, self.delta, self.omega = k, delta, omega
        self.reference.take(k, delta, omega)

    @property
    def setpoint_known(self) -> bool:
        return self.reference.known

    @property
    def dev(self) -> float:
        """``delta - delta_ref`` (rad): the angle term's input."""
        return self.delta - self.reference.delta_ref

    @property
    def omega_dev(self) -> float:
        """``omega - omega_ref`` (rad/s): omega itself without an omega washout."""
        return self.reference.omega_dev(self.omega)

    def star_fixed_at(self, step: int | None) -> bool:
        """Whether delta* is fixed at ``step`` (a ``grid`` answer of then carries it)."""
        return self.reference.fixed_at(step)

    def learn_star(self, delta_star: float, step: int | None) -> None:
        """delta_ref from the plant (``get grid`` after a restart), unless the agent has its own."""
        if not self.reference.known:
            self.reference.learn(delta_star, step)
