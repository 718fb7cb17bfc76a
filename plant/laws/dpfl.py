"""The paper's decentralized law: ``P_u = P_d = -(alpha omega + beta (delta - delta*))``."""

from __future__ import annotations

from fedgrid.plant.laws.base import ControlLaw, LocalInputs
from fedgrid.plant.laws.formulas import dpfl
from fedgrid.plant.modes import Mode, Source


class Dpfl(ControlLaw):
    name = Mode.DPFL
    code = Source.DPFL.code
    summary = "the decentralized law P_u = P_d from the generator's own PMU"
    computed_by = "agent"
    on_reference = True
    fallback = True
    colour = "#4c72b0"

    @staticmethod
    def local(x: LocalInputs) -> float:
        return dpfl(x.omega, x.delta_dev, x.alpha, x.beta)
