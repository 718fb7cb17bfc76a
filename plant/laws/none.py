"""No ESS set-point: ``P_u = 0``."""

from __future__ import annotations

from fedgrid.plant.laws.base import ControlLaw, LocalInputs
from fedgrid.plant.modes import Mode, Source


class NoControl(ControlLaw):
    name = Mode.NONE
    code = Source.NONE.code
    summary = "no ESS set-point, P_u = 0"
    computed_by = "nowhere"
    on_reference = True
    fallback = True
    colour = "#d9d9d9"

    @staticmethod
    def local(x: LocalInputs) -> float:
        return 0.0
