"""``gaussian``: ``theta + N(0, sigma^2)`` per parameter."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class Gaussian(Attack):
    name, stage = "gaussian", TRAINING
    params = {"sigma": 1.0}
    summary = "theta + N(0, sigma^2) per parameter"
    draws = True

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return {k: honest[k] + ctx.generator.normal(0.0, params["sigma"], np.shape(honest[k])) for k in honest}
