"""``flood``: the honest action plus ``copies`` stale copies of it per step (under ``up`` the
router drops the copies that follow within 0.1 ms, ``access.rate_caps``; the plant never
applies a copy, and names the flooder at its 256th: ``plant.roles.plant.REPEATS_NAMED``)."""

from __future__ import annotations

from fedgrid.agents.attacks.base import SETPOINT, Attack


class Flood(Attack):
    name, stage = "flood", SETPOINT
    params = {"copies": 100.0}
    whole = ("copies",)
    summary = "the honest action plus copies stale copies per step"

    @staticmethod
    def copies(params: dict) -> int:
        return int(params["copies"])
