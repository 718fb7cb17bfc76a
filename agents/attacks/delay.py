"""``delay``: the value ``lag`` steps old (fewer at the start of the run)."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack


class Delay(Attack):
    name, stage = "delay", MEASUREMENT
    params = {"lag": 10.0}
    whole = ("lag",)
    summary = "the value lag steps old"

    @staticmethod
    def depth(params: dict) -> int:
        return int(params["lag"])

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        return memory.past[0]
