"""``random``: uniform in [-value, value] pu, drawn per step."""

from __future__ import annotations

from fedgrid.agents.attacks.base import SETPOINT, Attack


class RandomSetpoint(Attack):
    name, stage = "random", SETPOINT
    params = {"value": 4.0}
    summary = "uniform in [-value, value] (pu)"
    draws = True

    @staticmethod
    def setpoint(p_u, params, generator):
        return float(generator.uniform(-params["value"], params["value"]))
