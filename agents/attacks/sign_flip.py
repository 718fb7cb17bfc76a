"""``sign_flip``: the update reversed, ``theta_G - Delta``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import TRAINING, Attack, PoisonContext


class SignFlip(Attack):
    name, stage = "sign_flip", TRAINING
    summary = "theta_G - Delta: the honest change reversed"

    @staticmethod
    def poison(honest: dict, start: dict, params: dict, ctx: PoisonContext) -> dict:
        return {k: start[k] - (honest[k] - start[k]) for k in honest}
