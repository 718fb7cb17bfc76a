"""The golden training: a federated training small enough to run in a second, whose model
hash is fixed in the repository (``tests/system/test_training_bits.py``), so that a machine
whose training makes other bits fails its tests.

Three clients on synthetic data (PCG64 features and a smooth target), a [4, 32, 1] ChebyKAN
of degree 4, 2 rounds of FedAvg, 2 local epochs of mini-batches of 64 with FedProx on the
third client: every path of ``agents.train_kernel`` (both loop nests of the weight
gradient, a short last batch, the proximal term) and of the initial draws. ``python -m
tests.support.golden`` prints its hash (a subprocess under another numba target).

The rounds are the roles' rounds: ``server.rounds.FederatedRounds`` (what the aggregator's
round runner, ``server/roles/round_runner.py``, runs) opens, checks and closes them (with no
store: nothing is recorded); each client trains from the model the round sent
it (``models.for_client``) with the seed the FL client takes, ``round_seed(scenario seed,
its column among the case's generators, the open round)`` (``agents/roles/fl_client.py``).
"""

import numpy as np

from fedgrid.agents.policy import ModelSpec, initial_params, params_sha256
from fedgrid.agents.training import TrainSettings, local_update, round_seed
from fedgrid.server.rounds import FederatedRounds
from fedgrid.server.strategies.base import ClientUpdate
from fedgrid.server.strategies.fedavg import FedAvg

GOLDEN_SPEC = ModelSpec((4, 32, 1), 4, True)  # layer 0: 20 basis terms < 32 outputs; layer 1: 160 > 1
GENERATORS = ("G1", "G2", "G3", "G4")  # the case's generators (``scenario.generators``), the reference machine first
CLIENTS = ("G2", "G3", "G4")
SAMPLES = 300  # per client: 4 full batches of 64 and one of 44


def client_data(index: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.Generator(np.random.PCG64(100 + index))
    x = rng.random((SAMPLES, 4)) * 2.0 - 1.0
    cube = x[:, 3] * x[:, 3] * x[:, 3]  # products, not ``** 3``: numpy's pow may take a CPU-specific SIMD path
    y = 0.5 * x[:, 0] - 0.3 * x[:, 1] * x[:, 2] + 0.1 * cube
    return x, y


def client_settings(index: int) -> TrainSettings:
    return TrainSettings(epochs=2, batch_size=64, learning_rate=1e-2, fedprox_mu=0.5 if index == 2 else 0.0)


def golden_rounds(rounds: int = 2, seed: int = 0) -> FederatedRounds:
    """The federation after ``rounds`` rounds."""
    state = FederatedRounds(FedAvg(), initial_params(GOLDEN_SPEC, seed), list(CLIENTS), rounds, len(CLIENTS))
    while not state.done:
        r = state.current
        for i, gen in enumerate(CLIENTS):
            x, y = client_data(i)
            new, loss, _ = local_update(GOLDEN_SPEC, client_settings(i), x, y, state.models.for_client(gen),
                                        round_seed(seed, GENERATORS.index(gen), r))
            reason = state.offer(ClientUpdate(gen, r, new, SAMPLES, loss))
            assert reason is None, f"{gen}'s update of round {r} refused: {reason}"
        assert state.complete() and state.close() is not None
    return state


def golden_training(rounds: int = 2, seed: int = 0) -> dict[str, np.ndarray]:
    """The global model after ``rounds`` rounds."""
    return golden_rounds(rounds, seed).global_params


def golden_hash() -> str:
    return params_sha256(golden_training())


if __name__ == "__main__":
    print(golden_hash())
