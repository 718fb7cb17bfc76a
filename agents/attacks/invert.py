"""``invert``: ``-P_u``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import SETPOINT, Attack


class Invert(Attack):
    name, stage = "invert", SETPOINT
    summary = "-P_u"

    @staticmethod
    def setpoint(p_u, params, generator):
        return -p_u
