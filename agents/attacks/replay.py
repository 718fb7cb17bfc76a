"""``replay``: the frames of the simulated window ``record`` played back in a loop."""

from __future__ import annotations

from fedgrid.agents.attacks.base import MEASUREMENT, Attack


class Replay(Attack):
    name, stage = "replay", MEASUREMENT
    summary = "the frames of the window record, played back in a loop"
    needs_record = True

    @staticmethod
    def observe(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> None:
        if adv.record[0] - 1e-9 <= t < adv.record[1] - 1e-9:
            memory.recorded.setdefault(i, []).append((delta, omega))

    @staticmethod
    def lie(memory, i: int, adv, k: int, t: float, delta: float, omega: float) -> tuple[float, float]:
        rec = memory.recorded.get(i)
        if not rec:
            return delta, omega
        j = int(round((t - adv.window[0]) / memory.dt)) % len(rec)  # noqa: RUF046
        return rec[j]
