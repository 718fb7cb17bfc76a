"""Federated aggregation strategies (in the spirit of Flower's ``Strategy``).

A strategy turns the round's client updates into one global parameter set. Parameters are
plain ``{name: numpy array}`` maps, so that the aggregator never needs torch.

- ``FedAvg``: the uniform mean, as the paper defines it (``theta_G = 1/N sum theta_i``);
- ``SampleWeightedFedAvg``: McMahan et al.'s weighting by local sample count;
- ``IIWFedAvg``: ``w_i = H_i / sum_j H_j`` over the round's participants (the paper's Table I
  when all nine take part; renormalized over a subset).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClientUpdate:
    client: str  # e.g. "G3"
    round: int
    params: dict[str, np.ndarray]
    n_samples: int
    loss: float  # mean local training loss


class Strategy:
    name = "strategy"

    def weights(self, updates: list[ClientUpdate]) -> dict[str, float]:
        raise NotImplementedError

    def aggregate(self, updates: list[ClientUpdate]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """(global parameters, weight used per client). ``updates`` must be non-empty and
        share names and shapes."""
        if not updates:
            raise ValueError("no updates to aggregate")
        w = self.weights(updates)
        names = updates[0].params.keys()
        out = {}
        for name in names:
            acc = np.zeros_like(updates[0].params[name], dtype=np.float64)
            for u in updates:
                acc += w[u.client] * u.params[name]
            out[name] = acc
        return out, w


class FedAvg(Strategy):
    name = "fedavg"

    def weights(self, updates):
        return {u.client: 1.0 / len(updates) for u in updates}


class SampleWeightedFedAvg(Strategy):
    name = "fedavg_samples"

    def weights(self, updates):
        total = sum(u.n_samples for u in updates)
        if total <= 0:
            raise ValueError("sample-weighted FedAvg needs samples")
        return {u.client: u.n_samples / total for u in updates}


class IIWFedAvg(Strategy):
    name = "iiwfedavg"

    def __init__(self, inertia_s: dict[str, float]):
        if any(h <= 0 for h in inertia_s.values()):
            raise ValueError("inertia constants must be positive")
        self.inertia_s = dict(inertia_s)

    def weights(self, updates):
        total = sum(self.inertia_s[u.client] for u in updates)
        return {u.client: self.inertia_s[u.client] / total for u in updates}


def make_strategy(name: str, inertia_s: dict[str, float]) -> Strategy:
    if name == "fedavg":
        return FedAvg()
    if name == "fedavg_samples":
        return SampleWeightedFedAvg()
    if name == "iiwfedavg":
        return IIWFedAvg(inertia_s)
    raise ValueError(f"unknown strategy {name!r} (fedavg, fedavg_samples, iiwfedavg)")
