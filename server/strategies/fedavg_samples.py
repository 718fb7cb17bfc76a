"""McMahan et al.'s FedAvg: each update weighted by its local sample count."""

from fedgrid.server.strategies.base import Strategy


class SampleWeightedFedAvg(Strategy):
    name = "fedavg_samples"
    summary = "by local sample count, w_i = n_i / sum n"

    def weights(self, updates):
        total = sum(u.n_samples for u in updates)
        if total <= 0:
            raise ValueError("sample-weighted FedAvg needs samples")
        return {u.client: u.n_samples / total for u in updates}
