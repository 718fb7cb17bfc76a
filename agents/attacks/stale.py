"""``stale``: resends its update of ``lag`` rounds before (rounds 1..lag: honest)."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class Stale(Attack):
    name, stage = "stale", TRAINING
    params = {"lag": 1.0}
    whole = ("lag",)
    summary = "its update of lag rounds before (rounds 1..lag: honest)"
    keeps_history = True

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        old = (ctx.history or {}).get(ctx.round - int(params["lag"]))
        return {k: np.array(v) for k, v in (old or honest).items()}
