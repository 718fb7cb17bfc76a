"""The recorded trajectory of a run (what ``trajectory.npz`` holds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fedgrid.plant.metrics import rocof

GEN_NAMES = tuple(f"G{i}" for i in range(1, 11))
GEN_INDEX = {g: i for i, g in enumerate(GEN_NAMES)}
SOURCES = ("none", "dpfl", "cpfl", "nn", "missing")  # codes of ``source``: who set P_u
SOURCE_CODE = {s: i for i, s in enumerate(SOURCES)}


def step_index(t: float, dt: float) -> int:
    """The step whose boundary is at time ``t`` (s)."""
    return int(round(t / dt))


@dataclass
class Trajectory:
    """Samples k = 0..N at t_k = k dt. ``p_u[k]`` is the set-point held over [t_k, t_{k+1}];
    ``source[k, i]`` indexes SOURCES: who computed it (``missing``: no action arrived, 0)."""

    t: np.ndarray  # s [N+1]
    delta: np.ndarray  # rad [N+1, 10]
    omega: np.ndarray  # rad/s [N+1, 10]
    p_u: np.ndarray  # pu [N+1, 10]
    source: np.ndarray = field(default=None)  # int8 [N+1, 10]
    gens: tuple[str, ...] = GEN_NAMES

    @property
    def rocof(self) -> np.ndarray:
        """rad/s^2, backward difference of consecutive samples."""
        return rocof(self.omega, float(self.t[1] - self.t[0]))

    @classmethod
    def empty(cls, n_steps: int, dt: float) -> "Trajectory":
        n = n_steps + 1
        return cls(np.arange(n) * dt, np.zeros((n, 10)), np.zeros((n, 10)), np.zeros((n, 10)),
                   np.zeros((n, 10), dtype=np.int8))
