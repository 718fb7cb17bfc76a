"""ChebyKAN and the aggregation strategies (pure parts of the federated-learning issue)."""

import math

import numpy as np
import pytest
import torch

from fedgrid.agents.chebykan import ChebyKAN, ChebyKANLayer
from fedgrid.plant.network import load_ieee39
from fedgrid.server.strategies import ClientUpdate, FedAvg, IIWFedAvg, SampleWeightedFedAvg
from tests.unit.test_paper_tables import PAPER_WEIGHTS


def test_forward_equals_the_formula_layer_by_layer():
    torch.manual_seed(0)
    net = ChebyKAN([4, 5, 3, 1], degree=4).double()
    x = torch.randn(7, 4, dtype=torch.float64) * 2
    h = x.numpy()
    for layer in net.layers:
        c = layer.coeffs.detach().numpy()
        u = np.tanh(h)
        y = np.zeros((h.shape[0], c.shape[1]))
        for b in range(h.shape[0]):
            for o in range(c.shape[1]):
                y[b, o] = sum(c[i, o, n] * math.cos(n * math.acos(u[b, i]))
                              for i in range(c.shape[0]) for n in range(c.shape[2]))
        h = y
    assert np.allclose(net(x).detach().numpy(), h, atol=1e-12)


def test_gradients_reach_every_coefficient():
    torch.manual_seed(1)
    net = ChebyKAN([4, 32, 16, 1], degree=4)
    loss = net(torch.randn(64, 4)).pow(2).mean()
    loss.backward()
    for layer in net.layers:
        assert layer.coeffs.shape == (layer.in_features, layer.out_features, 5)
        assert torch.all(layer.weight.grad != 0)


def test_the_state_dict_shows_coefficients_as_in_out_degree_and_loads_them_back():
    torch.manual_seed(2)
    net = ChebyKAN([4, 6, 1], degree=3)
    state = net.state_dict()
    assert {k: tuple(v.shape) for k, v in state.items()} == {"layers.0.coeffs": (4, 6, 4), "layers.1.coeffs": (6, 1, 4)}
    c = state["layers.0.coeffs"]
    assert c[1, 2, 3] == net.layers[0].weight[3 * 4 + 1, 2]  # weight[n * in + i, o] = c[i, o, n]
    other = ChebyKAN([4, 6, 1], degree=3)
    other.load_state_dict({k: v.clone() for k, v in state.items()})
    assert all(torch.equal(a, b) for a, b in zip(net.parameters(), other.parameters()))
    with pytest.raises(RuntimeError):
        other.load_state_dict({"layers.0.coeffs": torch.zeros(6, 4, 4), "layers.1.coeffs": state["layers.1.coeffs"]})


def test_layer_rejects_degree_zero():
    with pytest.raises(ValueError):
        ChebyKANLayer(2, 2, 0)


def updates(clients, seed=0, same=False):
    rng = np.random.default_rng(seed)
    base = {"a": rng.normal(size=(2, 3)), "b": rng.normal(size=4)}
    return [ClientUpdate(g, 1, base if same else {k: rng.normal(size=v.shape) for k, v in base.items()}, 10 * (i + 1), 0.1)
            for i, g in enumerate(clients)]


@pytest.fixture(scope="module")
def inertia():
    case = load_ieee39()
    return {g: float(h) for g, h in zip(case.gen_names, case.inertia_s) if g != "G1"}


def test_iiwfedavg_uses_the_papers_weights_with_all_nine(inertia):
    _, w = IIWFedAvg(inertia).aggregate(updates(list(inertia)))
    assert {g: round(v, 4) for g, v in w.items()} == PAPER_WEIGHTS


def test_iiwfedavg_renormalizes_over_a_subset(inertia):
    subset = ["G3", "G7", "G10"]
    ups = updates(subset)
    params, w = IIWFedAvg(inertia).aggregate(ups)
    total = inertia["G3"] + inertia["G7"] + inertia["G10"]
    assert w == pytest.approx({g: inertia[g] / total for g in subset})
    expected = sum(inertia[u.client] / total * u.params["a"] for u in ups)
    assert np.allclose(params["a"], expected)


def test_fedavg_is_the_uniform_mean():
    ups = updates(["G2", "G3", "G4", "G5"])
    params, w = FedAvg().aggregate(ups)
    assert set(w.values()) == {0.25}
    for k in ("a", "b"):
        assert np.allclose(params[k], np.mean([u.params[k] for u in ups], axis=0))


def test_sample_weighted_fedavg():
    ups = updates(["G2", "G3"])  # 10 and 20 samples
    _, w = SampleWeightedFedAvg().aggregate(ups)
    assert w == pytest.approx({"G2": 1 / 3, "G3": 2 / 3})


@pytest.mark.parametrize("strategy", [FedAvg(), SampleWeightedFedAvg(), "iiw"])
def test_aggregating_identical_models_returns_that_model(strategy, inertia):
    strategy = IIWFedAvg(inertia) if strategy == "iiw" else strategy
    ups = updates(list(inertia), same=True)
    params, _ = strategy.aggregate(ups)
    for k, v in ups[0].params.items():
        assert np.allclose(params[k], v, rtol=0, atol=1e-15)
