"""``noise``: the signal plus N(0, sigma^2), drawn per step."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack, rng, signal_index


class Noise(Attack):
    name, stage = "noise", MEASUREMENT
    params = {"sigma": 0.05}
    summary = "the signal + N(0, sigma^2)"
    draws = True

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        vals, sig = [delta, omega], signal_index(adv)
        vals[sig] += float(rng(memory.seed, memory.gen_index, k, adv.attack).normal(0.0, dict(adv.params)["sigma"]))
        return vals[0], vals[1]
