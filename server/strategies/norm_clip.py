"""Norm clipping (Sun et al., 2019): each update's change from the global model it started
from is scaled to a norm of at most ``tau``, then the changes are averaged. ``tau = 0``: the
median of the round's change norms (adaptive). Bounds what any one client can move the model
by; it does not exclude anyone."""

import numpy as np

from fedgrid.server.strategies.base import Param
from fedgrid.server.strategies.robust import RobustStrategy, clip_factors

TAU = Param(0.0, "parameter norm", "the largest norm of a client's change; 0: the median of the round's", lo=0.0)


def clipped_changes(X: np.ndarray, current: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(the changes ``X - current`` clipped to ``tau`` (0: their median norm) [n, d], the factors [n])."""
    D = X - current
    bound = tau or float(np.median(np.linalg.norm(D, axis=1)))
    c = clip_factors(D, bound)
    return D * c[:, None], c


class NormClip(RobustStrategy):
    name = "norm_clip"
    summary = "mean of the updates' changes, each clipped to norm tau (0: the round's median norm)"
    parameters = {"tau": TAU}

    def __init__(self, tau: float = 0.0):
        self.tau = tau

    def rule(self, X, updates, current):
        D, c = clipped_changes(X, current, self.tau)
        return current + D.mean(axis=0), c / c.sum()
