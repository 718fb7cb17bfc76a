"""The center's law: CPFL from the full state (the center's part; pure numerics, no I/O).

``CpflLaw`` holds what the law needs besides the measurements: the coupling of the breaker
state in force (``couple``), the mechanical powers, the references the damping terms pull to
(``reference``: delta* taken at activation with ``plant.setpoint: activation``, or the
plant's; or the washout's lag of the frames) and the gains. ``labels(delta)`` is the
accelerating power ``P_a = P_m - P_e`` of every machine (pu), ``setpoints(p_a, omega,
delta)`` the feedback-linearizing set-points ``P_u`` (pu; the caller sends 0 before activation).
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import control
from fedgrid.plant.model import GridModel
from fedgrid.plant.reduction import Topology
from fedgrid.plant.setpoint_reference import of_scenario
from fedgrid.testbed.contracts.scenario import Scenario


class CpflLaw:
    def __init__(self, scenario: Scenario, model: GridModel):
        ps = scenario.plant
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
        return control.feedback_linearizing(p_a, ref.omega_dev(omega), ref.delta_dev(delta), self.alpha, self.beta)
