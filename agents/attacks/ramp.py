"""``ramp``: the signal plus ``rate (t - t0)``."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack, signal_index


class Ramp(Attack):
    name, stage = "ramp", MEASUREMENT
    params = {"rate": 0.05}
    summary = "the signal + rate (t - t0)"

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        vals, sig, p = [delta, omega], signal_index(adv), dict(adv.params)
        vals[sig] += p["rate"] * (t - (adv.window[0] if adv.window else 0.0))
        return vals[0], vals[1]
