"""``saturate``: the constant ``value`` pu."""

from __future__ import annotations

from fedgrid.agents.attacks.base import SETPOINT, Attack


class Saturate(Attack):
    name, stage = "saturate", SETPOINT
    params = {"value": 4.0}
    summary = "the constant value (pu)"

    @staticmethod
    def setpoint(p_u, params, generator):
        return params["value"]
