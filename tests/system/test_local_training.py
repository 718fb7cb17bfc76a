"""Local training of an agent (pure parts of the federated-learning issue)."""

import numpy as np
import pytest
import torch

from fedgrid.agents.chebykan import ChebyKAN
from fedgrid.agents.training import FeatureScaling, TrainSettings, features, get_params, set_params, train_local


def data(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    omega, dev, rocof, t = rng.normal(0, 3, n), rng.normal(0, 1, n), rng.normal(0, 20, n), rng.uniform(0, 300, n)
    p_a = 0.5 * omega - 2.0 * np.sin(dev) + 0.05 * rocof  # a smooth target, pu
    return omega, dev, rocof, t, p_a


def test_features_with_and_without_rocof():
    s = FeatureScaling()
    x4 = features([10.0], [3.0], [50.0], [1000.0], True, s)
    x3 = features([10.0], [3.0], [50.0], [1000.0], False, s)
    assert x4.shape == (1, 4) and np.allclose(x4, 1.0)
    assert x3.shape == (1, 3) and np.allclose(x3, 1.0)


def make(seed):
    torch.manual_seed(seed)
    return ChebyKAN([4, 8, 1], degree=4)


def test_training_is_deterministic_for_a_seed_and_reduces_the_loss():
    omega, dev, rocof, t, p_a = data()
    s = FeatureScaling()
    x, y = features(omega, dev, rocof, t, True, s), p_a / s.p_a
    settings = TrainSettings(epochs=3, batch_size=128, learning_rate=1e-2)
    a, b = make(0), make(0)
    with torch.no_grad():
        before = float(torch.mean((a(torch.as_tensor(x)) - torch.as_tensor(y, dtype=torch.float32)[:, None]) ** 2))
    la = train_local(a, x, y, settings, seed=7)
    lb = train_local(b, x, y, settings, seed=7)
    assert la == lb
    for k, v in get_params(a).items():
        assert np.array_equal(v, get_params(b)[k])
    assert la < 0.5 * before


def test_fedprox_keeps_the_model_closer_to_the_global_one():
    omega, dev, rocof, t, p_a = data()
    s = FeatureScaling()
    x, y = features(omega, dev, rocof, t, True, s), p_a / s.p_a
    start = get_params(make(3))

    def drift(mu):
        m = make(3)
        train_local(m, x, y, TrainSettings(epochs=2, batch_size=64, learning_rate=1e-2, fedprox_mu=mu), seed=1)
        return sum(np.sum((v - start[k]) ** 2) for k, v in get_params(m).items())

    assert drift(10.0) < drift(0.0)


def test_set_params_rejects_wrong_shapes_and_nan():
    m = make(0)
    params = get_params(m)
    set_params(m, params)
    bad = dict(params)
    k = next(iter(bad))
    bad[k] = np.zeros((1, 1, 1))
    with pytest.raises(ValueError):
        set_params(m, bad)
    bad[k] = np.full_like(params[k], np.nan)
    with pytest.raises(ValueError):
        set_params(m, bad)
