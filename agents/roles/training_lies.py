"""What a Byzantine FL client makes of its honest update (``scenario.adversaries``, stage
``training``; each attack's maths is its module's in ``agents.attacks``).

``TrainingLies`` holds one compromised client's training attacks and what they need: for
``alie`` and ``ipm`` its colluders' recorded data (shared with it on a side channel), to
compute their honest updates of the round too; for ``stale`` its own honest updates by
round. ``labels`` gives the labels it trains on in a round (``label_flip``: negated), ``lie``
what it sends instead of its honest update. Every draw is seeded by scenario seed,
generator and round (``attacks.rng``): a lie is the same whenever it is computed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fedgrid.agents import attacks
from fedgrid.agents.features import LocalData
from fedgrid.agents.model_set import ModelSet
from fedgrid.agents.policy import ModelSpec
from fedgrid.agents.training import TrainSettings, fit_arrays, local_update, round_seed
from fedgrid.testbed.contracts.adversaries import TRAINING, of_stage
from fedgrid.testbed.contracts.scenario import Scenario


def colluders_of(gen: str, scenario: Scenario) -> set[str]:
    """The other clients whose data ``gen`` shares in a colluding attack."""
    return {g for a in of_stage(scenario.adversaries, TRAINING, gen) if attacks.attack_of(a).colluding
            for g in a.gens} - {gen}


def training_lies(gen: str, scenario: Scenario, recording: Callable[[str], LocalData]) -> TrainingLies | None:
    """Client ``gen``'s training attacks (None: it is honest), its colluders' data read with
    ``recording(g)``."""
    if not of_stage(scenario.adversaries, TRAINING, gen):
        return None
    return TrainingLies(gen, scenario, {g: recording(g) for g in sorted(colluders_of(gen, scenario))})


class TrainingLies:
    def __init__(self, gen: str, scenario: Scenario, colluders: dict[str, LocalData]):
        tr = scenario.training
        self.gen = gen
        self.seed = scenario.seed
        self.gens = scenario.generators
        self.n_clients = len(scenario.federation.clients)
        self.spec = ModelSpec.from_training(tr)
        self.settings = TrainSettings(tr.epochs, tr.batch_size, tr.learning_rate, tr.fedprox_mu)
        self.attacks = of_stage(scenario.adversaries, TRAINING, gen)
        self.colluders = {g: fit_arrays(d, tr.target, tr.balance, self.spec) for g, d in colluders.items()}
        self.honest_updates: dict[int, dict] = {}  # stale: its own honest updates by round
        self.poisoned = 0  # updates sent false

    def attack_in(self, r: int):
        """The training attack it carries out in round ``r``, or None."""
        return next((a for a in self.attacks if a.active_round(r)), None)

    def labels(self, y: np.ndarray, r: int) -> np.ndarray:
        """The labels it trains on in round ``r``."""
        adv = self.attack_in(r)
        return attacks.attack_of(adv).labels(y) if adv is not None else y

    def lie(self, honest: dict, models: ModelSet, r: int, pulse) -> dict:
        """What it sends in round ``r``: ``honest``, or what its attack makes of it."""
        adv = self.attack_in(r)
        if any(attacks.attack_of(a).keeps_history for a in self.attacks):
            self.honest_updates[r] = honest
        if adv is None:
            return honest
        group = None
        if attacks.attack_of(adv).colluding:  # every colluder's honest update of this round, in the attack's order
            group = []
            for g in adv.gens:
                if g == self.gen:
                    group.append(honest)
                else:
                    x, y = self.colluders[g]
                    seed = round_seed(self.seed, self.gens.index(g), r)
                    group.append(local_update(self.spec, self.settings, x, y, models.for_client(g), seed, pulse)[0])
        self.poisoned += 1
        return attacks.poison(adv, honest, models.for_client(self.gen), n_clients=self.n_clients, colluders=group,
                              history=self.honest_updates, round_=r,
                              generator=attacks.rng(self.seed, self.gens.index(self.gen), r, adv.attack))
