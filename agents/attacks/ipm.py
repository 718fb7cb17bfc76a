"""``ipm`` (inner product manipulation, Xie, Koyejo, Gupta, UAI 2019): ``theta_G - epsilon
mean(Delta)`` over the colluders' honest changes."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class Ipm(Attack):
    name, stage = "ipm", TRAINING
    params = {"epsilon": 0.5}
    summary = "theta_G - epsilon mean(Delta) over the colluders' honest changes"
    source = "Xie et al., UAI 2019"
    colluding = True

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        group = ctx.colluders or [honest]
        return {k: start[k] - params["epsilon"] * (np.stack([c[k] for c in group]).mean(axis=0) - start[k])
                for k in honest}
