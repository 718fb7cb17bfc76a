"""``freeze``: the last value before the window."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack


class Freeze(Attack):
    name, stage = "freeze", MEASUREMENT
    summary = "the last value before the window"

    @staticmethod
    def idle(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> None:
        memory.frozen[i] = (delta, omega)  # the last value before (or after) the window

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        return memory.frozen.get(i, (delta, omega))
