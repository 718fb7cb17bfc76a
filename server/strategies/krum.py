"""Krum and Multi-Krum (Blanchard et al., NeurIPS 2017): score each update by the summed
squared distances to its ``n - f - 2`` nearest others; Krum takes the best one, Multi-Krum
averages the ``m`` best (``m = 0``: ``n - f``). Needs ``n > 2f + 2``."""

import numpy as np

from fedgrid.server.strategies.base import Param
from fedgrid.server.strategies.robust import RobustStrategy, krum_select, whole

F_PARAM = Param(1.0, "clients", "the number of Byzantine clients the rule withstands", lo=0.0)


class Krum(RobustStrategy):
    name = "krum"
    summary = "the one update closest to its n - f - 2 nearest others (n > 2f + 2)"
    parameters = {"f": F_PARAM}

    def __init__(self, f: float = 1.0):
        self.f = whole(f, "f")

    def needs(self, n):
        return None if n > 2 * self.f + 2 else f"Krum needs n > 2f + 2 = {2 * self.f + 2}"

    def keep(self, n: int) -> int:
        return 1

    def rule(self, X, updates, current):
        sel = krum_select(X, self.f, self.keep(len(X)))
        share = np.zeros(len(X))
        share[sel] = 1.0 / len(sel)
        return X[sel].mean(axis=0), share


class MultiKrum(Krum):
    name = "multikrum"
    summary = "the mean of the m updates of best Krum score (m = 0: n - f; n > 2f + 2)"
    parameters = {"f": F_PARAM, "m": Param(0.0, "clients", "how many updates are averaged; 0: n - f", lo=0.0)}

    def __init__(self, f: float = 1.0, m: float = 0.0):
        super().__init__(f)
        self.m = whole(m, "m")

    def keep(self, n: int) -> int:
        return min(self.m, n) if self.m else n - self.f

    def needs(self, n):
        return super().needs(n) or (f"m = {self.m} is more than n - f = {n - self.f}" if self.m > n - self.f else None)
