"""The paper's centralized law: ``P_u = -(P_a - P_d)`` with the true ``P_a = P_m - P_e`` from
every rotor angle and the breaker state in force (the center, from the PDC frame)."""

from __future__ import annotations

from fedgrid.plant.laws.base import ControlLaw
from fedgrid.plant.laws.formulas import feedback_linearizing
from fedgrid.plant.modes import Mode, Source


class Cpfl(ControlLaw):
    name = Mode.CPFL
    code = Source.CPFL.code
    summary = "the centralized law P_u = -(P_a - P_d), commanded by the center from the PDC frame"
    computed_by = "center"
    on_reference = True
    colour = "#55a868"

    @staticmethod
    def central(p_a, omega_dev, delta_dev, alpha, beta):
        return feedback_linearizing(p_a, omega_dev, delta_dev, alpha, beta)
