"""``bias``: the signal plus ``value``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack, signal_index


class Bias(Attack):
    name, stage = "bias", MEASUREMENT
    params = {"value": 0.1}
    summary = "the signal + value"

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        vals, sig, p = [delta, omega], signal_index(adv), dict(adv.params)
        vals[sig] += p["value"]
        return vals[0], vals[1]
