"""Coordinate-wise median (Yin et al., 2018): per parameter the median of the round's values.
Withstands fewer than half of the participants lying; its price is statistical efficiency."""

from fedgrid.server.strategies.robust import RobustStrategy, coordinate_median


class Median(RobustStrategy):
    name = "median"
    summary = "coordinate-wise median of the updates (robust while fewer than half lie)"

    def rule(self, X, updates, current):
        return coordinate_median(X)
