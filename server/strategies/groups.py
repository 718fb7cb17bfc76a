"""What the clustered strategies share: a weighted mean per group of clients, and the
grouping of clients by the cosine similarity of their updates (pure numpy).

A grouping is ``{client: group index}``. ``group_models`` gives every group the weighted
mean of its participants' models (a group without a participant this round keeps the model
it had) and the global model the weighted mean over all participants; the weights are
normalized within each group (those are the weights recorded in ``fl_rounds.jsonl``; a
participant in no group: its weight in the global model).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fedgrid.agents.model_set import ModelSet
from fedgrid.server.strategies.base import ClientUpdate, weighted_mean


class GroupWeights:
    """The unnormalized weight of a client in the group strategies: 1 (FedAvg), or its inertia
    H_i in s when ``inertia_weighted``; and ``weights``, those normalized over the round's
    participants. A mixin for a ``Strategy`` that sets ``inertia_s`` and ``inertia_weighted``."""

    inertia_s: dict[str, float]
    inertia_weighted: bool

    def _raw(self, client: str) -> float:
        return self.inertia_s[client] if self.inertia_weighted else 1.0

    def weights(self, updates):
        total = sum(self._raw(u.client) for u in updates)
        return {u.client: self._raw(u.client) / total for u in updates}


def group_models(updates: list[ClientUpdate], groups: dict[str, int], raw_weight: Callable[[str], float],
                 current: ModelSet) -> tuple[ModelSet, dict[str, float]]:
    """(global and per-group models, each participant's weight within its group).
    ``raw_weight(client)``: the unnormalized weight (1 for FedAvg, H_i for inertia);
    ``current``: the models of the round's start (a group's model when nobody of it took part)."""
    total = sum(raw_weight(u.client) for u in updates)
    params = weighted_mean([u.params for u in updates], [raw_weight(u.client) / total for u in updates])
    weights: dict[str, float] = {}
    per_client: dict[str, dict[str, np.ndarray]] = {}
    for g in dict.fromkeys(groups.values()):  # groups in the order of their first client: models numbered so
        members = [c for c in groups if groups[c] == g]
        ups = [u for u in updates if groups.get(u.client) == g]
        if ups:
            norm = sum(raw_weight(u.client) for u in ups)
            w = {u.client: raw_weight(u.client) / norm for u in ups}
            model = weighted_mean([u.params for u in ups], [w[u.client] for u in ups])
            weights.update(w)
        else:
            model = current.for_client(members[0])  # kept as it was
        for c in members:
            per_client[c] = model
    # a participant in no group counts in the global model only, with its weight there
    return ModelSet.of_clients(params, per_client), {u.client: weights.get(u.client, raw_weight(u.client) / total)
                                                     for u in updates}


def flat_update(update: ClientUpdate, start: dict[str, np.ndarray]) -> np.ndarray:
    """The client's update ``Delta_i = theta_i - theta_start`` as one float64 vector (names sorted)."""
    return np.concatenate([(np.asarray(update.params[k], dtype=np.float64) - start[k]).ravel() for k in sorted(start)])


def cosine_similarity(vectors: list[np.ndarray]) -> np.ndarray:
    """``alpha_ij = <d_i, d_j> / (||d_i|| ||d_j||)``; 0 where either vector is zero."""
    d = np.array(vectors, dtype=np.float64)
    norms = np.linalg.norm(d, axis=1)
    safe = np.where(norms > 0, norms, 1.0)
    sim = (d[:, None, :] * d[None, :, :]).sum(axis=2) / np.outer(safe, safe)  # not BLAS: CPU-independent bits
    sim[norms == 0, :] = 0.0
    sim[:, norms == 0] = 0.0
    return sim


def cosine_groups(clients: list[str], similarity: np.ndarray, k: int) -> dict[str, int]:
    """``clients`` in ``k`` groups by single linkage on ``similarity``: merge the most similar
    pair of groups (ties: the first pair in client order) until ``k`` remain. For ``k = 2``
    this is Sattler et al.'s optimal bipartition (the one whose largest cross-group
    similarity is least). Groups are numbered by their first member in client order."""
    n = len(clients)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    pairs = sorted(((i, j) for i in range(n) for j in range(i + 1, n)), key=lambda p: (-similarity[p], p))
    count = n
    for i, j in pairs:
        if count <= k:
            break
        a, b = root(i), root(j)
        if a != b:
            parent[max(a, b)] = min(a, b)
            count -= 1
    labels: dict[int, int] = {}
    return {c: labels.setdefault(root(i), len(labels)) for i, c in enumerate(clients)}
