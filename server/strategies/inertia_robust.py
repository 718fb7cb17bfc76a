"""Inertia-aware robust rules: the paper's IIWFedAvg weights (``w_i = H_i / sum H``) kept,
with a robust rule around them. IIWFedAvg gives G10 (H = 42 s on IEEE 39) 14.9 % of the model,
so the heaviest machine is the best place to attack from; each rule below bounds that.

- ``iiw_median``: the coordinate-wise weighted median with the IIWFedAvg weights; withstands
  liars holding less than half of the federation's inertia (G10 alone holds 14.9 %).
- ``iiw_multikrum``: Multi-Krum selects the ``n - f`` most central updates, IIWFedAvg averages
  them with its weights renormalized over them (n > 2f + 2).
- ``iiw_clip``: IIWFedAvg over the updates' changes clipped to norm ``tau`` (0: the round's
  median): the heavy machine keeps its weight, but its change is bounded like anyone's.
"""

import numpy as np

from fedgrid.server.strategies.base import Context
from fedgrid.server.strategies.krum import Krum
from fedgrid.server.strategies.norm_clip import NormClip, clipped_changes
from fedgrid.server.strategies.robust import RobustStrategy, krum_select, weighted_median


class _Inertia(RobustStrategy):
    """The inertia constants H_i (s) of the clients; the rule's own parameters go to the
    robust rule it is built on (the next class in the method order)."""

    def __init__(self, inertia_s: dict[str, float], **params: float):
        if any(h <= 0 for h in inertia_s.values()):
            raise ValueError("inertia constants must be positive")
        self.inertia_s = dict(inertia_s)
        super().__init__(**params)

    @classmethod
    def build(cls, context: Context, **params: float):
        return cls({g: context.inertia_s[g] for g in context.clients}, **params)

    def h(self, updates) -> np.ndarray:
        return np.array([self.inertia_s[u.client] for u in updates])


class IIWMedian(_Inertia):
    name = "iiw_median"
    summary = "coordinate-wise median weighted by inertia (robust while liars hold < half of sum H)"

    def rule(self, X, updates, current):
        return weighted_median(X, self.h(updates))


class IIWMultiKrum(_Inertia, Krum):
    name = "iiw_multikrum"
    summary = "IIWFedAvg over the n - f updates of best Krum score (n > 2f + 2)"

    def rule(self, X, updates, current):
        sel = np.sort(krum_select(X, self.f, len(X) - self.f))
        w = np.zeros(len(X))
        w[sel] = self.h(updates)[sel]
        w /= w.sum()
        return weighted_rows(w, X), w


class IIWClip(_Inertia, NormClip):
    name = "iiw_clip"
    summary = "IIWFedAvg over the updates' changes, each clipped to norm tau (0: the round's median)"

    def rule(self, X, updates, current):
        D, c = clipped_changes(X, current, self.tau)
        w = self.h(updates) / self.h(updates).sum()
        share = w * c
        return current + weighted_rows(w, D), share / share.sum()


def weighted_rows(w: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``sum_i w_i X_i`` over the rows in order (not BLAS, whose order and FMA use depend on
    the CPU): the same bits everywhere, as ``base.weighted_mean``."""
    acc = np.zeros(X.shape[1])
    for wi, xi in zip(w, X):
        acc += wi * xi
    return acc
