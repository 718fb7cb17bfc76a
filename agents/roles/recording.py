"""An agent's recorded training samples (the training run): from activation on, per step its
PMU (omega rad/s, delta - delta* rad), the RoCoF (rad/s^2), t (s) and the label ``P_a,i``
(pu) of the center's command for the same step, once both are in."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.features import LocalData
from fedgrid.agents.roles.own_pmu import OwnPmu


class Recording:
    def __init__(self, enabled: bool, k_act: int, dt: float):
        self.enabled, self.k_act, self.dt = enabled, k_act, dt
        self.rows: list[tuple[float, float, float, float, float]] = []
        self.recorded = -1  # the last step kept
        self.blocks: dict[str, object] = {}  # the halves (pmu_block, cmd_block) of the block being collected

    def keep(self, pmu: OwnPmu, label: float) -> None:
        """Keep the sample of step ``pmu.k`` (once)."""
        k = pmu.k
        if self.enabled and k >= self.k_act and k > self.recorded:
            self.recorded = k
            self.rows.append((pmu.omega_dev, pmu.dev, pmu.rocof, k * self.dt, label))

    def dataset(self) -> LocalData:
        a = np.array(self.rows, dtype=np.float64).reshape(-1, 5)
        return LocalData(*(np.ascontiguousarray(a[:, j]) for j in range(5)))
