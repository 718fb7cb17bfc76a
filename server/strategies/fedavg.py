"""FedAvg as the paper defines it: the uniform mean ``theta_G = 1/N sum theta_i``."""

from fedgrid.server.strategies.base import Strategy


class FedAvg(Strategy):
    name = "fedavg"
    summary = "uniform mean, w_i = 1/N over the round's participants"

    def weights(self, updates):
        return {u.client: 1.0 / len(updates) for u in updates}
