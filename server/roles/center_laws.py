"""The center's laws: CPFL (or any law ``computed_by`` the center, ``plant.laws``) from the
full state (the center's part; pure numerics, no I/O).

``CenterLaws`` holds what the laws need besides the measurements: the generators each law
commands (``commanded``, the columns of the frame), the coupling of the breaker
state in force (``couple``), the mechanical powers, the references the damping terms pull to
(``reference``: delta* taken at activation with ``plant.setpoint: activation``, or the
plant's; or the washout's lag of the frames) and the gains. ``labels(delta)`` is the
accelerating power ``P_a = P_m - P_e`` of every machine (pu), ``setpoints(p_a, omega,
delta)`` the set-points ``P_u`` of every machine (pu; the caller sends 0 before activation):
each commanded generator's own law's (CPFL's feedback linearization for the paper's).
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import control, laws
from fedgrid.plant.model import GridModel
from fedgrid.plant.reduction import Topology
from fedgrid.plant.setpoint_reference import of_scenario
from fedgrid.testbed.contracts.scenario import Scenario


class CenterLaws:
    def __init__(self, scenario: Scenario, model: GridModel):
        ps = scenario.plant
        by_gen = {i: laws.resolve(scenario.deployment[g]) for i, g in enumerate(scenario.generators)
                  if g in scenario.deployment}
        self.commanded = [i for i, law in by_gen.items() if law.computed_by == "center"]  # the cmd columns
        own = {by_gen[i] for i in self.commanded} - {laws.LAWS["cpfl"]}  # other center laws than CPFL
        self.others = [(law, [i for i in self.commanded if by_gen[i] is law]) for law in sorted(own, key=lambda c: c.name)]
        self.model = model
        self.alpha, self.beta = ps.alpha, ps.beta
        self.k_act = scenario.activation_step
        self.p_mech = model.machines.p_mech
        self.reference = of_scenario(scenario, model.machines.delta0)  # rad, rad/s
        self.c_mat, self.s_mat = model.coupling(Topology())
        control.accelerating_power(model.machines.delta0, self.c_mat, self.s_mat, self.p_mech)  # compile before ready

    def couple(self, topology: Topology) -> None:
        """The breaker state in force (ValueError, ArithmeticError or LinAlgError if the network
        cannot take it: nothing changes then)."""
        self.c_mat, self.s_mat = self.model.coupling(topology)

    def at_step(self, k: int, delta: np.ndarray, omega: np.ndarray) -> None:
        """Step ``k``'s state (rad, rad/s) as the center has it: the reference takes it."""
        self.reference.take(k, delta, omega)

    def learn(self, delta_star: np.ndarray, step: int) -> None:
        """The plant's delta* (rad) in force at ``step``: the fixed one replaces the center's own
        (the plant's is the true state at activation), a washout's lag starts from it only if
        the center has none (restarted)."""
        self.reference.learn(delta_star, step)

    def labels(self, delta: np.ndarray) -> np.ndarray:
        return control.accelerating_power(delta, self.c_mat, self.s_mat, self.p_mech)

    def active(self, k: int) -> bool:
        return k >= self.k_act

    def setpoints(self, p_a: np.ndarray, omega: np.ndarray, delta: np.ndarray) -> np.ndarray:
        ref = self.reference
        omega_dev, delta_dev = ref.omega_dev(omega), ref.delta_dev(delta)
        p_u = control.feedback_linearizing(p_a, omega_dev, delta_dev, self.alpha, self.beta)
        for law, cols in self.others:  # a user's center law: its own set-points for its generators
            p_u[cols] = np.asarray(law.central(p_a, omega_dev, delta_dev, self.alpha, self.beta), dtype=np.float64)[cols]
        return p_u
