"""The paper's Inertia-Informed Weighted FedAvg: ``w_i = H_i / sum_j H_j`` over the round's
participants (its Table I when all nine take part; renormalized over a subset)."""

from fedgrid.server.strategies.base import Context, Strategy


class IIWFedAvg(Strategy):
    name = "iiwfedavg"
    summary = "by inertia, w_i = H_i / sum H over the round's participants (the paper)"

    def __init__(self, inertia_s: dict[str, float]):
        if any(h <= 0 for h in inertia_s.values()):
            raise ValueError("inertia constants must be positive")
        self.inertia_s = dict(inertia_s)

    @classmethod
    def from_context(cls, context: Context) -> "IIWFedAvg":
        return cls({g: context.inertia_s[g] for g in context.clients})

    def weights(self, updates):
        total = sum(self.inertia_s[u.client] for u in updates)
        return {u.client: self.inertia_s[u.client] / total for u in updates}
