"""The reference machine (``scenario.reference``, G1 on IEEE 39) as the plant actuates it: it
has no agent, so the plant computes its set-point itself unless the center commands it.

Its deployed law (``plant.laws``) is one the registry allows there (``on_reference``): a law
computed by the center (``cpfl``: its command, waited for every step) or a local one without a
model (``dpfl``, ``none``); without the center's command it uses the scenario's fallback, and
since it has no learned model a fallback that needs one is DPFL. Powers in pu, omega in
rad/s, angles in rad.
"""

from __future__ import annotations

from fedgrid.plant import laws
from fedgrid.plant.laws import ControlLaw, LocalInputs
from fedgrid.plant.modes import Mode, Source
from fedgrid.testbed.contracts.scenario import Scenario

NONE = Source.NONE.code


class ReferenceMachine:
    def __init__(self, scenario: Scenario):
        self.gen, self.i = scenario.reference, scenario.reference_index
        self.law = laws.resolve(scenario.deployment[self.gen])
        fallback = laws.resolve(scenario.runtime.fallback)
        self.fallback = laws.LAWS[Mode.DPFL] if fallback.needs_model else fallback
        self.commanded = self.law.computed_by == "center"  # the center commands it (cmd/<ref>)
        self.k_act = scenario.activation_step
        self.alpha, self.beta, self.dt = scenario.plant.alpha, scenario.plant.beta, scenario.plant.dt

    def local(self, k: int, omega, delta_dev) -> tuple[float, int]:
        """Its set-point (pu) and source code at step ``k`` when the plant computes it: its
        own law, or its fallback when it is commanded but the command does not come."""
        return self.setpoint(self.fallback if self.commanded else self.law, k, omega, delta_dev)

    def setpoint(self, law: type[ControlLaw], k: int, omega, delta_dev) -> tuple[float, int]:
        """Under a local ``law`` (omega - omega_ref in rad/s, delta - delta_ref in rad; no
        RoCoF: 0; nothing before activation)."""
        if k < self.k_act or law.name == Mode.NONE:
            return 0.0, NONE
        return law.local(LocalInputs(omega, delta_dev, 0.0, k * self.dt, self.alpha, self.beta)), law.code
