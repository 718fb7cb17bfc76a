"""``free_ride``: returns theta_G untrained."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class FreeRide(Attack):
    name, stage = "free_ride", TRAINING
    summary = "theta_G, untrained"

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return {k: np.array(start[k], dtype=np.float64) for k in honest}
