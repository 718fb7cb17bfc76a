"""Coordinate-wise trimmed mean (Yin et al., 2018; Flower's FedTrimmedAvg): per parameter
drop the ``floor(beta n)`` largest and smallest values, average the rest. Needs
``n > 2 floor(beta n)``; withstands up to ``floor(beta n)`` liars per coordinate."""

from fedgrid.server.strategies.base import Param
from fedgrid.server.strategies.robust import RobustStrategy, trimmed_mean


class TrimmedMean(RobustStrategy):
    name = "trimmed_mean"
    summary = "coordinate-wise mean without the floor(beta n) largest and smallest values"
    parameters = {"beta": Param(0.2, "fraction", "share of the participants trimmed at each end, per coordinate",
                                lo=0.0)}

    def __init__(self, beta: float = 0.2):
        if not 0.0 <= beta < 0.5:
            raise ValueError(f"beta must be in [0, 0.5), not {beta:g}")
        self.beta = beta

    def trim(self, n: int) -> int:
        return int(self.beta * n)

    def needs(self, n):
        return None if n > 2 * self.trim(n) else "needs n > 2 floor(beta n)"

    def rule(self, X, updates, current):
        return trimmed_mean(X, self.trim(len(X)))
