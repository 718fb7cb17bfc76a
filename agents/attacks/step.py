"""``step``: the signal times ``factor``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack, signal_index


class Step(Attack):
    name, stage = "step", MEASUREMENT
    params = {"factor": 2.0}
    summary = "the signal x factor"

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        vals, sig, p = [delta, omega], signal_index(adv), dict(adv.params)
        vals[sig] *= p["factor"]
        return vals[0], vals[1]
