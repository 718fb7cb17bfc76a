"""The center's law: CPFL from the full state (the center's part; pure numerics, no I/O).

``CpflLaw`` holds what the law needs besides the measurements: the coupling of the breaker
state in force (``couple``), the mechanical powers, delta* (taken at activation with
``plant.setpoint: activation``, or the plant's) and the gains. ``labels(delta)`` is the
accelerating power ``P_a = P_m - P_e`` of every machine (pu), ``setpoints(k, p_a, omega,
delta)`` the feedback-linearizing set-points ``P_u`` (pu; 0 before activation).
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import control
from fedgrid.plant.model import GridModel
from fedgrid.plant.reduction import Topology
from fedgrid.testbed.contracts.scenario import Scenario


class CpflLaw:
    def __init__(self, scenario: Scenario, model: GridModel):
        ps = scenario.plant
        self.model = model
        self.alpha, self.beta = ps.alpha, ps.beta
        self.k_act = scenario.activation_step
        self.setpoint = ps.setpoint
        self.p_mech = model.machines.p_mech
        self.delta_star = model.machines.delta0.copy()  # rad
        self.c_mat, self.s_mat = model.coupling(Topology())
        control.accelerating_power(self.delta_star, self.c_mat, self.s_mat, self.p_mech)  # compile before ready

    def couple(self, topology: Topology) -> None:
        """The breaker state in force (ValueError, ArithmeticError or LinAlgError if the network
        cannot take it: nothing changes then)."""
        self.c_mat, self.s_mat = self.model.coupling(topology)

    def at_step(self, k: int, delta: np.ndarray) -> None:
        """Step ``k``'s state ``delta`` (rad) seen: delta* is taken at activation."""
        if k == self.k_act and self.setpoint == "activation":
            self.delta_star = delta.copy()

    def labels(self, delta: np.ndarray) -> np.ndarray:
        return control.accelerating_power(delta, self.c_mat, self.s_mat, self.p_mech)

    def active(self, k: int) -> bool:
        return k >= self.k_act

    def setpoints(self, p_a: np.ndarray, omega: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return control.feedback_linearizing(p_a, omega, delta - self.delta_star, self.alpha, self.beta)
