"""``zero``: every parameter 0."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class Zero(Attack):
    name, stage = "zero", TRAINING
    summary = "every parameter 0"

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return {k: np.zeros_like(honest[k]) for k in honest}
