"""``scale``: the update blown up, ``theta_G + factor Delta``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class Scale(Attack):
    name, stage = "scale", TRAINING
    params = {"factor": 10.0}
    summary = "theta_G + factor Delta"

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return {k: start[k] + params["factor"] * (honest[k] - start[k]) for k in honest}
